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

"""
In-process open-loop builds: plant and robot stepped directly, no ROS (SI units).

`python -m waam_sim_hw.core.build` runs the 25-layer baseline at constant
u* = (7.5 mm/s, 63.5 mm/s) and prints the per-layer height/width SD and the real-time
factor.
"""
import argparse
import copy
from dataclasses import dataclass
import math
import time
from typing import Callable

import numpy as np

from waam_sim_hw.core.plant import ThinWallPlant
from waam_sim_hw.core.robot import SimRobot

SUBSTEPS_PER_PERIOD = 5
SAMPLE_LAG = 0.001        # m, the bead is sampled this far behind the torch (laid, final)
MAX_LAYER_TIME = 3600.0   # s, a layer that has not reached its end by then is an error
INTERPASS_STEP_S = 1.0    # s, how often an interpass wait reads the temperature proxy
#: s, the robot program's run-out after arc off (robot_streaming's runout_length 18 mm at
#: runout_speed 10 mm/s): the wall cools over it before the dwell, which the graph counts
#: from the run-out's end
RUNOUT_TIME_S = 1.8

InputFn = Callable[[int, int, float], tuple[float, float]]
EndFn = Callable[[int], tuple[float, float]]


@dataclass
class LayerRecord:
    """Time series of one layer, one sample per control period (SI units)."""

    layer: int
    direction: int
    t: np.ndarray            # s since arc on, at the end of each period
    s: np.ndarray            # m, torch position at the end of each period
    v_T: np.ndarray          # m/s, commanded torch speed of the period
    v_W: np.ndarray          # m/s, wire feed of the period
    dh: np.ndarray           # m, layer height just behind the torch
    w: np.ndarray            # m, bead width just behind the torch
    temperature: np.ndarray  # degC, thermal-camera proxy


@dataclass
class LayerStats:
    """Per-layer smoothness: SD over s of total height and of width [m]."""

    layer: np.ndarray
    height_sd: np.ndarray
    width_sd: np.ndarray
    height_sd_edge_excluded: np.ndarray
    width_sd_edge_excluded: np.ndarray


@dataclass
class BuildResult:
    """Outcome of a build: per-layer records, maps after every layer, timing."""

    layers: list
    s_grid: np.ndarray             # m
    height_maps: list              # total height h(s) [m] after each layer
    layer_height_maps: list        # dh(s) [m] of each layer
    layer_width_maps: list         # w(s) [m] of each layer
    sim_time: float                # s of process time (layers and waits)
    wall_time: float               # s of wall-clock time the simulation took
    dwells: list = None            # s, the wait after each layer
    crater_fills: list = None      # s, the crater fill at the end of each layer

    @property
    def real_time_factor(self) -> float:
        """Process seconds simulated per wall-clock second."""
        return self.sim_time / self.wall_time if self.wall_time > 0.0 else math.inf

    def layer_stats(self, edge_exclusion: float = 0.005) -> LayerStats:
        """
        Return per-layer SDs [m] of total height and width over s.

        Full length, and with `edge_exclusion` [m] left out at each end (the paper's
        edge-excluded figures).
        """
        s = self.s_grid
        inner = (s >= s[0] + edge_exclusion) & (s <= s[-1] - edge_exclusion)
        h = np.array(self.height_maps)
        w = np.array(self.layer_width_maps)
        return LayerStats(
            layer=np.array([rec.layer for rec in self.layers]),
            height_sd=h.std(axis=1), width_sd=w.std(axis=1),
            height_sd_edge_excluded=h[:, inner].std(axis=1),
            width_sd_edge_excluded=w[:, inner].std(axis=1))

    def stats_table(self, edge_exclusion: float = 0.005) -> str:
        """Return the per-layer SD table [mm] as text."""
        st = self.layer_stats(edge_exclusion)
        lines = ['layer  h_sd[mm]  w_sd[mm]  h_sd_ex[mm]  w_sd_ex[mm]  h_mean[mm]']
        for i, layer in enumerate(st.layer):
            lines.append('%5d  %8.3f  %8.3f  %11.3f  %11.3f  %10.2f' % (
                layer, 1e3 * st.height_sd[i], 1e3 * st.width_sd[i],
                1e3 * st.height_sd_edge_excluded[i], 1e3 * st.width_sd_edge_excluded[i],
                1e3 * self.height_maps[i].mean()))
        lines.append('mean   %8.3f  %8.3f  %11.3f  %11.3f' % (
            1e3 * st.height_sd.mean(), 1e3 * st.width_sd.mean(),
            1e3 * st.height_sd_edge_excluded.mean(), 1e3 * st.width_sd_edge_excluded.mean()))
        return '\n'.join(lines)


#: Relative input step, window and settling time of :func:`plant_sensitivity`.
SENSITIVITY_REL_STEP = 0.05
SENSITIVITY_WINDOW_S = 1.0
SENSITIVITY_SETTLE_S = 1.0
SENSITIVITY_POINTS = 9


def plant_sensitivity(plant, robot: SimRobot, u, control_period: float = 0.1,
                      rel_step: float = SENSITIVITY_REL_STEP,
                      window: float = SENSITIVITY_WINDOW_S,
                      settle: float = SENSITIVITY_SETTLE_S) -> np.ndarray:
    """The plant's own sensitivity ``d [dh, w] / d [v_T, v_W]`` [2, 2] about the control
    period about to run, by forward differences on copies (the plant and robot are not
    touched).

    Three copies of the plant and the robot run from their present state for ``window``
    seconds, one at ``u`` (m/s), one with each input raised by ``rel_step`` of its value,
    then ``settle`` seconds more at ``u`` (the pool freezes what it holds); the layer's dh
    and w are averaged (``surface``, :data:`SENSITIVITY_POINTS` points) over the stretch the
    window laid at ``u``. The input is held over a window because a plant's bead answers an
    input over its pool's length, not within one period (the one-period change is below its
    noise at low travel speeds). The copies draw the same noise (the plant's random state is
    copied with it). Rows dh, w; columns v_T, v_W; m / (m/s). A window cut short by the path
    end is read over what it laid. Raises ValueError for a non-positive or non-finite input.
    """
    u = np.asarray(u, dtype=float).reshape(2)
    if not (np.all(np.isfinite(u)) and np.all(u > 0.0)):
        raise ValueError('plant_sensitivity needs positive finite inputs, got %r' % (u,))
    if not (math.isfinite(rel_step) and rel_step > 0.0):
        raise ValueError('rel_step must be > 0, got %r' % (rel_step,))
    if not (math.isfinite(window) and window >= control_period and math.isfinite(settle)
            and settle >= 0.0):
        raise ValueError('window must be >= one period and settle >= 0, got %r, %r'
                         % (window, settle))
    dt = control_period / SUBSTEPS_PER_PERIOD
    s0 = robot.s
    n_window = max(int(round(window / control_period)), 1)
    n_settle = max(int(round(settle / control_period)), 0)

    def run(u_window):
        p, r = copy.deepcopy(plant), copy.deepcopy(robot)
        s_end = None
        for j in range(n_window + n_settle):
            if r.at_end:
                break
            v_t, v_w = (u_window if j < n_window else u)
            r.set_speed(float(v_t))
            for _ in range(SUBSTEPS_PER_PERIOD):
                p.step(dt, r.s, r.speed, float(v_w), True)
                r.step(dt)
            if j == n_window - 1:
                s_end = r.s
        return p, (r.s if s_end is None else s_end)

    base, s_end = run(u)
    points = s0 + (s_end - s0) * (np.arange(SENSITIVITY_POINTS) + 0.5) / SENSITIVITY_POINTS

    def read(p):
        geo = np.array([p.surface(float(x)) for x in points])
        return np.array([np.mean(geo[:, 0] - geo[:, 2]), np.mean(geo[:, 1])])

    y0 = read(base)
    jac = np.zeros((2, 2))
    for j in range(2):
        du = np.zeros(2)
        du[j] = rel_step * u[j]
        jac[:, j] = (read(run(u + du)[0]) - y0) / du[j]
    return jac


def run_open_loop_build(plant, robot: SimRobot, n_layers: int = 25,
                        torch_speed: float = 0.0075, wire_feed_rate: float = 0.0635,
                        control_period: float = 0.1, dwell: float = 45.0, seed: int = 0,
                        input_fn: InputFn | None = None, end_fn: EndFn | None = None,
                        interpass: tuple[float, float, float] | None = None,
                        runout_time: float = RUNOUT_TIME_S) -> BuildResult:
    """
    Build `n_layers` back and forth (layer i runs +1 if i is even) and record it.

    Each layer: start_layer, arc on at the start end; every `control_period` [s] the
    inputs (v_T [m/s], v_W [m/s]) come from `input_fn(layer, k, s)` (k: period index,
    s: torch position [m]) or are the constants `torch_speed`, `wire_feed_rate`; robot
    and plant advance in sub-steps of control_period / 5 until the torch reaches the path
    end; then, where `end_fn(layer)` gives a crater fill (t_cf [s], v_W [m/s]), the torch
    is held at the path end with the arc on for t_cf; then arc off, end_layer, the robot's
    run-out past the path end (`runout_time` [s] of idle cooling, as through the graph)
    and `dwell` [s] of idle cooling, or with `interpass` = (T_ip [degC], min, max dwell
    [s]) the wait until the temperature proxy at the next layer's start point is at or
    below T_ip (checked every INTERPASS_STEP_S), within [min, max]. The plant is reset with `seed`;
    the robot's path length must equal the plant's.
    """
    if not (math.isfinite(runout_time) and runout_time >= 0.0):
        raise ValueError('runout_time %r is invalid; allowed: >= 0 s' % (runout_time,))
    if abs(robot.params.length - plant.length) > 1e-9:
        raise ValueError('robot path length %g m differs from the plant length %g m'
                         % (robot.params.length, plant.length))
    dt = control_period / SUBSTEPS_PER_PERIOD
    max_periods = int(MAX_LAYER_TIME / control_period)
    plant.reset(seed)
    records, heights, dwells, fills = [], [], [], []
    sim_time = 0.0
    wall0 = time.perf_counter()
    for layer in range(n_layers):
        direction = 1 if layer % 2 == 0 else -1
        plant.start_layer(layer, direction)
        robot.start_layer(layer, direction)
        s0 = robot.s
        rows = []
        k = 0
        while not robot.at_end:
            if k >= max_periods:
                raise RuntimeError('layer %d did not reach its end within %g s'
                                   % (layer, MAX_LAYER_TIME))
            if input_fn is None:
                v_t, v_w = torch_speed, wire_feed_rate
            else:
                v_t, v_w = input_fn(layer, k, robot.s)
            robot.set_speed(v_t)
            for _ in range(SUBSTEPS_PER_PERIOD):
                plant.step(dt, robot.s, robot.speed, v_w, True)
                robot.step(dt)
            k += 1
            s = robot.s
            back = min(SAMPLE_LAG, abs(s - s0))
            top, width, prev = plant.surface(s - direction * back)
            rows.append((k * control_period, s, v_t, v_w, top - prev, width,
                         plant.temperature_proxy(s, direction)))
        t_cf = 0.0
        if end_fn is not None:
            t_cf, v_cf = end_fn(layer)
            t_cf = max(float(t_cf), 0.0)
            n_fill = int(round(t_cf / dt))
            for _ in range(n_fill):
                plant.step(dt, robot.s, 0.0, v_cf, True)
            t_cf = n_fill * dt
        plant.end_layer()
        plant.idle(runout_time)
        wait = dwell
        if interpass is not None and layer + 1 < n_layers:
            t_ip, lo, hi = interpass
            nxt = 1 if (layer + 1) % 2 == 0 else -1
            s_next = 0.0 if nxt > 0 else plant.length
            wait = 0.0
            if lo > 0.0:
                plant.idle(lo)
                wait = lo
            while wait < hi and plant.temperature_proxy(s_next, nxt) > t_ip:
                step = min(INTERPASS_STEP_S, hi - wait)
                plant.idle(step)
                wait += step
        else:
            plant.idle(dwell)
        dwells.append(wait)
        fills.append(t_cf)
        sim_time += k * control_period + t_cf + runout_time + wait
        heights.append(plant.height_map()[1])
        cols = np.array(rows, dtype=float).reshape(-1, 7).T
        records.append(LayerRecord(layer, direction, *cols))
    wall_time = time.perf_counter() - wall0
    return BuildResult(records, plant.height_map()[0], heights, plant.layer_height_maps(),
                       plant.layer_width_maps(), sim_time, wall_time, dwells, fills)


def main(argv=None) -> None:
    """Run the constant-input baseline build and print its SD table and speed."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--layers', type=int, default=25)
    ap.add_argument('--torch-speed', type=float, default=0.0075, help='m/s')
    ap.add_argument('--wire-feed', type=float, default=0.0635, help='m/s')
    ap.add_argument('--dwell', type=float, default=45.0, help='s between layers')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--preset', default=None, help='YAML preset file or name')
    args = ap.parse_args(argv)
    plant = ThinWallPlant.from_preset(args.preset)
    result = run_open_loop_build(plant, SimRobot(), n_layers=args.layers,
                                 torch_speed=args.torch_speed,
                                 wire_feed_rate=args.wire_feed, dwell=args.dwell,
                                 seed=args.seed)
    print(result.stats_table())
    print('simulated %.0f s of process in %.3f s wall: %.0fx real time'
          % (result.sim_time, result.wall_time, result.real_time_factor))


if __name__ == '__main__':
    main()
