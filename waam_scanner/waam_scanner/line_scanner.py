"""Line-scanner profile publisher (simulated): raw laser lines across the bead at 250 Hz.

The scanner trails the torch by `trailing_offset` along the path, so each line is taken at
s_scan = s_torch - direction * offset, behind the torch, as on the paper's cell. Inside
`cell_sim` the simulator calls `publish_line` with the plant's surface; stand-alone the node
renders a static test wall of `test_wall_height` and `test_wall_width` at the position of the
streamed torch state (for checking a processing chain without a plant). A real scanner driver
publishes the same `line_profile` messages.
"""
import numpy as np
from rclpy.node import Node
from waam_common import qos
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param, ParameterError
from waam_interfaces.msg import LineProfile, TorchState

from waam_scanner.conversions import to_float32_array
from waam_scanner.core.profile import lateral_grid, render_profile, ScannerParams

#: Injectable faults (names that no YAML parser reads as numbers): no lines; NaN heights;
#: every other point infinite; no points; points in random order;
#: 100 times the points; every line sent twice; pairs of lines sent in swapped order.
FAULTS = ('none', 'blackout', 'nan_heights', 'inf_points', 'empty', 'unsorted', 'oversized',
          'duplicate', 'reorder')

def parse_fault_sequence(text: str) -> list:
    """The faults of `fault_sequence` (ParameterError naming it and the allowed names)."""
    names = [t.strip() for t in str(text).split(',') if t.strip()]
    bad = [n for n in names if n not in FAULTS]
    if bad or (str(text).strip() and not names):
        raise ParameterError("parameter 'fault_sequence': value %r is not allowed; allowed: "
                             "comma-separated names from %s" % (text, ', '.join(FAULTS)))
    return names


PARAMS = [
    Param('rate', 250.0, 'Hz, line rate (stand-alone; in cell_sim the simulator sets it)',
          1.0, 2000.0),
    Param('trailing_offset', 0.015, 'm, distance the laser line trails the torch', 0.0, 0.1),
    Param('n_points', 160, 'points per laser line', 16, 4096),
    Param('half_span', 0.012, 'm, half the lateral field of view', 0.002, 0.1),
    Param('point_noise_std', 2e-5, 'm, gaussian noise on every point', 0.0, 1e-3),
    Param('dropout_probability', 0.01, 'probability that a point has no return', 0.0, 0.9),
    Param('outlier_probability', 0.002, 'probability that a point is a spike', 0.0, 0.5),
    Param('seed', 1, 'seed of the scanner noise', 0, 2**31 - 1),
    Param('frame_id', 'line_scanner', 'frame of the laser line'),
    Param('reliable', False, 'publish reliably (the simulator does, so that no line is lost '
          'and builds are reproducible); a sensor stream is best effort otherwise'),
    Param('test_wall_height', 0.0018, 'm, stand-alone only: height of the static test wall',
          0.0, 1.0),
    Param('test_wall_width', 0.0052, 'm, stand-alone only: width of the static test wall',
          0.0, 0.05),
    Param('fault', 'none', 'fault injection (tests): what the scanner does wrong for '
          '`fault_duration` seconds from `fault_start` seconds after the first line of layer '
          '`fault_layer`', choices=FAULTS),
    Param('fault_sequence', '', 'fault injection (tests): comma-separated faults, one per '
          'layer from `fault_layer` on, each for `fault_duration` seconds from `fault_start` '
          '("" : `fault` alone)'),
    Param('fault_layer', 0, 'layer of the injected fault', 0, 100000),
    Param('fault_start', 3.0, 's after the first line of the layer', 0.0, 3600.0),
    Param('fault_duration', 1.0, 's the fault lasts', 0.0, 3600.0),
]


class LineScanner(Node):
    """Publishes laser-line profiles across the wall behind the torch."""

    def __init__(self, driven: bool = False, **kwargs):
        super().__init__('line_scanner', **kwargs)
        p = declare_all(self, PARAMS)
        self.offset = p['trailing_offset']
        self.params = ScannerParams(
            n_points=p['n_points'], half_span=p['half_span'],
            point_noise_std=p['point_noise_std'], dropout_prob=p['dropout_probability'],
            outlier_prob=p['outlier_probability'])
        self._rng = np.random.default_rng(p['seed'])
        self._frame = p['frame_id']
        self._y = to_float32_array(lateral_grid(self.params))
        sequence = parse_fault_sequence(p['fault_sequence'])
        self._fault = (tuple(sequence) if sequence else (p['fault'],), p['fault_layer'],
                       p['fault_start'], p['fault_duration'])
        self._layer_t0 = {}         # layer -> stamp of its first line, s
        self._held = None           # 'reorder': the line held back
        self.faulty_lines = 0
        self._pub = self.create_publisher(LineProfile, 'line_profile',
                                          qos.RELIABLE_SENSOR if p['reliable'] else qos.SENSOR)
        self._torch = None
        self._test_wall = (p['test_wall_height'], p['test_wall_width'])
        if not driven:
            self.create_subscription(TorchState, 'torch_state', self._on_torch, qos.STATE)
            self.create_timer(1.0 / p['rate'], self._tick)

    def scan_position(self, torch_s: float, direction: int) -> float:
        return torch_s - (1 if direction >= 0 else -1) * self.offset

    def publish_line(self, stamp, layer: int, direction: int, torch_s: float, surface) -> None:
        """Render and publish one line; `surface(s)` -> (top, width, previous top) in m."""
        s = self.scan_position(torch_s, direction)
        top, width, prev = surface(s)
        _, z = render_profile(top, width, prev, self.params, self._rng)
        m = LineProfile()
        m.header.stamp = stamp
        m.header.frame_id = self._frame
        m.layer = layer
        m.direction = 1 if direction >= 0 else -1
        m.s = s
        m.torch_s = torch_s
        m.y = self._y
        m.z = to_float32_array(z)
        fault = self._active_fault(stamp, layer)
        if fault == 'none':
            self._publish(m)
            return
        self.faulty_lines += 1
        if fault == 'blackout':
            return
        if fault in ('nan_heights', 'inf_points'):
            bad = np.asarray(z, dtype=np.float32).copy()
            bad[::2 if fault == 'inf_points' else 1] = (np.nan if fault == 'nan_heights'
                                                          else np.inf)
            m.z = to_float32_array(bad)
        elif fault == 'empty':
            m.y, m.z = to_float32_array([]), to_float32_array([])
        elif fault == 'unsorted':
            order = self._rng.permutation(len(self._y))
            m.y = to_float32_array(np.asarray(self._y)[order])
            m.z = to_float32_array(np.asarray(z)[order])
        elif fault == 'oversized':
            m.y = to_float32_array(np.tile(np.asarray(self._y), 100))
            m.z = to_float32_array(np.tile(np.asarray(z), 100))
        elif fault == 'duplicate':
            self._pub.publish(m)
        elif fault == 'reorder':
            if self._held is None:
                self._held = m
                return
            self._pub.publish(m)
            m, self._held = self._held, None
        self._pub.publish(m)

    def _publish(self, m: LineProfile) -> None:
        if self._held is not None:  # the fault is over: the held line goes out late
            self._pub.publish(self._held)
            self._held = None
        self._pub.publish(m)

    def _active_fault(self, stamp, layer: int) -> str:
        kinds, f_layer, start, duration = self._fault
        t = stamp.sec + stamp.nanosec * 1e-9
        t0 = self._layer_t0.setdefault(layer, t)
        i = layer - f_layer
        if not (0 <= i < len(kinds)) or not (start <= t - t0 < start + duration):
            return 'none'
        return kinds[i]

    def _on_torch(self, msg: TorchState) -> None:
        self._torch = msg

    def _tick(self) -> None:
        t = self._torch
        if t is None or not t.moving:
            return
        h, w = self._test_wall
        self.publish_line(self.get_clock().now().to_msg(), t.layer, t.direction, t.s,
                          lambda s: (h, w, 0.0))


def main(args=None):
    raise SystemExit(run_node(LineScanner, args))


if __name__ == '__main__':
    main()
