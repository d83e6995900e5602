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
   order. Target: p99 < 0.2 ms.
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
   position and feeds the next layer's targets and the fine-tuning (shared notes,
   docs/ARCHITECTURE.md), so that is the end-to-end path measured. Target: p99 < 5 ms with
   no command missing.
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
   ROS_DOMAIN_ID of its own), resident set size of each node process with its children
   after start-up, after a short run (one 1-layer build goal, strategy 'rnn'; 'baseline'
   with ``--quick``) and the peak
   sampled during it; whether torch is mapped into each process (``/proc/<pid>/maps``
   holds libtorch) and whether importing each node module in a fresh interpreter pulls in
   torch (``sys.modules``; not with ``--quick``). Target for cell_sim (it hosts the
   simulated hardware nodes), profile_processor (scanner), build_sequencer and
   geometry_controller (the log-log fallback and the QP need no torch): peak RSS
   < 120 MB (10^6 bytes) and no torch.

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
               missing, fallback_commands, model_path, note, target_p99_s, pass}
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

A section that raised is ``{'error': text}``; one left out with ``--sections`` is
``{'skipped': reason}``.
"""
import argparse
import contextlib
import datetime
import io
import json
import math
import os
import platform
import random
import re
import subprocess
import sys
import threading
import time
import traceback

import numpy as np

SECTIONS = ('inference', 'tick', 'e2e', 'sim', 'training', 'memory')
TITLES = {
    'inference': '1. Single-step inference',
    'tick': '2. Control tick in process',
    'e2e': '3. End to end over DDS',
    'sim': '4. Simulation throughput',
    'training': '5. Training and fine-tuning',
    'memory': '6. Memory and torch imports',
}
STRUCTURES = ('rnn', 'lstm', 'gru', 'narx')
SIZES = (3, 8, 16, 64)
PAPER_GPU_MS = (0.12, 0.20)
TICK_P99_TARGET = 2e-4
E2E_P99_TARGET = 5e-3
INPROCESS_RTF_TARGET = 1000.0
GRAPH_RTF_TARGET = 20.0
FINETUNE_TARGET = 2.0
FINETUNE_BUDGET = 45.0
RSS_TARGET = 120e6
LIGHT_NODES = ('cell_sim', 'profile_processor', 'build_sequencer', 'geometry_controller')
NODE_MODULES = {
    'cell_sim': 'waam_sim_hw.cell_sim',
    'profile_processor': 'waam_scanner.profile_processor',
    'build_sequencer': 'waam_controller.build_sequencer',
    'geometry_controller': 'waam_controller.geometry_controller',
    'rnn_prediction': 'waam_model.rnn_prediction',
    'model_adapter': 'waam_model.model_adapter',
    'bag_recorder': 'waam_controller.bag_recorder',
}
FULL_BUDGET_S = 570.0
QUICK_BUDGET_S = 55.0
PERIOD = 0.1

E2E_NOTE = ('In this architecture the command of period k is triggered by the period '
            'boundary (wire_feed_state stamped t_k) through the prediction: wire_feed_state '
            '-> rnn_prediction -> prediction -> geometry_controller -> process_command. It is '
            'not triggered by bead_geometry: the measured geometry arrives late in path '
            'position (the scanner trails the torch) and feeds the next layer\'s targets and '
            'the fine-tuning (docs/ARCHITECTURE.md). That boundary-to-command path '
            'is the end-to-end path measured here.')


# ------------------------------------------------------------------------------ helpers
def stats(samples) -> dict:
    """``{n, mean, sd, min, p50, p99, max}`` of a list of numbers (NaN when empty)."""
    a = np.asarray([x for x in samples if x is not None and math.isfinite(x)], dtype=float)
    if a.size == 0:
        nan = float('nan')
        return {'n': 0, 'mean': nan, 'sd': nan, 'min': nan, 'p50': nan, 'p99': nan,
                'max': nan}
    return {'n': int(a.size), 'mean': float(a.mean()), 'sd': float(a.std()),
            'min': float(a.min()), 'p50': float(np.percentile(a, 50)),
            'p99': float(np.percentile(a, 99)), 'max': float(a.max())}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def _ms(x, digits=3) -> str:
    return 'n/a' if x is None or not math.isfinite(x) else '%.*f' % (digits, 1e3 * x)


def _us(x, digits=1) -> str:
    return 'n/a' if x is None or not math.isfinite(x) else '%.*f' % (digits, 1e6 * x)


def _num(x, digits=1) -> str:
    return 'n/a' if x is None or not math.isfinite(x) else '%.*f' % (digits, x)


def _mb(x) -> str:
    return 'n/a' if x is None else '%.1f' % (x / 1e6)


def _word(ok) -> str:
    return 'PASS' if ok else 'MISS'


def _yaml_params(ref: str) -> dict:
    """ros__parameters of the installed YAML file 'pkg:file.yaml' (first node in it)."""
    from waam_controller.graph import config_path, read_node_params
    return read_node_params(config_path(ref))


def controller_config():
    """ControllerConfig built from the installed geometry_controller.yaml, as the node does."""
    from waam_controller.core.qp import ControllerConfig
    return ControllerConfig.from_node_params(
        _yaml_params('waam_controller:geometry_controller.yaml')).validate()


def machine_info() -> dict:
    import osqp
    import psutil
    import torch
    cpu = ''
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                key, _, val = line.partition(':')
                if key.strip() in ('model name', 'Model', 'Hardware', 'cpu model'):
                    cpu = val.strip()
                    break
    except OSError:
        pass
    try:
        from importlib.metadata import version
        osqp_v = version('osqp')
    except Exception:  # noqa: B902
        osqp_v = getattr(osqp, '__version__', '?')
    try:
        avail = len(os.sched_getaffinity(0))
    except AttributeError:
        avail = os.cpu_count()
    return {
        'cpu_model': cpu or platform.processor() or '?',
        'cores_logical': os.cpu_count(),
        'cores_physical': psutil.cpu_count(logical=False),
        'cores_available': avail,
        'ram_bytes': int(psutil.virtual_memory().total),
        'python': platform.python_version(),
        'torch': torch.__version__,
        'numpy': np.__version__,
        'osqp': osqp_v,
        'psutil': psutil.__version__,
        'ros_distro': os.environ.get('ROS_DISTRO') or 'jazzy',
        'rmw': os.environ.get('RMW_IMPLEMENTATION', ''),
        'platform': platform.platform(),
        'date': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
        'loadavg_start': list(os.getloadavg()),
        'torch_threads_default': torch.get_num_threads(),
    }


class Bench:
    """State of one benchmark run: settings, the model, results and the checks."""

    def __init__(self, out: str, quick: bool, domain_id: int, train_epochs=None):
        self.out = out
        self.quick = quick
        self.domain_id = domain_id
        self.train_epochs = train_epochs
        self.t0 = time.monotonic()
        self.budget = QUICK_BUDGET_S if quick else FULL_BUDGET_S
        self.checks = []
        self._model = None
        self.model_info = None
        # e2e and memory use domain_id, the `waam build` subprocesses the next one.
        self.build_domain_id = domain_id + 1 if domain_id < 232 else domain_id - 1
        self.quick_graph = None  # quick: section 4's graph figure from section 6's run

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def check(self, section, name, value, unit, target, ok, shown=None):
        c = {'section': section, 'name': name, 'value': value, 'unit': unit,
             'target': target, 'pass': bool(ok)}
        c['shown'] = shown or _shown(c)
        self.checks.append(c)
        print('  %-56s %16s   target %-20s %s' % (name, c['shown'], target, _word(ok)),
              flush=True)

    def ros_env(self, domain_id=None) -> dict:
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id if domain_id is None else domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['PYTHONUNBUFFERED'] = '1'
        return env

    # ------------------------------------------------------------------------ model
    def model(self):
        """(ProcessModel, info): the shipped size-16 RNN, or a quick one trained here."""
        if self._model is not None:
            return self._model, self.model_info
        from waam_model.core.io import load_model, ModelFileError, save_model
        from waam_model.defaults import DEFAULT_RNN, resolve
        path = resolve('', DEFAULT_RNN)
        try:
            model, meta = load_model(path)
            self.model_info = {'path': path, 'source': 'shipped', 'structure': model.structure,
                               'size': model.size, 'note': 'shipped model %s' % path}
        except ModelFileError as err:
            import torch
            from waam_model.core.dataset import compute_normalisation, make_synthetic
            from waam_model.core.models import make_model
            from waam_model.core.training import train
            seqs = make_synthetic(n_seq=20, n_steps=150, seed=0)
            model = make_model('rnn', 16, compute_normalisation(seqs), seed=0)
            epochs = 30 if self.quick else 300
            threads = torch.get_num_threads()
            torch.set_num_threads(1)
            train(model, seqs, epochs=epochs, progress=False)
            torch.set_num_threads(threads)
            model.eval()
            stem = os.path.join(os.path.abspath(self.out), 'model', 'rnn16-bench')
            path = str(save_model(model, stem, {'metrics': {'epochs': epochs}}))
            model, _ = load_model(path)
            self.model_info = {
                'path': path, 'source': 'fallback', 'structure': 'rnn', 'size': 16,
                'note': ('shipped model missing (%s): a quick size-16 RNN was trained on '
                         'core.dataset.make_synthetic data (20 layers x 150 samples, %d epochs) '
                         'and used instead, saved as %s' % (err, epochs, path))}
        print('model: %s' % self.model_info['note'], flush=True)
        self._model = model
        return model, self.model_info


# -------------------------------------------------------------------- 1. inference
def bench_inference(b: Bench) -> dict:
    import torch
    from waam_model.core.fastpath import OnlinePredictor, random_inputs
    from waam_model.core.models import make_model
    base, _ = b.model()
    norm = base.normalisation()
    steps = 100 if b.quick else 2000
    block = 50
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    results = []
    try:
        for size in SIZES:
            for st in STRUCTURES:
                model = make_model(st, size, norm, seed=0).eval()
                pred = OnlinePredictor.from_model(model)
                u = random_inputs(model, steps + block, seed=size)
                ut = torch.as_tensor(u, dtype=model.u_mean.dtype)
                t_np, t_th = [], []
                pc = time.perf_counter_ns
                with torch.no_grad():
                    pred.reset()
                    state = model.initial_state(1)
                    for k in range(block):  # warm-up
                        pred.step(u[k])
                        _, state = model.step(ut[k:k + 1], state)
                    for start in range(0, steps, block):
                        pred.reset()
                        for k in range(start, start + block):
                            t = pc()
                            pred.step(u[k])
                            t_np.append(pc() - t)
                        state = model.initial_state(1)
                        for k in range(start, start + block):
                            t = pc()
                            _, state = model.step(ut[k:k + 1], state)
                            t_th.append(pc() - t)
                s_np = stats(np.array(t_np) * 1e-9)
                s_th = stats(np.array(t_th) * 1e-9)
                results.append({'structure': st, 'size': size, 'torch': s_th, 'numpy': s_np,
                                'ratio_mean': s_th['mean'] / s_np['mean'],
                                'ratio_p50': s_th['p50'] / s_np['p50']})
    finally:
        torch.set_num_threads(threads)
    out = {'structures': list(STRUCTURES), 'sizes': list(SIZES), 'steps': steps,
           'torch_threads': 1, 'paper_gpu_ms': list(PAPER_GPU_MS), 'results': results}
    print('  mean per step [ms], torch single step / numpy fast path (ratio torch/numpy):')
    print('  %5s ' % 'size' + ''.join('%26s' % s for s in STRUCTURES))
    for size in SIZES:
        row = [r for r in results if r['size'] == size]
        print('  %5d ' % size + ''.join(
            '%26s' % ('%s / %s (%.1fx)' % (_ms(r['torch']['mean']), _ms(r['numpy']['mean']),
                                            r['ratio_mean'])) for r in row))
    r16 = next(r for r in results if r['structure'] == 'rnn' and r['size'] == 16)
    ok = r16['numpy']['mean'] <= PAPER_GPU_MS[0] * 1e-3
    b.check('inference', 'rnn16 numpy fast path mean per step (CPU)', r16['numpy']['mean'],
            's', '<= 0.12 ms (paper, GPU)', ok)
    return out


# ------------------------------------------------------------------------- 2. tick
class TorchTick:
    """The torch per-tick path: single step for the state, autograd Jacobian about u_prev."""

    def __init__(self, model):
        import torch
        self.torch = torch
        self.m = model
        self.state = None

    def reset(self):
        self.state = self.m.initial_state(1)

    def advance(self, u):
        torch = self.torch
        with torch.no_grad():
            _, self.state = self.m.step(torch.as_tensor(np.asarray(u), dtype=torch.float32)
                                        .reshape(1, 2), self.state)

    def predict(self, u):
        torch = self.torch
        ur = torch.as_tensor(np.asarray(u), dtype=torch.float32).reshape(1, 2)
        ur.requires_grad_(True)
        with torch.enable_grad():
            y, _ = self.m.step(ur, self.state)
            g0, = torch.autograd.grad(y[0, 0], ur, retain_graph=True)
            g1, = torch.autograd.grad(y[0, 1], ur)
        jac = torch.cat([g0, g1]).numpy().astype(float)
        return y.detach()[0].numpy().astype(float), jac

    def step(self, u):
        self.advance(u)
        return self.predict(u)


def bench_tick(b: Bench) -> dict:
    import torch
    from waam_controller.core.strategies import make_strategy, TickContext
    from waam_controller.core.targets import (increment_target, LayerPlanner, PreviousLayer,
                                              target_position)
    from waam_model.core.fastpath import OnlinePredictor
    from waam_sim_hw.core.build import run_open_loop_build
    from waam_sim_hw.core.plant import ThinWallPlant
    from waam_sim_hw.core.robot import SimRobot
    model, _ = b.model()
    cfg = controller_config()
    seq = _yaml_params('waam_controller:build_sequencer.yaml')
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    min_ticks = 300 if b.quick else 5000
    layers_per_build = 2 if b.quick else 25
    pred = OnlinePredictor.from_model(model)
    tpath = TorchTick(model)
    strat_np = make_strategy('rnn', cfg)
    strat_th = make_strategy('rnn', cfg)
    u_nom = np.array(cfg.u_nominal, dtype=float)
    w_star = float(seq.get('target_width', cfg.target[1]))
    rec = {'np': [], 'np_pred': [], 'np_ctl': [], 'np_qp': [], 'th': [], 'th_pred': []}
    qp_status, reasons = {}, {}
    jdiff = [0.0]
    pc = time.perf_counter_ns
    builds, layers = 0, 0
    state = {}

    def tick(path, strat, k, s_now, layer_ctx, is_np):
        u_prev = state['u_prev']
        t0 = pc()
        ybar, jac = path.predict(u_prev) if k == 0 else path.step(u_prev)
        t1 = pc()
        grid, h_tgt, direction, length, prev = layer_ctx
        s_t = target_position(s_now, float(u_prev[0]), PERIOD, direction, length)
        dh = float(increment_target(np.interp(s_t, grid, h_tgt), prev.at(s_t),
                                    cfg.dh_max_target))
        start = 0.0 if direction > 0 else length
        ctx = TickContext(u_prev=u_prev, y_target=np.array([dh, w_star]),
                          prediction=(ybar, jac), prediction_age_s=0.0, now=k * PERIOD,
                          path_fraction=abs(s_t - start) / length)
        out = strat.step(ctx)
        t2 = pc()
        if is_np:
            rec['np'].append(t2 - t0)
            rec['np_pred'].append(t1 - t0)
            rec['np_ctl'].append(t2 - t1)
            last = getattr(strat.qp, 'last_result', None)
            rec['np_qp'].append(1e9 * last.solve_time if last is not None else float('nan'))
            qp_status[out.qp_status] = qp_status.get(out.qp_status, 0) + 1
            reasons[out.reason.value] = reasons.get(out.reason.value, 0) + 1
        else:
            rec['th'].append(t2 - t0)
            rec['th_pred'].append(t1 - t0)
        return out, jac

    try:
        while len(rec['np']) < min_ticks:
            plant = ThinWallPlant.from_preset(None)
            planner = LayerPlanner(length=plant.length, width=w_star,
                                   total_height=float(seq.get('target_height', 0.05)),
                                   layer_height=float(seq.get('layer_height', 0.0018)))
            grid = np.arange(0.0, plant.length + 1e-12, float(seq.get('grid_step', 0.0005)))

            def input_fn(layer, k, s):
                if k == 0:
                    pred.reset()
                    tpath.reset()
                    strat_np.reset_layer(u_nom)
                    strat_th.reset_layer(u_nom)
                    state['u_prev'] = u_nom.copy()
                    s_map, h_map = plant.height_map()
                    prev = PreviousLayer(s_map, h_map, substrate=layer == 0)
                    state['layer'] = (grid, planner.target_height(layer, grid),
                                      1 if layer % 2 == 0 else -1, plant.length, prev)
                lc = state['layer']
                if k % 2 == 0:
                    out, j_np = tick(pred, strat_np, k, s, lc, True)
                    _, j_th = tick(tpath, strat_th, k, s, lc, False)
                else:
                    _, j_th = tick(tpath, strat_th, k, s, lc, False)
                    out, j_np = tick(pred, strat_np, k, s, lc, True)
                scale = max(float(np.max(np.abs(j_np))), 1e-12)
                jdiff[0] = max(jdiff[0], float(np.max(np.abs(j_np - j_th))) / scale)
                state['u_prev'] = np.array(out.u, dtype=float)
                return float(out.u[0]), float(out.u[1])

            run_open_loop_build(plant, SimRobot(), n_layers=layers_per_build,
                                dwell=float(seq.get('dwell', 45.0)), seed=builds,
                                input_fn=input_fn)
            builds += 1
            layers += layers_per_build
    finally:
        torch.set_num_threads(threads)
    s = {k: stats(np.array(v, dtype=float) * 1e-9) for k, v in rec.items()}
    ok = s['np']['p99'] < TICK_P99_TARGET
    out = {'ticks': s['np']['n'], 'builds': builds, 'layers': layers, 'torch_threads': 1,
           'numpy': s['np'], 'numpy_predict': s['np_pred'], 'numpy_control': s['np_ctl'],
           'numpy_qp_solve': s['np_qp'],
           'torch': s['th'], 'torch_predict': s['th_pred'],
           'ratio_p50': s['th']['p50'] / s['np']['p50'],
           'ratio_p99': s['th']['p99'] / s['np']['p99'],
           'jacobian_max_diff': jdiff[0], 'qp_status': qp_status, 'reasons': reasons,
           'target_p99_s': TICK_P99_TARGET, 'pass': ok}
    print('  %d ticks on %d closed-loop layers; numpy path p50 %s us (predictor %s, target + '
          'QP + supervisor %s, of which OneStepQP.solve %s), torch path p50 %s us, p99 %s us; '
          'torch/numpy p50 %.1fx, p99 %.1fx'
          % (out['ticks'], layers, _us(s['np']['p50']), _us(s['np_pred']['p50']),
             _us(s['np_ctl']['p50']), _us(s['np_qp']['p50']), _us(s['th']['p50']),
             _us(s['th']['p99']),
             out['ratio_p50'], out['ratio_p99']))
    b.check('tick', 'control tick p99 (numpy path + OSQP, in process)', s['np']['p99'], 's',
            '< 0.2 ms', ok, shown='%s ms' % _ms(s['np']['p99']))
    return out


# -------------------------------------------------------------------------- 3. e2e
def bench_e2e(b: Bench) -> dict:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from waam_common import qos
    from waam_common.stamps import to_ns, to_stamp
    from waam_controller.graph import Graph, NodeSpec
    from waam_interfaces.msg import (LayerPlan, ModelPrediction, ProcessCommand, TorchState,
                                     WireFeedState)
    _, info = b.model()
    seq = _yaml_params('waam_controller:build_sequencer.yaml')
    cfg = controller_config()
    length = 0.11
    model_extra = [] if info['source'] == 'shipped' else ['-p', 'model_path:=%s' % info['path']]
    specs = [
        NodeSpec('waam_model', 'rnn_prediction', ['waam_model:rnn_prediction.yaml'],
                 ['-p', 'use_sim_time:=false'] + model_extra),
        NodeSpec('waam_controller', 'geometry_controller',
                 ['waam_controller:geometry_controller.yaml'], ['-p', 'use_sim_time:=false']),
    ]
    warmup = 5
    periods = 20 if b.quick else 300
    n_total = warmup + periods
    graph = Graph(specs, os.path.join(b.out, 'e2e', 'logs'), b.ros_env())
    graph.start()
    ctx = None
    try:
        graph.wait_ready(120.0)
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=b.domain_id)
        node = rclpy.create_node('waam_bench_e2e', context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        plan_pub = node.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
        wfs_pub = node.create_publisher(WireFeedState, 'wire_feed_state', qos.CONTROL)
        torch_pub = node.create_publisher(TorchState, 'torch_state', qos.STATE)
        cmd_recv, pred_recv = {}, {}
        pc = time.perf_counter

        def on_cmd(msg):
            t = pc()
            key = to_ns(msg.header.stamp)
            if key not in cmd_recv:
                cmd_recv[key] = (t, msg)

        def on_pred(msg):
            t = pc()
            pred_recv.setdefault(to_ns(msg.header.stamp), t)
        node.create_subscription(ProcessCommand, 'process_command', on_cmd, qos.CONTROL)
        node.create_subscription(ModelPrediction, 'prediction', on_pred, qos.CONTROL)
        end = time.monotonic() + 60.0
        while time.monotonic() < end and not (
                wfs_pub.get_subscription_count() >= 2 and plan_pub.get_subscription_count() >= 1
                and torch_pub.get_subscription_count() >= 1
                and node.count_publishers('/process_command') >= 1
                and node.count_publishers('/prediction') >= 1):
            ex.spin_once(timeout_sec=0.05)
        if wfs_pub.get_subscription_count() < 2:
            raise RuntimeError('the two nodes did not discover the bench within 60 s')
        plan = LayerPlan()
        plan.build_id, plan.strategy, plan.layer, plan.n_layers = 'bench', 'rnn', 0, 1
        plan.direction, plan.path_length = 1, length
        plan.target_width = float(seq.get('target_width', 0.0052))
        grid = np.arange(0.0, length + 1e-12, 0.0005)
        plan.s = grid.tolist()
        plan.target_height = [float(seq.get('layer_height', 0.0018))] * len(grid)
        plan.previous_height = [0.0] * len(grid)
        plan.start_time = 0.0
        plan.active = True
        plan_pub.publish(plan)
        plan_pub.wait_for_all_acked(Duration(seconds=5))

        def wait_until(t):
            while True:
                rem = t - pc()
                if rem <= 0.0:
                    return
                ex.spin_once(timeout_sec=rem)
        wait_until(pc() + 0.5)
        u_nom = np.array(cfg.u_nominal, dtype=float)
        s_pos = 0.0
        t_pub = {}
        pub_times = []
        t_start = pc() + 0.1
        last_u = u_nom.copy()
        for k in range(n_total):
            tb = t_start + k * PERIOD
            wait_until(tb)
            stamp_ns = int(round(k * PERIOD * 1e9))
            got = cmd_recv.get(int(round((k - 1) * PERIOD * 1e9)))
            if k > 0 and got is not None:
                last_u = np.array([got[1].torch_speed, got[1].wire_feed_rate])
            if k > 0:
                s_pos = min(s_pos + float(last_u[0]) * PERIOD, length)
            ts = TorchState()
            ts.header.stamp = to_stamp(k * PERIOD)
            ts.layer, ts.direction, ts.s = 0, 1, s_pos
            ts.speed = ts.commanded_speed = float(last_u[0])
            ts.path_length, ts.moving, ts.at_path_end = length, s_pos < length, s_pos >= length
            torch_pub.publish(ts)
            msg = WireFeedState()
            msg.header.stamp = to_stamp(k * PERIOD)
            msg.layer, msg.period = 0, k
            msg.commanded = msg.applied = float(last_u[1])
            msg.clipped, msg.arc_on = False, True
            t = pc()
            wfs_pub.publish(msg)
            t_pub[stamp_ns] = t
            pub_times.append(t - tb)
            for j in range(1, 5):  # torch_state at 50 Hz in between
                wait_until(tb + j * 0.02)
                ts.header.stamp = to_stamp(k * PERIOD + j * 0.02)
                ts.s = min(s_pos + float(last_u[0]) * j * 0.02, length)
                torch_pub.publish(ts)
        wait_until(pc() + 1.0)
        keys = sorted(t_pub)[warmup:]
        lat = [cmd_recv[k][0] - t_pub[k] for k in keys if k in cmd_recv]
        plat = [pred_recv[k] - t_pub[k] for k in keys if k in pred_recv]
        arr = [cmd_recv[k][0] for k in keys if k in cmd_recv]
        ia = np.diff(arr) if len(arr) > 1 else np.array([])
        dev = ia - PERIOD
        bl = np.array(pub_times[warmup:])
        missing = sum(1 for k in keys if k not in cmd_recv)
        fallbacks = sum(1 for k in keys if k in cmd_recv
                        and cmd_recv[k][1].mode != ProcessCommand.MODE_NOMINAL)
        node.destroy_node()
    finally:
        if ctx is not None:
            rclpy.try_shutdown(context=ctx)
        graph.stop()
    s_lat = stats(lat)
    ok = s_lat['p99'] < E2E_P99_TARGET and missing == 0
    out = {'domain_id': b.domain_id, 'periods': len(keys), 'warmup': warmup,
           'latency': s_lat, 'prediction_latency': stats(plat),
           'interarrival': {'n': int(ia.size),
                            'mean': float(ia.mean()) if ia.size else float('nan'),
                            'sd': float(ia.std()) if ia.size else float('nan'),
                            'max_dev': float(np.max(np.abs(dev))) if dev.size else float('nan')},
           'boundary_loop': {'n': int(bl.size), 'sd': float(bl.std()) if bl.size else None,
                             'max_dev': float(np.max(np.abs(bl))) if bl.size else None,
                             'late_20ms': int(np.sum(bl > 0.02))},
           'missing': missing, 'fallback_commands': fallbacks, 'model_path': info['path'],
           'note': E2E_NOTE, 'target_p99_s': E2E_P99_TARGET, 'pass': ok}
    print('  %d periods (after %d warm-up): boundary -> prediction p50 %s ms; boundary -> '
          'command p50 %s ms, p99 %s ms, max %s ms; %d missing, %d fallback commands'
          % (len(keys), warmup, _ms(out['prediction_latency']['p50']), _ms(s_lat['p50']),
             _ms(s_lat['p99']), _ms(s_lat['max']), missing, fallbacks))
    print('  10 Hz loop: command inter-arrival SD %s ms, max deviation from 100 ms %s ms '
          '(boundary publishing: SD %s ms, max lateness %s ms)'
          % (_ms(out['interarrival']['sd']), _ms(out['interarrival']['max_dev']),
             _ms(out['boundary_loop']['sd']), _ms(out['boundary_loop']['max_dev'])))
    print('  note: ' + E2E_NOTE)
    b.check('e2e', 'boundary -> process_command latency p99 over DDS', s_lat['p99'], 's',
            '< 5 ms, none missing', ok, shown='%s ms, %d missing' % (_ms(s_lat['p99']),
                                                                     missing))
    return out


# -------------------------------------------------------------------------- 4. sim
def _layer_times(stdout: str) -> list:
    return [float(m.group(3)) for m in
            re.finditer(r'layer\s+(\d+)/(\d+) done.*\(([\d.]+) s\)', stdout)]


def graph_build_start(b: Bench, layers: int, record: bool, name: str) -> dict:
    """Start `waam build --strategy baseline` in a subprocess; finish with graph_build_finish."""
    dwell = 45.0
    run_dir = os.path.join(b.out, name)
    js = run_dir + '.json'
    cmd = [sys.executable, '-m', 'waam_controller.cli', 'build', '--strategy', 'baseline',
           '--layers', str(layers), '--dwell', str(dwell), '--out', run_dir, '--json', js,
           '--domain-id', str(b.build_domain_id)] + ([] if record else ['--no-bag'])
    log_path = os.path.join(b.out, name + '.log')
    log = open(log_path, 'w')
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True,
                            env=b.ros_env(b.build_domain_id))
    log.close()
    return {'proc': proc, 'cmd': cmd, 't0': t0, 'json': js, 'log': log_path,
            'layers': layers, 'dwell': dwell, 'record': record}


def graph_build_finish(h: dict, timeout: float = 1500.0) -> dict:
    proc = h['proc']
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(2)
        try:
            proc.wait(20.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    wall_total = time.monotonic() - h['t0']
    with open(h['log']) as f:
        text = f.read()
    res = {}
    if os.path.exists(h['json']):
        with open(h['json']) as f:
            res = json.load(f)
    out = _graph_figures(res, h['layers'], h['dwell'], h['record'], _layer_times(text),
                         wall_total, proc.returncode)
    out.update({'command': ' '.join(h['cmd']), 'log': h['log']})
    if proc.returncode != 0:
        out['error'] = text[-2000:]
    if h['record']:
        out['bag'] = res.get('bag')
        out['bag_duration_s'] = _bag_duration(res.get('bag'))
        clock = _bag_clock(res.get('bag'))
        out['bag_clock'] = clock
        bs, wall = clock.get('span_s'), out['wall_build_s']
        out['bag_sim_time_s'] = bs
        out['rtf_bag'] = bs / wall if bs and math.isfinite(wall) else float('nan')
    return out


def _graph_figures(res, layers, dwell, record, layer_times, wall_total, returncode) -> dict:
    """Figures of a graph build from its result dict (that of `waam build --json`)."""
    seq = _yaml_params('waam_controller:build_sequencer.yaml')
    cfg = controller_config()
    sim = layers * float(seq.get('length', 0.11)) / cfg.u_nominal[0] + (layers - 1) * dwell
    wall = float(res.get('wall_time', float('nan')))
    return {'layers': layers, 'dwell': dwell, 'record': record, 'returncode': returncode,
            'success': bool(res.get('success', False)),
            'layers_done': res.get('layers_done', 0),
            'wall_build_s': wall, 'wall_total_s': wall_total,
            'startup_s': wall_total - wall if math.isfinite(wall) else float('nan'),
            'sim_time_s': sim,
            'sim_time_source': 'formula: layers * L_path / v_T + (layers - 1) * dwell '
                               '(L_path from build_sequencer.yaml, v_T = nominal_input of '
                               'geometry_controller.yaml, held by the baseline)',
            'rtf': sim / wall if wall and math.isfinite(wall) else float('nan'),
            'layer_done_s': layer_times}


def _bag_clock(path) -> dict:
    """The build on the sim clock from the bag's wire_feed_state stamps: first arc on to last
    arc off, and each layer's arc-on time and the dwell (arc off to the next arc on), s."""
    if not path:
        return {}
    try:
        from pathlib import Path
        from rosbags.highlevel import AnyReader
        from waam_common.bag_types import waam_typestore
        on, off, prev = [], [], False
        with AnyReader([Path(path)], default_typestore=waam_typestore()) as reader:
            conns = [c for c in reader.connections if c.topic.endswith('/wire_feed_state')]
            for conn, _, raw in reader.messages(connections=conns):
                m = reader.deserialize(raw, conn.msgtype)
                if bool(m.arc_on) != prev:
                    t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                    (on if m.arc_on else off).append(t)
                    prev = bool(m.arc_on)
    except Exception as err:  # noqa: B902 -- a figure for the report, not essential
        return {'error': str(err)}
    if not on or not off:
        return {}
    layers = [b_ - a for a, b_ in zip(on, off)]
    dwell = [on[i + 1] - off[i] for i in range(min(len(on) - 1, len(off)))]
    return {'first_arc_on_s': on[0], 'last_arc_off_s': off[-1], 'span_s': off[-1] - on[0],
            'layer_s': layers, 'dwell_s': dwell,
            'dwell_min_s': min(dwell) if dwell else None,
            'dwell_mean_s': float(np.mean(dwell)) if dwell else None,
            'dwell_max_s': max(dwell) if dwell else None}


def _bag_duration(path):
    """Duration of a rosbag2 bag on its recording clock (the sim clock here), s."""
    import yaml
    if not path:
        return None
    try:
        with open(os.path.join(path, 'metadata.yaml')) as f:
            info = yaml.safe_load(f)['rosbag2_bagfile_information']
        return float(info['duration']['nanoseconds']) * 1e-9
    except (OSError, KeyError, TypeError, ValueError):
        return None


def bench_sim(b: Bench) -> dict:
    from waam_sim_hw.core.build import run_open_loop_build
    from waam_sim_hw.core.plant import ThinWallPlant
    from waam_sim_hw.core.robot import SimRobot
    cfg = controller_config()
    out = {}
    n = 25
    dwell = 45.0
    r = run_open_loop_build(ThinWallPlant.from_preset(None), SimRobot(), n_layers=n,
                            torch_speed=cfg.u_nominal[0], wire_feed_rate=cfg.u_nominal[1],
                            dwell=dwell)
    plant_len = 0.11
    formula = n * plant_len / cfg.u_nominal[0] + (n - 1) * dwell
    ok = r.real_time_factor >= INPROCESS_RTF_TARGET
    out['inprocess'] = {
        'layers': n, 'sim_time_s': r.sim_time,
        'sim_time_source': 'BuildResult.sim_time: control periods run + a dwell after every '
                           'layer', 'sim_time_formula_s': formula, 'wall_s': r.wall_time,
        'rtf': r.real_time_factor, 'rtf_formula': formula / r.wall_time,
        'target': INPROCESS_RTF_TARGET, 'pass': ok}
    print('  in process: %d layers, %.0f s simulated (%.0f s by the formula) in %.2f s wall'
          % (n, r.sim_time, formula, r.wall_time))
    b.check('sim', 'in-process 25-layer build real-time factor', r.real_time_factor, 'x',
            '>= 1000x', ok, shown='%.0fx' % r.real_time_factor)
    # graph, no recording
    lg = 1 if b.quick else 25
    if b.quick and b.quick_graph is not None:
        g = b.quick_graph
    else:
        g = graph_build_finish(graph_build_start(b, lg, False, 'graph-nobag'))
    g['target'] = GRAPH_RTF_TARGET
    g['pass'] = bool(g['success'] and g['rtf'] >= GRAPH_RTF_TARGET)
    out['graph'] = g
    print('  node graph, no bag: %d layer(s), %.0f s simulated in %.1f s of build (+ %s s '
          'start-up), exit %d%s' % (lg, g['sim_time_s'], g['wall_build_s'],
                                    _num(g['startup_s']), g['returncode'],
                                    ('; ' + g['note']) if g.get('note') else ''))
    b.check('sim', 'node-graph build real-time factor (%d layer%s, no bag%s)'
            % (lg, 's' if lg > 1 else '', ', quick' if b.quick else ''), g['rtf'], 'x',
            '>= 20x', g['pass'],
            shown='%.1fx' % g['rtf'])
    # graph, recording on: as many layers as the budget allows
    remaining = b.budget - b.elapsed()
    per_layer = (g['wall_build_s'] / lg) if g['success'] else float('nan')
    startup = g['startup_s'] if math.isfinite(g.get('startup_s', float('nan'))) else 15.0
    if math.isfinite(per_layer):
        lr = int(min(lg, max(0, math.floor((remaining - startup - 5.0) / (1.3 * per_layer)))))
    else:
        lr = lg
    if lr < 1 and not b.quick:
        lr = 1
    if b.quick or lr < 1:
        out['graph_recording'] = {'skipped': 'quick mode (the comparison runs in the full job)'
                                  if b.quick else 'no time left (%.0f s)' % remaining}
        print('  node graph with recording: skipped (%s)'
              % out['graph_recording']['skipped'])
        return out
    gr = graph_build_finish(graph_build_start(b, lr, True, 'graph-bag'))
    note = ''
    t_nobag = g['layer_done_s'][lr - 1] if len(g['layer_done_s']) >= lr else float('nan')
    t_bag = gr['layer_done_s'][lr - 1] if len(gr['layer_done_s']) >= lr else float('nan')
    if lr < lg:
        note = ('recording run reduced to %d layers to fit the 10-minute budget; compared '
                'with the first %d layers of the no-bag build (wall time at the end of that '
                'layer, from the progress lines)' % (lr, lr))
    gr.update({'compared_layers': lr, 'wall_ratio_vs_nobag': t_bag / t_nobag,
               'note': note or 'same number of layers as the no-bag build'})
    out['graph_recording'] = gr
    bc = gr.get('bag_clock') or {}
    if bc.get('dwell_s'):
        print('  bag (sim clock): first arc on %.0f s, last arc off %.0f s, span %.0f s; '
              'dwell between layers %.0f-%.0f s (mean %.0f s; asked %.0f s)'
              % (bc['first_arc_on_s'], bc['last_arc_off_s'], bc['span_s'], bc['dwell_min_s'],
                 bc['dwell_max_s'], bc['dwell_mean_s'], gr['dwell']))
    print('  node graph, recording on: %d layers, %.0f s simulated (bag clock span: %s s) in '
          '%.1f s of build: %.1fx real time; wall %.2fx that of the no-bag build over the same '
          '%d layers%s' % (lr, gr['sim_time_s'], '%.0f' % gr['bag_sim_time_s']
                           if gr['bag_sim_time_s'] else 'n/a', gr['wall_build_s'], gr['rtf'],
                           gr['wall_ratio_vs_nobag'], lr, ('; ' + note) if note else ''))
    return out


# --------------------------------------------------------------------- 5. training
def _campaign_sequences(folder: str):
    """Layers of the default campaign: via load_sequences, or bag by bag if that fails."""
    from waam_model.data.sources import find_bags, load_sequences, read_bag_sequences
    try:
        return load_sequences([folder]), 'waam_model.data.sources.load_sequences'
    except ValueError as err:
        seqs = {}
        for bag in find_bags(folder):
            try:
                got = read_bag_sequences(bag)
            except Exception:  # noqa: B902 -- a bag being written may not be readable
                continue
            for q in got:
                seqs[q.key] = q  # a key seen twice: keep the last (the bag's own layer)
        if not seqs:
            raise
        return list(seqs.values()), ('load_sequences refused the data (%s); read bag by bag '
                                     'with read_bag_sequences, duplicate (build, layer) keys '
                                     'dropped (last kept)' % err)


def bench_training(b: Bench) -> dict:
    import torch
    from waam_model.core.dataset import compute_normalisation, make_synthetic, split_by_group
    from waam_model.core.finetune import finetune
    from waam_model.core.models import make_model
    folder = os.path.join('runs', 'campaign-default', 'bags')
    note = ''
    seqs = None
    if os.path.isdir(folder):
        try:
            seqs, note = _campaign_sequences(folder)
            source = 'campaign'
        except Exception as err:  # noqa: B902
            note = 'campaign data unreadable (%s); ' % err
    if seqs is None:
        seqs = make_synthetic(n_seq=63, n_steps=300, seed=0, n_builds=21)
        source = 'synthetic'
        note += ('synthetic data of the size of a default campaign (21 walls x 3 layers = 63 '
                 'layers x 300 samples, core.dataset.make_synthetic)')
    tr, va = split_by_group(seqs, 0.2, seed=0, by='layer')
    data = {'source': source, 'inputs': os.path.abspath(folder) if source == 'campaign'
            else None, 'n_layers': len(seqs), 'n_samples': int(sum(len(q) for q in seqs)),
            'n_train': len(tr), 'n_val': len(va), 'note': note}
    print('  data: %s, %d layers, %d samples (%d train / %d validation layers); %s'
          % (source, data['n_layers'], data['n_samples'], len(tr), len(va), note))
    threads = torch.get_num_threads()
    norm = compute_normalisation(tr)
    runs = []
    settings = [1] + ([threads] if threads > 1 else [])
    for th in settings:
        if b.train_epochs:
            cap_e, cap_s = b.train_epochs, math.inf
        elif th == 1:
            cap_e, cap_s = (10, 2.0) if b.quick else (200, 40.0)
        else:
            cap_e, cap_s = (4, 2.0) if b.quick else (100, 40.0)
        runs.append(_timed_training(make_model('rnn', 16, norm, seed=0), tr, va, th, cap_e,
                                    cap_s, chunk=2 if b.quick else 20))
    torch.set_num_threads(threads)
    best = min(runs, key=lambda r: r['per_epoch_s'])
    out = {'data': data, 'runs': runs, 'torch_threads': best['torch_threads'],
           'torch_threads_default': threads, 'epochs_run': best['epochs_run'],
           'seconds': best['seconds'], 'per_epoch_s': best['per_epoch_s'],
           'epochs_5000_s': best['epochs_5000_s'],
           'epochs_5000_source': best['epochs_5000_source']}
    for r in runs:
        print('  training, %d torch thread(s): %d epochs in %.1f s = %.1f ms per epoch; 5000 '
              'epochs: %.0f s (%s)' % (r['torch_threads'], r['epochs_run'], r['seconds'],
                                       1e3 * r['per_epoch_s'], r['epochs_5000_s'],
                                       r['epochs_5000_source']))
    # fine-tuning between layers: the node's settings, and every weight (the paper's wording,
    # the slow case) when the node fits the offset only
    p = _yaml_params('waam_model:model_adapter.yaml')
    base, _ = b.model()
    layer = min(seqs, key=lambda q: abs(len(q) - 150))
    repeats = 1 if b.quick else 5
    scopes = [p.get('scope', 'all')] + (['all'] if p.get('scope', 'all') != 'all' else [])
    torch.set_num_threads(int(p.get('threads', 1)))
    try:
        for scope in scopes:
            secs, done, acc = [], [], []
            for _ in range(repeats):
                r = finetune(base, [layer], lam=p['regularisation'], epochs=p['epochs'],
                             lr=p['learning_rate'], holdout_frac=p['holdout_fraction'],
                             seed=p['seed'], max_seconds=p['max_seconds'], scope=scope,
                             max_sensitivity_ratio=p.get('max_sensitivity_ratio', 0.0))
                secs.append(r.seconds)
                done.append(len(r.loss))
                acc.append(bool(r.accepted))
            # the offset of a recurrent model is solved in one step (2 loss values)
            complete = scope != 'all' or min(done) == int(p['epochs'])
            ok = max(secs) < FINETUNE_TARGET and complete
            params = {k: p[k] for k in ('regularisation', 'epochs', 'learning_rate',
                                        'holdout_fraction', 'max_seconds',
                                        'max_sensitivity_ratio', 'seed', 'threads') if k in p}
            params['scope'] = scope
            key = 'finetune' if scope == scopes[0] else 'finetune_all_weights'
            out[key] = {
                'params': params, 'samples': len(layer), 'layer': list(layer.key),
                'repeats': repeats, 'seconds': secs, 'median_s': float(np.median(secs)),
                'max_s': max(secs), 'epochs_done': done, 'accepted': acc,
                'budget_s': FINETUNE_BUDGET, 'target_s': FINETUNE_TARGET, 'pass': ok}
            print('  fine-tuning (scope %s): one layer of %d samples, %d thread(s): median '
                  '%.3f s, max %.3f s over %d run(s) (inter-layer budget %.0f s)'
                  % (scope, len(layer), p.get('threads', 1), out[key]['median_s'],
                     max(secs), repeats, FINETUNE_BUDGET))
            b.check('training', 'fine-tuning on one layer (scope %s), slowest of %d'
                    % (scope, repeats), max(secs), 's', '< 2 s', ok,
                    shown='%.2f s' % max(secs))
    finally:
        torch.set_num_threads(threads)
    return out


def _timed_training(model, tr, va, threads, max_epochs, max_seconds, chunk) -> dict:
    """Train for max_epochs, or in chunks until max_seconds is spent; time per epoch."""
    import torch
    from waam_model.core.training import train
    torch.set_num_threads(threads)
    done, secs = 0, 0.0
    if max_epochs >= 5000 or not math.isfinite(max_seconds):
        secs = train(model, tr, va, epochs=max_epochs, progress=False, log_every=10).seconds
        done = max_epochs
    n = min(2, max_epochs)  # a first short chunk tells the speed; then fill the cap
    while done < max_epochs and secs < max_seconds:
        secs += train(model, tr, va, epochs=n, progress=False, log_every=10,
                      restore_best=False).seconds
        done += n
        per = secs / done
        n = int(min(chunk, max_epochs - done, max(1, (max_seconds - secs) // per)))
    per = secs / done
    return {'torch_threads': threads, 'epochs_run': done, 'seconds': secs, 'per_epoch_s': per,
            'epochs_5000_s': secs if done == 5000 else per * 5000,
            'epochs_5000_source': 'actual' if done == 5000 else 'extrapolated'}


# ----------------------------------------------------------------------- 6. memory
def _tree_rss(pid: int):
    """(rss of the process and its children in bytes, number of children, torch mapped)."""
    import psutil
    try:
        proc = psutil.Process(pid)
        procs = [proc] + proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return None, 0, None
    rss, torch_mapped = 0, False
    for p in procs:
        try:
            rss += p.memory_info().rss
            with open('/proc/%d/maps' % p.pid) as f:
                if 'libtorch' in f.read():
                    torch_mapped = True
        except (psutil.NoSuchProcess, OSError):
            pass
    return rss, len(procs) - 1, torch_mapped


def _import_check(modules) -> dict:
    code = ('import importlib, json, sys; importlib.import_module(sys.argv[1]); '
            'print(json.dumps("torch" in sys.modules))')
    procs = {m: subprocess.Popen([sys.executable, '-c', code, m], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True) for m in modules}
    out = {}
    for m, p in procs.items():
        so, se = p.communicate(timeout=120)
        out[m] = json.loads(so.strip().splitlines()[-1]) if p.returncode == 0 and so.strip() \
            else None
    return out


def bench_memory(b: Bench) -> dict:
    from waam_controller.cli import run_build_goal
    from waam_controller.graph import default_graph, Graph, NODE_NAMES
    _, info = b.model()
    run = os.path.abspath(os.path.join(b.out, 'memory'))
    overrides = {'cell_sim': {'seed': 0, 'real_time_factor': 0.0},
                 'profile_processor': {'reliable_input': True},
                 'model_adapter': {'version_dir': os.path.join(run, 'models')},
                 'bag_recorder': {'bag_path': os.path.join(run, 'bag'), 'storage': 'sqlite3',
                                  'split_by_build': False}}
    if info['source'] != 'shipped':
        overrides['rnn_prediction'] = {'model_path': info['path']}
        overrides['model_adapter']['model_path'] = info['path']
    record = not b.quick
    if not record:
        del overrides['bag_recorder']
    strategy = 'baseline' if b.quick else 'rnn'
    graph = Graph(default_graph(sim=True, record=record), os.path.join(run, 'logs'),
                  b.ros_env(), overrides=overrides)
    graph.start()
    procs = {}
    short = {}
    try:
        graph.wait_ready(120.0)
        time.sleep(1.0)
        for name, p in graph.procs.items():
            rss, nch, tm = _tree_rss(p.pid)
            procs[name] = {'nodes': NODE_NAMES.get(name, [name]), 'pid': p.pid,
                           'rss_start': rss, 'rss_peak': rss or 0, 'children': nch,
                           'torch_mapped': tm}
        stop = threading.Event()

        def sampler():
            while not stop.is_set():
                for name, p in graph.procs.items():
                    rss, _, tm = _tree_rss(p.pid)
                    if rss:
                        procs[name]['rss_peak'] = max(procs[name]['rss_peak'], rss)
                    if tm:
                        procs[name]['torch_mapped'] = True
                stop.wait(0.5)
        th = threading.Thread(target=sampler, daemon=True)
        th.start()
        args = argparse.Namespace(startup_timeout=60.0, timeout=600.0, strategy=strategy,
                                  layers=1, dwell=45.0, build_id='bench-memory')
        old = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
        os.environ['ROS_DOMAIN_ID'] = str(b.domain_id)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        t0 = time.monotonic()
        buf = io.StringIO()
        try:
            with contextlib.redirect_stdout(buf):
                result = run_build_goal(args)
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        short = {'success': bool(result and result['success']),
                 'wall_s': time.monotonic() - t0,
                 'layers_done': result['layers_done'] if result else 0, 'strategy': strategy,
                 'layers': 1, 'record': record}
        if b.quick:
            b.quick_graph = _graph_figures(result or {}, 1, 45.0, False, _layer_times(
                buf.getvalue()), float('nan'), 0 if short['success'] else 1)
            b.quick_graph.update({
                'command': 'the short run of section 6: a 1-layer baseline build goal '
                           '(waam_controller.cli.run_build_goal) through '
                           'Graph(default_graph(sim=True, record=False))',
                'note': 'quick mode: from the memory section\'s run, no `waam build` '
                        'subprocess; start-up not timed'})
        time.sleep(0.5)
        stop.set()
        th.join(5.0)
        for name, p in graph.procs.items():
            rss, nch, tm = _tree_rss(p.pid)
            procs[name]['rss_after'] = rss
            procs[name]['rss_peak'] = max(procs[name]['rss_peak'], rss or 0)
            if tm:
                procs[name]['torch_mapped'] = True
    finally:
        graph.stop()
    # quick: the /proc/<pid>/maps check only (fresh interpreters cost seconds)
    imports = {} if b.quick else _import_check(list(NODE_MODULES.values()))
    targets = {}
    for name in LIGHT_NODES:
        p = procs.get(name, {})
        imp = imports.get(NODE_MODULES[name])
        targets[name] = bool(p and p['rss_peak'] < RSS_TARGET and p.get('rss_after')
                             and p['torch_mapped'] is False and imp is not True
                             and (b.quick or imp is False))
    out = {'domain_id': b.domain_id, 'processes': procs, 'short_run': short,
           'import_check': imports, 'targets': targets, 'target_bytes': RSS_TARGET,
           'pass': all(targets.values())}
    print('  %-20s %10s %10s %10s %6s %8s  %s' % ('process', 'start MB', 'after MB', 'peak MB',
                                                  'torch', 'import', 'nodes'))
    for name, p in procs.items():
        print('  %-20s %10s %10s %10s %6s %8s  %s' % (
            name, _mb(p['rss_start']), _mb(p.get('rss_after')), _mb(p['rss_peak']),
            'yes' if p['torch_mapped'] else 'no', {True: 'torch', False: 'no', None: '-'}[
                imports.get(NODE_MODULES.get(name))], ', '.join(p['nodes'])))
    print('  short run: 1-layer build goal (%s), success %s, %.1f s'
          % (strategy, short.get('success'), short.get('wall_s', float('nan'))))
    for name in LIGHT_NODES:
        p = procs.get(name, {})
        b.check('memory', '%s peak RSS, no torch' % name, p.get('rss_peak', float('nan')),
                'B', '< 120 MB, no torch', targets[name],
                shown='%s MB, %s' % (_mb(p.get('rss_peak')),
                                     'torch' if p.get('torch_mapped') or
                                     imports.get(NODE_MODULES[name]) else 'no torch'))
    return out


# ----------------------------------------------------------------------- report
def _stat_row(s):
    return '%s | %s | %s' % (_ms(s['mean'], 4), _ms(s['p50'], 4), _ms(s['p99'], 4))


def write_markdown(path: str, res: dict) -> None:
    m = res['machine']
    L = []
    w = L.append
    w('# Benchmarks')
    w('')
    w('Generated by `waam bench%s` on %s; %.0f s in all.%s' % (
        ' --quick' if res['quick'] else '', m['date'], res['seconds'],
        ' **Quick run: reduced settings, figures for the tests only.**' if res['quick'] else ''))
    w('')
    w('## Machine')
    w('')
    w('| item | value |')
    w('|---|---|')
    for k, label in (('cpu_model', 'CPU'), ('cores_logical', 'logical cores'),
                     ('cores_physical', 'physical cores'), ('cores_available',
                                                            'cores available to the job')):
        w('| %s | %s |' % (label, m.get(k)))
    w('| RAM | %.1f GiB |' % (m['ram_bytes'] / 2 ** 30))
    w('| load average (1, 5, 15 min) at start / end | %s / %s |' % (
        ', '.join('%.2f' % x for x in m['loadavg_start']),
        ', '.join('%.2f' % x for x in m.get('loadavg_end', []))))
    for k, label in (('python', 'Python'), ('torch', 'torch'), ('numpy', 'numpy'),
                     ('osqp', 'osqp'), ('psutil', 'psutil'), ('ros_distro', 'ROS 2'),
                     ('rmw', 'RMW'), ('platform', 'platform'), ('date', 'date'),
                     ('torch_threads_default', 'torch threads (default)')):
        w('| %s | %s |' % (label, m.get(k)))
    w('')
    w('The machine is shared: where other work loads it, absolute times grow; ratios are '
      'measured side by side in one run (interleaved), so they hold better than the absolute '
      'figures.')
    w('')
    if res.get('model'):
        w('Model: %s.' % res['model']['note'])
        w('')
    w('## Summary')
    w('')
    w('| section | figure | value | target | result |')
    w('|---|---|---|---|---|')
    for c in res['checks']:
        w('| %s | %s | %s | %s | %s |' % (c['section'], c['name'], c.get('shown', '%.4g %s' % (
            c['value'], c['unit'])), c['target'], _word(c['pass'])))
    w('')
    for sec in SECTIONS:
        w('## ' + TITLES[sec])
        w('')
        r = res.get(sec) or {}
        if 'error' in r or 'skipped' in r:
            w('Not measured: %s' % (('error: ```%s```' % r['error']) if 'error' in r
                                    else r['skipped']))
            w('')
            continue
        globals()['_md_' + sec](w, r)
        w('')
    with open(path, 'w') as f:
        f.write('\n'.join(L) + '\n')


def _md_inference(w, r):
    w('Per control step on the CPU, %d steps per path, torch with %d thread, timed step by '
      'step in interleaved blocks of 50; freshly initialised models of each structure and '
      'size (the cost per step does not depend on the weight values). torch: `ProcessModel.step` (float32, no grad, no '
      'Jacobian: the paper\'s single-step forward; paper: 0.12-0.20 ms on a GPU). numpy: '
      '`OnlinePredictor.step` (state update, free response and Jacobian).'
      % (r['steps'], r['torch_threads']))
    w('')
    for title, key, fn in (
            ('torch single step, mean / p99 [ms]', 'torch', lambda s: '%s / %s' % (
                _ms(s['mean']), _ms(s['p99']))),
            ('numpy fast path, mean / p99 [ms]', 'numpy', lambda s: '%s / %s' % (
                _ms(s['mean']), _ms(s['p99']))),
            ('ratio torch / numpy (mean)', None, None)):
        w('**%s**' % title)
        w('')
        w('| size | ' + ' | '.join(r['structures']) + ' |')
        w('|---|' + '---|' * len(r['structures']))
        for size in r['sizes']:
            cells = []
            for st in r['structures']:
                x = next(q for q in r['results'] if q['structure'] == st and q['size'] == size)
                cells.append(fn(x[key]) if key else '%.1fx' % x['ratio_mean'])
            w('| %d | %s |' % (size, ' | '.join(cells)))
        w('')


def _md_tick(w, r):
    w('%d ticks on %d layers of %d closed-loop build(s) of the in-process plant (the plant '
      'stepping not timed). A tick: `OnlinePredictor.step` (state update, ybar, J), the '
      'target lookup, a `TickContext` and `PredictiveStrategy.step` (checks, OSQP solve, '
      'alpha update, safety filter). The torch path (single step + autograd Jacobian, then '
      'the same QP) runs next to it on every tick, in alternating order; largest relative '
      'Jacobian difference between the two paths %.1e.'
      % (r['ticks'], r['layers'], r['builds'], r['jacobian_max_diff']))
    w('')
    w('| path | mean [ms] | p50 [ms] | p99 [ms] | max [ms] |')
    w('|---|---|---|---|---|')
    for key, label in (('numpy', 'numpy tick (total)'), ('numpy_predict', '  of which predictor'),
                       ('numpy_control', '  of which target + QP + supervisor'),
                       ('numpy_qp_solve', '    of which OneStepQP.solve (update + OSQP)'),
                       ('torch', 'torch tick (total)'),
                       ('torch_predict', '  of which torch predictor + Jacobian')):
        s = r[key]
        w('| %s | %s | %s |' % (label, _stat_row(s), _ms(s['max'], 4)))
    w('')
    w('Ratio torch / numpy tick: p50 %.1fx, p99 %.1fx. QP statuses: %s; supervisor reasons: '
      '%s. Target p99 < 0.2 ms: **%s**.' % (r['ratio_p50'], r['ratio_p99'],
                                            r['qp_status'], r['reasons'], _word(r['pass'])))


def _md_e2e(w, r):
    w('rnn_prediction and geometry_controller as processes (installed executables and '
      'YAML, `use_sim_time:=false`, ROS_DOMAIN_ID %d, discovery LOCALHOST); this process '
      'publishes the latched LayerPlan, then WireFeedState boundaries at 10 Hz of wall time '
      'and TorchState at 50 Hz. %d periods measured after %d warm-up periods.'
      % (r['domain_id'], r['periods'], r['warmup']))
    w('')
    w('| figure | mean [ms] | p50 [ms] | p99 [ms] | max [ms] |')
    w('|---|---|---|---|---|')
    for key, label in (('prediction_latency', 'boundary published -> prediction received'),
                       ('latency', 'boundary published -> process_command received')):
        w('| %s | %s | %s |' % (label, _stat_row(r[key]), _ms(r[key]['max'])))
    w('')
    ia = r['interarrival']
    w('10 Hz loop jitter: command inter-arrival mean %s ms, SD %s ms, largest deviation from '
      '100 ms %s ms (the boundary publishing itself: SD %s ms, largest lateness %s ms, %d '
      'boundaries published more than 20 ms late). Missing commands (no ProcessCommand '
      'stamped t_k received by 1 s after the last boundary): %d; fallback commands: %d. '
      'Target p99 < 5 ms (and no command missing): **%s**.'
      % (_ms(ia['mean']), _ms(ia['sd']), _ms(ia['max_dev']), _ms(r['boundary_loop']['sd']),
         _ms(r['boundary_loop']['max_dev']), r['boundary_loop'].get('late_20ms', 0),
         r['missing'], r['fallback_commands'], _word(r['pass'])))
    w('')
    w(r['note'])


def _md_sim(w, r):
    ip = r['inprocess']
    w('In process (`run_open_loop_build`, %d layers): %.0f s simulated (%s; %.0f s by the '
      'formula below) in %.2f s wall: **%.0fx** real time (%.0fx with the formula); target '
      '>= 1000x: **%s**.' % (ip['layers'], ip['sim_time_s'], ip['sim_time_source'],
                              ip['sim_time_formula_s'], ip['wall_s'], ip['rtf'],
                              ip['rtf_formula'], _word(ip['pass'])))
    w('')
    w('Through the node graph on sim time (`waam build --strategy baseline --dwell 45` in a '
      'subprocess). Simulated time: %s. Wall time of the build: goal sent to result (node '
      'start-up shown apart).' % r['graph']['sim_time_source'])
    w('')
    w('| build | layers | simulated [s] | build wall [s] | start-up [s] | real-time factor | '
      'target | result |')
    w('|---|---|---|---|---|---|---|---|')
    g = r['graph']
    w('| no bag (`--no-bag`) | %d | %.0f | %.1f | %s | %.1fx | >= 20x | %s |' % (
        g['layers'], g['sim_time_s'], g['wall_build_s'], _num(g['startup_s']), g['rtf'],
        _word(g['pass'])))
    gr = r.get('graph_recording') or {}
    if 'skipped' in gr:
        w('')
        w('Recording on: skipped (%s).' % gr['skipped'])
    elif gr:
        w('| recording on (default) | %d | %.0f (bag clock span: %s) | %.1f | %s | %.1fx | - '
          '| - |' % (
            gr['layers'], gr['sim_time_s'], '%.0f' % gr['bag_sim_time_s']
            if gr.get('bag_sim_time_s') else 'n/a', gr['wall_build_s'],
            _num(gr['startup_s']), gr['rtf']))
        w('')
        w('Recording costs %.2fx the wall time of the no-bag build over the same %d layer(s) '
          '(%s).' % (gr['wall_ratio_vs_nobag'], gr['compared_layers'], gr['note']))
        bc = gr.get('bag_clock') or {}
        if bc.get('dwell_s'):
            w('')
            w('On the sim clock of the bag (wire_feed_state stamps): first arc on at %.0f s '
              '(the clock free-runs before the goal), last arc off at %.0f s, a span of %.0f s '
              '(%.1fx real time over the build wall time), against %.0f s by the formula; '
              'the layers take %.1f-%.1f s, the dwells between them %.0f-%.0f s (mean %.0f s) '
              'where %.0f s were asked. The headline figure uses the formula (the process time '
              'asked for), not the longer clock span.'
              % (bc['first_arc_on_s'], bc['last_arc_off_s'], bc['span_s'], gr['rtf_bag'],
                 gr['sim_time_s'], min(bc['layer_s']), max(bc['layer_s']), bc['dwell_min_s'],
                 bc['dwell_max_s'], bc['dwell_mean_s'], gr['dwell']))
    if g.get('note'):
        w('')
        w('No-bag build: %s (%s).' % (g['note'], g['command']))
    if g.get('error'):
        w('')
        w('The no-bag build failed: ```%s```' % g['error'][-500:])


def _md_training(w, r):
    d = r['data']
    w('Data: %s, %d layers, %d samples, split 80/20 by layer (%d / %d). %s' % (
        d['source'], d['n_layers'], d['n_samples'], d['n_train'], d['n_val'], d['note']))
    w('')
    w('Size-16 RNN, `core.training.train` (Adam, full batch, validation every 10 epochs), '
      'with 1 torch thread and with the default thread count (%d), one after the other:'
      % r['torch_threads_default'])
    w('')
    w('| torch threads | epochs run | seconds | per epoch [ms] | 5000 epochs [s] |')
    w('|---|---|---|---|---|')
    for q in r['runs']:
        w('| %d | %d | %.1f | %.1f | %.0f (%s) |' % (
            q['torch_threads'], q['epochs_run'], q['seconds'], 1e3 * q['per_epoch_s'],
            q['epochs_5000_s'], q['epochs_5000_source']))
    if len(r['runs']) > 1:
        w('')
        w('Default threads / 1 thread, per epoch: %.1fx (on a loaded machine the intra-op '
          'threads of torch compete with the other work).'
          % (r['runs'][1]['per_epoch_s'] / r['runs'][0]['per_epoch_s']))
    w('')
    for key in ('finetune', 'finetune_all_weights'):
        if key not in r:
            continue
        f = r[key]
        w('Fine-tuning between layers (`core.finetune.finetune`, %s: %s) on one layer of %d '
          'samples (%s layer %s): %s s per run (median %.3f s, slowest %.3f s), loss values '
          '%s, accepted %s. Budget between layers %.0f s; target < 2 s: **%s**.'
          % ('settings of model_adapter.yaml' if key == 'finetune'
             else 'the same with every weight', f['params'], f['samples'], f['layer'][0],
             f['layer'][1], ', '.join('%.3f' % s for s in f['seconds']), f['median_s'],
             f['max_s'], f['epochs_done'], f['accepted'], f['budget_s'], _word(f['pass'])))
        w('')


def _md_memory(w, r):
    sr = r['short_run']
    w('The node graph (`Graph(default_graph(sim=True, record=%s))`, ROS_DOMAIN_ID %d). RSS '
      'of each process with its children after start-up, after a short run (a 1-layer build '
      'goal, strategy %s: success %s, %.1f s) and the peak sampled every 0.5 s during it; '
      'torch: libtorch mapped (/proc/<pid>/maps); import: `import <module>` in a fresh '
      'interpreter puts torch in sys.modules.' % (
          sr.get('record'), r['domain_id'], sr.get('strategy'), sr.get('success'),
          sr.get('wall_s', float('nan'))))
    w('')
    w('| process | nodes | start [MB] | after [MB] | peak [MB] | torch mapped | import pulls '
      'torch | target |')
    w('|---|---|---|---|---|---|---|---|')
    for name, p in r['processes'].items():
        imp = r['import_check'].get(NODE_MODULES.get(name))
        tgt = ('< 120 MB, no torch: **%s**' % _word(r['targets'][name])
               if name in r['targets'] else '-')
        w('| %s | %s | %s | %s | %s | %s | %s | %s |' % (
            name, ', '.join(p['nodes']), _mb(p['rss_start']), _mb(p.get('rss_after')),
            _mb(p['rss_peak']), 'yes' if p['torch_mapped'] else 'no',
            {True: 'yes', False: 'no', None: 'not checked'}[imp], tgt))


# ------------------------------------------------------------------------- driver
def run_bench(args) -> int:
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    out = args.out or os.path.join('runs', 'bench-%s' % stamp)
    os.makedirs(out, exist_ok=True)
    js = args.json or os.path.join(out, 'benchmarks.json')
    domain = args.domain_id if args.domain_id is not None else random.randint(201, 231)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    b = Bench(out, args.quick, domain, args.train_epochs)
    wanted = SECTIONS if not args.sections else tuple(
        s.strip() for s in args.sections.split(',') if s.strip())
    unknown = [s for s in wanted if s not in SECTIONS]
    if unknown:
        print('waam bench: unknown sections %s; allowed: %s' % (unknown, ', '.join(SECTIONS)),
              file=sys.stderr)
        return 2
    res = {'job': 'bench', 'quick': bool(args.quick),
           'created': datetime.datetime.now(datetime.timezone.utc).isoformat(
               timespec='seconds'),
           'machine': machine_info()}
    m = res['machine']
    print('waam bench%s: %s, %s logical cores, %.1f GiB RAM, load %s; Python %s, torch %s, '
          'numpy %s, osqp %s; ROS_DOMAIN_ID %d; out %s'
          % (' --quick' if args.quick else '', m['cpu_model'], m['cores_logical'],
             m['ram_bytes'] / 2 ** 30, ', '.join('%.2f' % x for x in m['loadavg_start']),
             m['python'], m['torch'], m['numpy'], m['osqp'], domain, out), flush=True)
    failed = False
    # The graph builds go last so the recording run can be sized to what is left of the
    # budget; the report keeps the numbered order.
    order = ('inference', 'tick', 'e2e', 'training', 'memory', 'sim')
    for sec in order:
        if sec not in wanted:
            res[sec] = {'skipped': 'not selected (--sections)'}
            continue
        print('\n== %s' % TITLES[sec], flush=True)
        t0 = time.monotonic()
        try:
            res[sec] = globals()['bench_' + sec](b)
            res[sec]['section_seconds'] = time.monotonic() - t0
        except Exception:  # noqa: B902 -- report the section as failed, go on
            failed = True
            res[sec] = {'error': traceback.format_exc()[-3000:]}
            print(res[sec]['error'], file=sys.stderr, flush=True)
        print('  (%.1f s)' % (time.monotonic() - t0), flush=True)
    res['model'] = b.model_info
    res['checks'] = b.checks
    m['loadavg_end'] = list(os.getloadavg())
    res['seconds'] = b.elapsed()
    res['exit_status'] = 1 if failed else 0
    md = os.path.join(out, 'BENCHMARKS.md')
    res['files'] = {'markdown': md, 'json': js}
    clean = _jsonable({k: res[k] for k in ('job', 'created', 'quick', 'seconds', 'exit_status',
                                           'files', 'machine', 'model', 'checks')
                       + SECTIONS})
    for c in clean['checks']:
        c.pop('shown', None)
    write_markdown(md, res)
    os.makedirs(os.path.dirname(os.path.abspath(js)), exist_ok=True)
    with open(js, 'w') as f:
        json.dump(clean, f, indent=2)
    print('\n== Summary')
    for c in res['checks']:
        print('  %-10s %-58s %14s  target %-18s %s' % (c['section'], c['name'], c['shown'],
                                                       c['target'], _word(c['pass'])))
    print('\nwrote %s and %s (%.0f s)' % (md, js, res['seconds']))
    return res['exit_status']


def _shown(c) -> str:
    v, u = c['value'], c['unit']
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return 'n/a'
    if u == 's' and v < 1.0:
        return '%s ms' % _ms(v)
    if u == 's':
        return '%.2f s' % v
    if u == 'x':
        return '%.1fx' % v
    if u == 'B':
        return '%s MB' % _mb(v)
    return '%.4g %s' % (v, u)


def add_bench_parser(subparsers) -> argparse.ArgumentParser:
    """Register `waam bench` on an argparse subparsers object; func returns the exit status."""
    p = subparsers.add_parser(
        'bench', help='benchmarks: inference, control tick, end to end over DDS, simulation '
                      'throughput, training, memory',
        description=__doc__.split('\n\n')[0] + ' See the module docstring of '
                    'waam_controller.bench for the sections and the JSON keys.')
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
    p.add_argument('--train-epochs', type=int, default=None, metavar='N',
                   help='epochs actually trained for the 5000-epoch figure (default 200, '
                        'quick 10; 5000 measures it instead of extrapolating)')
    p.set_defaults(func=run_bench)
    return p


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='waam')
    sub = parser.add_subparsers(dest='job', required=True)
    add_bench_parser(sub)
    args = parser.parse_args(['bench'] + list(sys.argv[1:] if argv is None else argv))
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
