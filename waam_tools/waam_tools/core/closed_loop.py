# Copyright 2025 The WAAM closed-loop control authors.
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Closed-loop builds in process: plant, model, strategy and fine-tuning, no ROS.

The same control period as the node graph (`geometry_controller` with `rnn_prediction`:
both run it through `waam_controller.core.period.ControlPeriod`), with the plant of
`waam_sim_hw` stepped directly, so a controller can be tuned and the
strategies compared in seconds rather than minutes:

- layer i: the prediction state is reset at arc on (x_0 = 0), the strategy is reset to
  u*; every control period k the model advances with the input applied in period k-1
  (x_k = f(x_{k-1}, u_{k-1}), ybar_{k+1}, J_k), the target is y*_{k+1} = [h^(i)*(s) -
  h^(i-1)(s), w*] at the position the torch reaches at the end of the period, and the
  strategy's command is applied for the period;
- after the layer the previous-layer map h^(i-1) is the wall's height map (the graph
  uses the scanner's measurement of it, which matches it away from the wall ends);
- with 'rnn_adaptive' the model is fine-tuned on the layer just built (its inputs and its
  laid dh(s), w(s) sampled at the period positions, the data the graph's layer record
  holds) with the regularised loss and the hold-out rule of `waam_model.core.finetune`.

Differences from the graph, by design: no scanner noise or dropouts, no feeder
quantisation, no run-out; the layer statistics use the plant's maps (heights on its s
grid) instead of the processed laser lines.  Results are for tuning and comparison;
the graph's figures are the ones to report.
"""

from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from waam_controller.core.ends import crater_fill_feed, EndLearner, EndProgramConfig
from waam_controller.core.feedback import FeedbackConfig, LayerFeedback
from waam_controller.core.period import ControlPeriod
from waam_controller.core.qp import ControllerConfig
from waam_controller.core.stats import (build_summary, layer_statistics, LayerStatistics,
                                        wall_end_steps)
from waam_controller.core.strategies import make_strategy, MODEL_STRATEGIES, TickContext
from waam_controller.core.targets import (check_reference_gain, layer_target, LayerPlanner,
                                          PreviousLayer, reference_offset, target_position)

__all__ = ['ClosedLoopResult', 'LayerTrace', 'sensitivity_agreement', 'simulate_build']


@dataclass
class LayerTrace:
    """One layer of a closed-loop build, SI units, one entry per control period."""

    layer: int
    direction: int
    s: np.ndarray            # torch position at the end of each period, m
    u: np.ndarray            # [T, 2] applied input, m/s
    y: np.ndarray            # [T, 2] laid (dh, w) at s, m
    predicted: np.ndarray    # [T, 2] model prediction for the applied input, m
    target: np.ndarray       # [T, 2] y*, m
    fallbacks: int = 0
    context: Dict[str, np.ndarray] = field(default_factory=dict)  # model context per period


@dataclass
class ClosedLoopResult:
    """Outcome of :func:`simulate_build`."""

    strategy: str
    stats: List[LayerStatistics]
    summary: Dict[str, float]
    layers: List[LayerTrace]
    s_grid: np.ndarray                    # plant grid, m
    heights: List[np.ndarray]             # wall height h(s) after every layer, m
    finetune: List[dict] = field(default_factory=list)
    reasons: Dict[str, int] = field(default_factory=dict)
    feedforward: List[dict] = field(default_factory=list)
    ends: List[dict] = field(default_factory=list)      # the end programs, layer by layer
    build_time: float = 0.0                             # s, layers, crater fills and waits
    # every `sensitivity_every`-th period of a model strategy: {'layer', 'k', 's' (torch
    # position at the period's start, m), 'u' (the command, m/s), 'model': the
    # J the QP acted on [2, 2], 'plant': the plant's own (plant_sensitivity)}, m / (m/s)
    sensitivity: List[dict] = field(default_factory=list)

    def end_steps(self, zone: float = 0.005, margin: float = 0.01) -> tuple:
        """(first, last) [m]: the finished wall's mean height over the first and the last
        `zone` of the path minus its mean height `margin` and more from either end."""
        if not self.heights:
            return (float('nan'), float('nan'))
        return wall_end_steps(self.s_grid, self.heights[-1], zone, margin)


def _model_predictor(model):
    from waam_model.core.fastpath import OnlinePredictor
    return OnlinePredictor.from_model(model)


def simulate_build(strategy: str, config: Optional[ControllerConfig] = None, model=None,
                   loglog=None, n_layers: int = 25, seed: int = 0, dwell: float = 45.0,
                   planner: Optional[LayerPlanner] = None, plant=None,
                   finetune_options: Optional[dict] = None,
                   edge_exclusion: float = 0.005,
                   feedback: Optional[FeedbackConfig] = None,
                   horizon=(1, 1), start_input: str = 'nominal',
                   start_regularisation: Optional[float] = None,
                   ends: Optional[EndProgramConfig] = None,
                   interpass: Optional[tuple] = None,
                   sensitivity_every: int = 0,
                   reference_gain: float = 0.0) -> ClosedLoopResult:
    """Build `n_layers` of a thin wall in process with one strategy.

    Args:
        strategy: 'baseline', 'loglog', 'rnn' or 'rnn_adaptive'.
        config: controller parameters (defaults: the paper's).
        model: the process model (a `waam_model` ProcessModel) for 'rnn' and
            'rnn_adaptive'; 'rnn_adaptive' fine-tunes copies of it, never it.
        loglog: the static model for 'loglog' (and the 'loglog' fallback).
        planner: the layer planner (default: a wall of the plant's length, w* of the
            config, 50 mm high in 1.8 mm layers).
        plant: a plant following the `waam_sim_hw` protocol (default ThinWallPlant);
            it is reset with `seed`.
        finetune_options: keyword arguments of `waam_model.core.finetune.finetune`
            (default: those of the model_adapter node); ``{'scope': 'none'}`` turns the
            model's fine-tuning off.
        feedback: measurement feedback of the model strategies (default: none, the
            paper's controller); the measurement is the plant's surface
            ``scanner_offset`` behind the torch, and the tail of a layer that it did not
            reach is taken from the finished layer (as the scanner measures it after
            arc off).  'rnn_adaptive' also learns the path feed-forward.
        horizon: [N_dh, N_w] periods each output is predicted ahead (rnn_prediction's
            ``prediction_horizon``; (1, 1) the paper's one step, 0 from the model's step
            response, found again for every adapted model).
        start_input: 'nominal' (u*, the paper) or 'model': each layer of a model strategy
            starts from the current model inverted for the layer's mean targets
            (rnn_prediction's ``layer_start_input``), ``start_regularisation`` its
            ``layer_start_regularisation`` (None: core.horizon's default).
        ends: the end programs (`waam_controller.core.ends`; default off): a start
            program on the commanded v_T and a crater fill at the path end, fixed or
            learned between layers from the plant's height map (the scanner's view after
            the layer).  The model strategies' prediction advances with the command sent
            (the programs applied), the QP from its own last decision.
        interpass: (T_ip [degC], min, max dwell [s]): each layer waits until the
            temperature proxy at its start point is at or below T_ip (instead of
            `dwell`).
        sensitivity_every: with a model strategy, every this many control periods (0:
            never) the J the QP acts on is recorded beside the plant's own finite-difference
            sensitivity of that period (`waam_sim_hw.core.build.plant_sensitivity`, on
            copies; the build itself is unchanged): `ClosedLoopResult.sensitivity`,
            summarised by `sensitivity_agreement`.
        reference_gain: the share of the wall's lag behind the plan each layer's target
            height takes on (build_sequencer's ``layer_reference_gain``; 0: the plan, the
            paper; 1: one layer on top of the wall as laid;
            `waam_controller.core.targets.reference_offset`).
    """
    if start_input not in ('nominal', 'model'):
        raise ValueError("start_input %r is invalid; allowed: 'model', 'nominal'"
                         % (start_input,))
    reference_gain = check_reference_gain(reference_gain, 'reference_gain')
    horizon_param = tuple(int(n) for n in horizon)
    if len(horizon_param) != 2 or any(n < 0 or n > 50 for n in horizon_param):
        raise ValueError('horizon %r is invalid; allowed: 2 integers in [0, 50]' % (horizon,))
    from waam_sim_hw.core.build import plant_sensitivity, run_open_loop_build
    from waam_sim_hw.core.plant import ThinWallPlant
    from waam_sim_hw.core.robot import RobotParams, SimRobot

    cfg = config if config is not None else ControllerConfig()
    plant = plant if plant is not None else ThinWallPlant.from_preset(None)
    length = float(plant.length)
    if planner is None:
        planner = LayerPlanner(length=length, width=cfg.target[1])
    w_star = planner.width
    needs_model = strategy in MODEL_STRATEGIES
    if needs_model and model is None:
        raise ValueError('strategy %r needs a model' % strategy)
    ft_opts = {'lam': 200.0, 'epochs': 150, 'lr': 0.003, 'holdout_frac': 0.25, 'seed': 0,
               'scope': 'offset', 'max_sensitivity_ratio': 2.0, 'n_layers': 2}
    ft_opts.update(finetune_options or {})
    ft_layers = int(ft_opts.pop('n_layers', 1))
    if ft_layers < 1:
        raise ValueError('finetune_options n_layers %r is invalid; allowed: >= 1' % ft_layers)
    u_nom = np.array(cfg.u_nominal, dtype=float)
    period = cfg.period
    strat = make_strategy(strategy, cfg, loglog=loglog)
    core = ControlPeriod(cfg, period)
    predictor = _model_predictor(model) if needs_model else None
    st_h = {'h': (1, 1)}

    def new_horizon():
        if predictor is not None and 0 in horizon_param:
            from waam_model.core.horizon import rise_horizon
            auto = rise_horizon(predictor, u_nom)
            st_h['h'] = tuple(n if n > 0 else a for n, a in zip(horizon_param, auto))
        elif predictor is not None:
            st_h['h'] = horizon_param
    new_horizon()
    tracker = None
    if needs_model:
        from waam_model.core.context import ContextTracker
        tracker = ContextTracker(model.inputs)
        if tracker.empty:
            tracker = None
    mask = None
    if needs_model and not all(model.outputs_active):
        mask = tuple(model.outputs_active)   # an output the model does not predict: dropped
    fb_cfg = feedback if feedback is not None else FeedbackConfig()
    fb = LayerFeedback(fb_cfg, length) if needs_model and fb_cfg.active else None
    ff_log: List[dict] = []
    current_model = model
    st = {'rows': [], 'layer': None, 'fallbacks': 0}
    traces: List[LayerTrace] = []
    heights: List[np.ndarray] = []
    end_cfg = ends if ends is not None else EndProgramConfig()
    learner = EndLearner(end_cfg, length) if end_cfg.active else None
    end_log: List[dict] = []
    tune_log: List[dict] = []
    reasons: Dict[str, int] = {}
    if int(sensitivity_every) != sensitivity_every or sensitivity_every < 0:
        raise ValueError('sensitivity_every %r is invalid; allowed: an integer >= 0'
                         % (sensitivity_every,))
    robot = SimRobot(RobotParams(length=length))
    sens_log: List[dict] = []

    def close_layer():
        """Trace of the layer just built, from the plant's maps of it."""
        if st['layer'] is None:
            return
        layer, direction = st['layer']
        rows = st['rows']
        s_grid, _ = plant.height_map()
        dh_map = plant.layer_height_maps()[layer]
        w_map = plant.layer_width_maps()[layer]
        s = np.array([r[0] for r in rows])
        y = np.stack([np.interp(s, s_grid, dh_map), np.interp(s, s_grid, w_map)], axis=1)
        ctx = {}
        if tracker is not None and rows:
            c = np.array([r[4] for r in rows])
            ctx = {n: c[:, j] for j, n in enumerate(tracker.names)}
        traces.append(LayerTrace(layer, direction, s, np.array([r[1] for r in rows]), y,
                                 np.array([r[2] for r in rows]),
                                 np.array([r[3] for r in rows]), st['fallbacks'], ctx))
        heights.append(plant.height_map()[1].copy())
        if learner is not None:
            before = heights[-2] if len(heights) > 1 else np.zeros_like(heights[-1])
            le = st.get('ends')
            entry = {'layer': layer, 'direction': direction,
                     'start_factor': le.start_factor, 'crater_fill_time': le.crater_fill_time,
                     'crater_fill_feed': st.get('cf_feed')}
            rec = learner.update(layer, direction, s_grid, before, heights[-1],
                                 plant.layer_width_maps()[layer], st.get('cf_feed'))
            if rec is not None:
                entry['update'] = rec
            end_log.append(entry)
        if 'judge' in st:
            judge(traces[-1])
        if fb is not None:
            # the scanner's view of the tail it had not reached while the arc was on
            last = st.get('s_measured')
            for s_k, y_k in zip(s, y):
                if last is None or direction * (s_k - last) > 1e-9:
                    fb.measure(float(s_k), y_k)
            res = fb.finish_layer()
            if res is not None:
                ff_log.append(dict(res, layer=layer))

    def adapt(trace: LayerTrace):
        """Fine-tune on the last `n_layers` layers, `trace` the one just laid."""
        nonlocal current_model, predictor
        if ft_opts.get('scope') == 'none':
            return
        from waam_model.core.dataset import Sequence
        from waam_model.core.finetune import finetune
        seqs = [Sequence('closed-loop', tr.layer, tr.direction, tr.s, tr.u, tr.y, tr.context)
                for tr in traces[-ft_layers:]]
        res = finetune(current_model, seqs, reference=model, **ft_opts)
        tune_log.append({'layer': trace.layer, 'accepted': bool(res.accepted),
                         'err_old': float(res.err_old), 'err_new': float(res.err_new),
                         'seconds': float(res.seconds), 'reason': res.reason})
        if res.accepted:
            st['judge'] = (current_model, res.model_new, tune_log[-1])
            current_model = res.model_new
            predictor = _model_predictor(current_model)
            new_horizon()

    def judge(trace: LayerTrace):
        """Did the last accepted update predict this (the next) layer better than the
        model it replaced? Both run free over the layer's inputs and context."""
        old, new, entry = st.pop('judge')
        from waam_model.core.dataset import Sequence
        from waam_model.core.training import evaluate
        seq = Sequence('closed-loop', trace.layer, trace.direction, trace.s, trace.u, trace.y,
                       trace.context)
        e_old, e_new = evaluate(old, [seq]), evaluate(new, [seq])
        entry.update({'next_layer_mse_old': e_old['mse_norm'],
                      'next_layer_mse_new': e_new['mse_norm'],
                      'next_layer_mae_dh_old': e_old['mae_dh'],
                      'next_layer_mae_dh_new': e_new['mae_dh'],
                      'next_layer_improved': bool(e_new['mse_norm'] < e_old['mse_norm'])})

    def input_fn(layer, k, s_now):
        if k == 0:
            close_layer()
            if traces and strategy == 'rnn_adaptive':
                adapt(traces[-1])
            direction = 1 if layer % 2 == 0 else -1
            st['layer'] = (layer, direction)
            st['rows'], st['fallbacks'] = [], 0
            st['ends'] = learner.for_layer(direction) if learner is not None else None
            st['cf_feed'] = None
            s_map, h_map = plant.height_map()
            prev_layer = PreviousLayer(s_map, h_map, substrate=layer == 0)
            offset = st['offset'] = reference_offset(planner, layer, prev_layer,
                                                     reference_gain, st.get('offset', 0.0))
            u_start = u_nom
            if predictor is not None and start_input == 'model':
                from waam_model.core.horizon import layer_input
                h_prev = np.zeros_like(h_map) if layer == 0 else h_map
                dh = float(np.clip(np.mean(planner.target_height(layer, s_map) - offset
                                           - h_prev),
                                   1e-4, cfg.dh_max_target))
                extra = ({} if start_regularisation is None
                         else {'regularisation': float(start_regularisation)})
                u_start = layer_input(predictor, (dh, w_star), cfg.u_min, cfg.u_max, length,
                                      period, fallback=u_nom, **extra)
            if fb is not None:
                fb.start_layer(direction, learn=strategy == 'rnn_adaptive')
                st['s_measured'] = None
                st['s_start'] = s_now
            core.start_layer(strat, direction, length,
                             lambda s, i=layer, prev=prev_layer, o=offset: layer_target(
                                 planner, i, prev, s, cfg.dh_max_target, w_star, o),
                             u_start, fb, st['ends'])
            if predictor is not None:
                predictor.reset()
            if tracker is not None:
                prev = [(tr.s, tr.y[:, 0], tr.u[:, 0]) for tr in traces[-2:]]
                tracker.start_layer(layer, direction, length,
                                    prev[-1] if prev else None,
                                    prev[-2] if len(prev) > 1 else None)
        layer_, direction = st['layer']
        u_prev = core.u_previous(k)
        prediction = None
        h_dh = st_h['h'][0] if predictor is not None else 1
        s_next = target_position(s_now, float(u_prev[0]), period, direction, length)
        c_now = c_next = None
        if predictor is not None:
            from waam_model.core.horizon import predict_ahead
            if tracker is not None:
                tracker.set_temperature(plant.temperature_proxy(s_now, direction))
                c_now = tracker.vector(s_now).copy()
                c_next = tracker.vector(s_next).copy()
            if k > 0:
                predictor.advance(core.last_sent, c_now)   # the command sent in k-1
            prediction = predict_ahead(predictor, u_prev, c_next, st_h['h'])
        if fb is not None and prediction is not None:
            # the scanner's measurement `scanner_offset` behind the torch
            if abs(s_now - st['s_start']) >= fb_cfg.scanner_offset:
                s_m = s_now - direction * fb_cfg.scanner_offset
                top, width, below = plant.surface(s_m)
                fb.measure(s_m, (top - below, width))
                st['s_measured'] = s_m
        res = core.step(k, s_now, prediction, h_dh, now=k * period, predicted_outputs=mask,
                        u_prev=u_prev)
        out = res.out
        reasons[out.reason.value] = reasons.get(out.reason.value, 0) + 1
        if res.fell_back:
            st['fallbacks'] += 1
        u = np.array(res.sent, dtype=float)
        if (sensitivity_every and prediction is not None and k % sensitivity_every == 0
                and np.all(u > 0.0)):
            sens_log.append({'layer': layer_, 'k': k, 's': float(s_now), 'u': u.copy(),
                             'model': np.asarray(prediction[1], dtype=float).copy(),
                             'plant': plant_sensitivity(plant, robot, u, period)})
        s_end = min(max(s_now + direction * float(u[0]) * period, 0.0), length)
        st['rows'].append((s_end, u, np.asarray(out.predicted_y, dtype=float),
                           np.asarray(out.y_target, dtype=float), c_next))
        return float(u[0]), float(u[1])

    def end_fn(layer):
        le = st.get('ends')
        if le is None or not st['rows']:
            st['cf_feed'] = None
            return 0.0, 0.0
        # the feed a fill uses (also when t_cf is 0: the learner needs it to start one)
        st['cf_feed'] = crater_fill_feed(le, float(st['rows'][-1][1][1]), float(cfg.u_min[1]))
        return le.crater_fill_time, st['cf_feed']

    build = run_open_loop_build(plant, robot, n_layers=n_layers,
                                control_period=period, dwell=dwell, seed=seed,
                                input_fn=input_fn,
                                end_fn=end_fn if learner is not None else None,
                                interpass=interpass)
    close_layer()
    s_grid = plant.height_map()[0]
    stats = []
    w_maps = plant.layer_width_maps()
    for tr, h in zip(traces, heights):
        w_map = w_maps[tr.layer]
        laid = w_map > 0
        stats.append(layer_statistics(
            tr.layer, tr.direction, length, s_grid[laid], h[laid], w_map[laid],
            tr.y[:, 0], tr.predicted[:, 0], tr.predicted[:, 1], (), tr.fallbacks,
            edge_exclusion, period_width=tr.y[:, 1]))
    return ClosedLoopResult(strategy, stats, build_summary(stats), traces, s_grid, heights,
                            tune_log, reasons, ff_log, end_log, float(build.sim_time),
                            sens_log)


def sensitivity_agreement(records: List[dict], identified=(True, True),
                          outputs=(True, True)) -> Dict[str, float]:
    """Share of the recorded control periods (`ClosedLoopResult.sensitivity`) in which the
    model's J has the sign of the plant's own, per entry ('dh/v_T', ...; an output the model
    does not predict or an input it did not identify is left out), with 'periods', and the
    share in which the plant's own agrees with the process's prior signs
    (`waam_model.core.analysis.PRIOR_SIGNS`) as 'plant_prior/dh/v_T', ... ."""
    from waam_model.core.analysis import PRIOR_SIGNS, SENSITIVITY_ENTRIES
    out: Dict[str, float] = {'periods': len(records)}
    if not records:
        return out
    jm = np.stack([r['model'] for r in records])
    jp = np.stack([r['plant'] for r in records])
    for key, i, j in SENSITIVITY_ENTRIES:
        if not (outputs[i] and identified[j]):
            continue
        out[key] = float(np.mean(jm[:, i, j] * jp[:, i, j] > 0.0))
        out['plant_prior/' + key] = float(np.mean(jp[:, i, j] * PRIOR_SIGNS[i, j] > 0.0))
    return out


@dataclass
class ModelLoopResponse:
    """The controller run against its own model alone, with a constant target (SI units)."""

    u: np.ndarray                # [T, 2] commands, m/s
    predicted: np.ndarray        # [T, 2] the model's output for them, m
    settling_time: float         # s until v_T stays within `band` of its final value
    swing: float                 # m/s, peak-to-peak v_T after the first 2 s
    crossings: int               # times v_T swings across its final value (beyond `band`)


def model_loop_response(strategy: str, config: Optional[ControllerConfig], model,
                        target=None, n_periods: int = 150,
                        band: float = 1e-4) -> ModelLoopResponse:
    """How the one-step controller and the model settle together, without the plant.

    With a constant target (default: the config's [dh*, w*]) the loop of the strategy
    ('rnn') and the model (reset to x0 = 0, started at u*) has no disturbance: what it
    does is the damping that the regularisation, the step size and the rate limits give
    this model. A lightly damped loop rings at the same frequency inside a build, where
    the targets move; `waam offline` prints these figures next to the SDs so that a
    setting can be judged before a build. `band` is in m/s (default 0.1 mm/s).
    """
    cfg = config if config is not None else ControllerConfig()
    strat = make_strategy(strategy, cfg)
    if not strat.needs_prediction:
        raise ValueError('model_loop_response: strategy %r uses no model' % strategy)
    predictor = _model_predictor(model)
    y_target = np.asarray(cfg.target if target is None else target, dtype=float)
    u = np.array(strat.reset_layer(np.array(cfg.u_nominal, dtype=float)), dtype=float)
    predictor.reset()
    us, ys = [], []
    for k in range(int(n_periods)):
        pred = predictor.predict(u) if k == 0 else predictor.step(u)
        out = strat.step(TickContext(u_prev=u, y_target=y_target, prediction=pred,
                                     now=k * cfg.period, path_fraction=k / n_periods,
                                     predicted_outputs=tuple(model.outputs_active)))
        u = np.array(out.u, dtype=float)
        us.append(u)
        ys.append(np.asarray(out.predicted_y, dtype=float))
    us, ys = np.array(us), np.array(ys)
    vt = us[:, 0]
    outside = np.nonzero(np.abs(vt - vt[-1]) > band)[0]
    settle = (outside[-1] + 1) * cfg.period if outside.size else 0.0
    late = vt[min(int(round(2.0 / cfg.period)), len(vt) - 1):]
    swing = float(np.ptp(late)) if late.size else 0.0
    e = vt - vt[-1]
    side = np.sign(e[np.abs(e) > band])
    crossings = int(np.count_nonzero(np.diff(side) != 0)) if side.size > 1 else 0
    return ModelLoopResponse(us, ys, float(settle), swing, crossings)
