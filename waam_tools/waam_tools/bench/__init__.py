"""`waam bench`: the benchmark job of the stack, every figure next to its target.

    waam bench [--out DIR] [--json PATH] [--quick] [--domain-id N] [--sections LIST]
               [--train-epochs N]

Runs six sections on this machine, prints each figure with its target and a plain PASS or
MISS, and writes ``DIR/BENCHMARKS.md`` (with the machine: CPU model, cores, RAM, load
average, Python/torch/numpy/osqp versions, date) and a JSON file (``--json``, default
``DIR/benchmarks.json``). The full job takes under 10 minutes; ``--quick`` is a reduced
version for the tests (fewer steps, ticks and periods, 1-layer graph builds, figures marked
as quick). DIR defaults to ``runs/bench-<time>``. ``--domain-id N``: the nodes of sections 3
and 6 run on ROS_DOMAIN_ID N, the ``waam build`` subprocesses on N + 1 (default N: random in
201-231). ``--sections``: a comma-separated subset. Exit status 0 when every section ran (a
MISS is a result, not a failure), 1 when a section raised (its error is in the JSON), 2 for
an unknown section name.

1. ``inference``: single-step inference of every structure (rnn, lstm, gru, narx) at sizes
   3, 8, 16, 64: the torch single-step forward (``ProcessModel.step``, float32, no grad,
   no Jacobian: the paper's way; the paper reports 0.12-0.20 ms on a GPU) and the NumPy
   fast path (``OnlinePredictor.step``: state update, free response and Jacobian), timed
   step by step in interleaved blocks of 50 steps, so both see the same machine load; the
   ratio torch/numpy is taken from these side-by-side figures. The models are freshly
   initialised (``make_model``, seed 0) with the normalisation of the model in use: the
   arithmetic per step does not depend on the weight values.
2. ``tick``: the in-process control tick as ``rnn_prediction`` + ``geometry_controller``
   do it: ``OnlinePredictor.step`` (model state update, ybar, J), the target lookup, a
   ``TickContext`` and ``PredictiveStrategy.step`` (supervisor checks, OSQP solve, alpha
   update, safety filter), on the input trajectory of closed-loop 25-layer builds of the
   in-process plant (``run_open_loop_build`` with the controller as ``input_fn``; the
   plant stepping is not timed). The same tick on the torch path (torch single step plus
   an autograd Jacobian, then the same QP) runs on every tick next to it, in alternating
   order. Target: p99 < 0.1 ms.
3. ``e2e``: ``rnn_prediction`` and ``geometry_controller`` started as real processes
   (installed executables, their installed YAML files, ``-p use_sim_time:=false``, a
   ROS_DOMAIN_ID of the bench's own, discovery on LOCALHOST); this process publishes a
   latched LayerPlan (strategy 'rnn', layer 0, direction +1) and then WireFeedState
   period boundaries (arc on, period k, stamp t_k = k 0.1 s) at 10 Hz of wall time, with
   TorchState at 50 Hz, and measures for each period the latency from publishing boundary k
   to receiving the ProcessCommand stamped t_k, and the jitter of the 10 Hz loop (SD and
   largest deviation of the command inter-arrival times from 100 ms). In this
   architecture the command is triggered by the period boundary through the prediction
   (wire_feed_state -> rnn_prediction -> prediction -> geometry_controller ->
   process_command), not by bead_geometry: the measured geometry arrives late in path
   position and feeds the next layer's targets and the fine-tuning
   (docs/ARCHITECTURE.md), so that is the end-to-end path measured. Target: p99 < 2 ms with
   no command missing. Beside it, the DDS floor: round trips through an echo node
   (``waam_tools.bench.echo``, same QoS and executor, nothing computed), and the
   path's p50 as a ratio to three hops of it.
4. ``sim``: simulation throughput: a 25-layer constant-input build in process
   (``run_open_loop_build``; target >= 1000x real time) and through the node graph on sim
   time (``waam build --strategy baseline --layers L --dwell 45 --no-bag`` in a
   subprocess, L = 25; target >= 20x), then the same with recording on (the default) for
   comparison (with fewer layers when the 10-minute budget is short; the comparison is
   then made on the same first layers of both builds). The real-time factor of a graph
   build is simulated time / wall time of the build (goal sent to result, node start-up
   excluded; start-up is reported separately). Simulated time of a graph build:
   layers (L_path / v_T) + (layers - 1) dwell, from the installed YAML files (the
   baseline holds v_T); for the recorded build also the span on the sim clock from its bag
   (first arc on to last arc off, wire_feed_state stamps) and the dwells it shows.
   The in-process figure uses the build's own sim_time (periods run plus a dwell after
   every layer).
5. ``training``: time per epoch of the size-16 RNN (``core.training.train``, full batch,
   80/20 split by layer, validation every 10 epochs) on the default campaign data
   (runs/campaign-default/bags through ``waam_model.data.load_sequences``) if present,
   else on synthetic data of the size of a default campaign (63 layers of 300 samples),
   and the time of 5000 epochs, with 1 torch thread and with the default thread count side
   by side (extrapolated from a time-capped run of up to 200 epochs, in chunks of <= 20,
   unless ``--train-epochs N``: N epochs in one call, 5000 gives the actual time); fine-tuning
   between layers (``core.finetune.finetune`` on one layer of about 150 samples with the
   settings of the installed model_adapter.yaml, its torch thread count included, and with
   every weight as well when that file fits the output offset only).
   Target: < 2 s (against the 45 s inter-layer budget), on the slowest repetition.
6. ``memory``: the node graph (``Graph(default_graph(sim=True, record=True))``, recorder
   included; ``record=False`` with ``--quick``, whose short run then also gives the
   node-graph throughput figure of section 4 instead of a ``waam build`` subprocess; a
   ROS_DOMAIN_ID of its own): the CPU the whole graph takes while idle (started, no build:
   15 s, 5 s with ``--quick``; target below 5 % of one core), the resident set size of
   each node process with its children after start-up, after a short run (one 1-layer build goal, strategy 'rnn'; 'baseline'
   with ``--quick``) and the peak
   sampled during it; whether torch is mapped into each process (``/proc/<pid>/maps``
   holds libtorch) and whether importing each node module in a fresh interpreter pulls in
   torch (``sys.modules``; not with ``--quick``). Target for cell_sim (it hosts the
   simulated hardware nodes), profile_processor (scanner), build_sequencer and
   geometry_controller (the log-log fallback and the QP need no torch): peak RSS
   < 120 MB (10^6 bytes) and no torch.
7. ``fronius``: the installed Fronius TPS/i driver as a process (its YAML, wall time)
   against ``fronius_fake`` in this process on the loopback: arc on through
   ``arc_enable``, then ProcessCommands at 10 Hz with a new wire feed setpoint each; the
   latency from publishing a command to the first Modbus write holding its setpoint
   register value. Target: p99 < the driver's poll period + 5 ms, none missing.

The model: the shipped size-16 RNN (``waam_model.defaults.resolve('', 'rnn16.pt')``). When it
is missing, a quick size-16 RNN is trained on ``core.dataset.make_synthetic`` data, saved
in ``DIR/model/`` and used by sections 1-3, 5 and 6 (passed to the nodes as
``model_path``); the output says so.

JSON keys (times in s, memory in bytes, rates as factors; STATS is
``{n, mean, sd, min, p50, p99, max}`` of per-sample times in s)::

    job 'bench', created (ISO 8601 UTC), quick (bool), seconds (wall time of the job),
    exit_status, files {markdown, json}
    machine   {cpu_model, cores_logical, cores_physical, cores_available, ram_bytes, python,
               torch, numpy, osqp, psutil, ros_distro, rmw, platform, date,
               loadavg_start, loadavg_end, torch_threads_default}
    model     {path, source ('shipped' or 'fallback'), structure, size, note}
    checks    [{section, name, value, unit, target, pass}]: every figure with a target
    inference {structures, sizes, steps, torch_threads, paper_gpu_ms [0.12, 0.20],
               results [{structure, size, torch STATS, numpy STATS, ratio_mean, ratio_p50}]}
    tick      {ticks, builds, layers, torch_threads, numpy STATS, numpy_predict STATS,
               numpy_control STATS, numpy_qp_solve STATS, torch STATS, torch_predict STATS,
               ratio_p50, ratio_p99, jacobian_max_diff, qp_status {status: count},
               reasons {reason: count}, target_p99_s, pass}
    e2e       {domain_id, periods, warmup, latency STATS, prediction_latency STATS,
               interarrival {n, mean, sd, max_dev}, boundary_loop {n, sd, max_dev, late_20ms}
               (lateness of this process's own boundary publishing),
               missing, fallback_commands, model_path, note, target_p99_s, pass,
               dds_floor {round_trip STATS, n_sent} (echo round trips, two hops),
               ratio_to_floor_p50 (latency p50 / 1.5 round trip p50: three hops)}
    sim       {inprocess {layers, sim_time_s, sim_time_source, sim_time_formula_s, wall_s,
                          rtf, rtf_formula, target, pass},
               graph {layers, dwell, returncode, wall_build_s, wall_total_s, startup_s,
                      sim_time_s, sim_time_source, rtf, layer_done_s [cumulative wall s],
                      success, target, pass},
               graph_recording {same keys as graph, plus bag, bag_duration_s (metadata),
                                bag_clock {first_arc_on_s, last_arc_off_s, span_s, layer_s,
                                dwell_s, dwell_min_s, dwell_mean_s, dwell_max_s} (sim clock,
                                from the wire_feed_state stamps), bag_sim_time_s (= span_s),
                                rtf_bag, compared_layers, wall_ratio_vs_nobag, note};
               with --quick graph comes from section 6's short run and graph_recording is
               {skipped}}
    training  {data {source, inputs, n_layers, n_samples, n_train, n_val, note},
               runs [{torch_threads, epochs_run, seconds, per_epoch_s, epochs_5000_s,
                      epochs_5000_source ('actual' or 'extrapolated')}]: 1 thread and the
               default thread count, side by side; torch_threads, epochs_run, seconds,
               per_epoch_s, epochs_5000_s, epochs_5000_source: those of the faster run,
               torch_threads_default,
               finetune {params, samples, repeats, seconds [...], median_s, max_s,
                         epochs_done [...], accepted [...], budget_s, target_s, pass},
               finetune_all_weights {the same keys, scope 'all'; when the node's is not}}
    memory    {domain_id, processes {name: {nodes, pid, rss_start, rss_after, rss_peak,
                                            children, torch_mapped}},
               import_check {module: torch imported (bool); empty with --quick},
               short_run {success, wall_s, layers_done, strategy, layers, record},
               targets {name: pass}, target_bytes, pass}
    fronius   {domain_id, commands, latency STATS, missing, poll_period_s, target_p99_s,
               pass}

A section that raised is ``{'error': text}``; one left out with ``--sections`` is
``{'skipped': reason}``.
"""
import argparse
import sys

from waam_tools.bench.common import Bench, controller_config, FULL_BUDGET_S, \
    machine_info, PERIOD, QUICK_BUDGET_S, SECTIONS, stats, TITLES
from waam_tools.bench.driver import render_markdown, run_bench, RUNNERS
from waam_tools.bench.e2e import bench_e2e, E2E_NOTE, E2E_P99_TARGET
from waam_tools.bench.inference import bench_inference, PAPER_GPU_MS, SIZES, STRUCTURES
from waam_tools.bench.memory import bench_memory, LIGHT_NODES, NODE_MODULES, RSS_TARGET
from waam_tools.bench.report import write_markdown
from waam_tools.bench.sim import bench_sim, graph_build_finish, graph_build_start, \
    GRAPH_RTF_TARGET, INPROCESS_RTF_TARGET
from waam_tools.bench.tick import bench_tick, TICK_P99_TARGET, TorchTick
from waam_tools.bench.training import bench_training, FINETUNE_BUDGET, FINETUNE_TARGET

__all__ = [
    'add_bench_parser', 'Bench', 'bench_e2e', 'bench_inference', 'bench_memory', 'bench_sim',
    'bench_tick', 'bench_training', 'controller_config', 'E2E_NOTE', 'E2E_P99_TARGET',
    'FINETUNE_BUDGET', 'FINETUNE_TARGET', 'FULL_BUDGET_S', 'GRAPH_RTF_TARGET',
    'graph_build_finish', 'graph_build_start', 'INPROCESS_RTF_TARGET', 'LIGHT_NODES',
    'machine_info', 'main', 'NODE_MODULES', 'PAPER_GPU_MS', 'PERIOD', 'QUICK_BUDGET_S',
    'RSS_TARGET', 'run_bench', 'RUNNERS', 'SECTIONS', 'SIZES', 'stats', 'STRUCTURES',
    'TICK_P99_TARGET', 'TITLES', 'TorchTick', 'write_markdown',
]


def add_bench_parser(subparsers) -> argparse.ArgumentParser:
    """Register `waam bench` on an argparse subparsers object; func returns the exit status."""
    p = subparsers.add_parser(
        'bench', help='benchmarks: inference, control tick, end to end over DDS, simulation '
                      'throughput, training, memory',
        description=__doc__.split('\n\n')[0] + ' See the module docstring of '
                    'waam_tools.bench for the sections and the JSON keys.')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default runs/bench-<time>)')
    p.add_argument('--json', default=None, metavar='PATH',
                   help='JSON file of the figures (default DIR/benchmarks.json)')
    p.add_argument('--quick', action='store_true',
                   help='reduced version for tests (< 60 s; figures not representative)')
    p.add_argument('--domain-id', type=int, default=None,
                   help='ROS_DOMAIN_ID of the node processes, N + 1 for the `waam build` '
                        'subprocesses (default: random in 201-231)')
    p.add_argument('--sections', default='', metavar='LIST',
                   help='comma-separated subset of %s (default: all)' % ','.join(SECTIONS))
    p.add_argument('--from-json', default=None, metavar='PATH',
                   help='measure nothing: write the BENCHMARKS.md of an earlier run\'s JSON '
                        'into the --out folder (default: the current folder)')
    p.add_argument('--train-epochs', type=int, default=None, metavar='N',
                   help='epochs actually trained for the 5000-epoch figure (default 200, '
                        'quick 10; 5000 measures it instead of extrapolating)')
    p.set_defaults(func=_bench_or_render)
    return p


def _bench_or_render(args) -> int:
    if args.from_json:
        return render_markdown(args.from_json, args.out)
    return run_bench(args)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='waam')
    sub = parser.add_subparsers(dest='job', required=True)
    add_bench_parser(sub)
    args = parser.parse_args(['bench'] + list(sys.argv[1:] if argv is None else argv))
    return args.func(args)
