"""Profile processing: laser lines in at 250 Hz, bead geometry out at the control rate.

Each line is read with the robust extractor of `core.profile` (a line it cannot read is
marked invalid, never turned into a number). The lines of one control period (grouped by
their stamps on the sim or wall clock) are aggregated into one `BeadGeometry`, tagged with
the path position the scanner measured. The layer height increment is measured against the
previous layer's surface as this node recorded it, looked up by absolute path position, so
back-and-forth layers line up.

Lines whose stamp repeats or goes back in time within a layer are dropped (a period already
aggregated cannot take them) and counted; a gap of more than `gap_warning` between two lines
of a layer (the scanner stopped) is reported. Each kind is reported on `diagnostics` once per
layer, with the running counts.
"""
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from waam_common import qos
from waam_common.frames import PATH_FRAME
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param
from waam_common.stamps import to_ns, to_sec, to_stamp
from waam_common.take import drain
from waam_interfaces.msg import BeadGeometry, LineProfile

from waam_scanner.conversions import profile_points
from waam_scanner.core.height_map import LayerHeightMap
from waam_scanner.core.profile import (extract_geometry, Geometry, ScannerParams,
                                       window_geometry)

PARAMS = [
    Param('control_rate', 10.0, 'Hz, rate of bead_geometry (one per control period)',
          1.0, 100.0),
    Param('min_valid_profiles', 5, 'valid lines a period needs for a valid measurement',
          1, 1000),
    Param('max_points', 4096, 'lines with more points are refused as oversized', 16, 65536),
    Param('bin_width', 0.0005, 'm, path bin of the recorded layer surface', 1e-5, 0.01),
    Param('reliable_input', False, 'subscribe to line_profile reliably (only matches a '
          'scanner that publishes reliably, as the simulator does)'),
    Param('gap_warning', 0.2, 's, a longer pause between two lines of a layer is reported',
          0.001, 60.0),
    Param('burst_limit', 100, 'lines already queued that one callback works off after the '
          'line it was called for (one executor round per line costs more than the '
          'extraction; 0: one line per round)', 0, 10000),
    Param('flush_delay', 0.2, 's, how long after a period ends its geometry is published '
          'when no newer line arrives', 0.0, 10.0),
]


OVERSIZED = Geometry.invalid('oversized')
#: s, how far ahead of the node's clock a line's stamp may be (the simulator stamps lines
#: within the period its clock has not closed yet, a scanner's clock may run ahead a little,
#: a bag replayed with --clock runs a little behind its lines)
FUTURE_TOLERANCE_S = 5.0


class ProfileProcessor(Node):
    """Turns laser-line profiles into bead geometry at the control rate."""

    def __init__(self, **kwargs):
        super().__init__('profile_processor', **kwargs)
        p = declare_all(self, PARAMS)
        self.period = 1.0 / p['control_rate']
        self.min_valid = p['min_valid_profiles']
        self.max_points = p['max_points']
        self.flush_delay = p['flush_delay']
        self.params = ScannerParams()
        self.surface = LayerHeightMap(bin_width=p['bin_width'])
        self.layer = None
        self.direction = 1
        self._window = None          # index of the period being collected
        self._geoms, self._s = [], []
        self._last_window_seen = None
        self.invalid_lines = 0
        self.gap_warning = p['gap_warning']
        self.dropped = {'duplicated': 0, 'out_of_order': 0, 'future': 0}
        self.gaps = 0
        self._last_ns = None         # stamp of the newest line of this layer
        self._warned = set()         # kinds reported in this layer
        self._pub = self.create_publisher(BeadGeometry, 'bead_geometry', qos.CONTROL_RECORD)
        self._diag = self.create_publisher(DiagnosticArray, 'diagnostics', qos.CONTROL)
        self.burst_limit = p['burst_limit']
        self._sub = self.create_subscription(
            LineProfile, 'line_profile', self._on_lines,
            qos.RELIABLE_SENSOR if p['reliable_input'] else qos.SENSOR)
        self.create_timer(self.period, self._flush_if_due)

    def _on_lines(self, msg: LineProfile) -> None:
        """The line the executor took, then the rest of its burst, in arrival order."""
        self.on_profile(msg)
        for queued in drain(self._sub, self.burst_limit):
            self.on_profile(queued)

    def on_profile(self, msg: LineProfile) -> None:
        if not self._check_stamp(msg):
            return
        t = to_sec(msg.header.stamp)
        window = math.floor(t / self.period + 1e-9)
        if self._window is not None and (window > self._window or msg.layer != self.layer):
            self._flush()
        elif self._window is not None and window < self._window:
            return  # a line from a period already published: out of order, dropped
        if msg.layer != self.layer:
            if self.layer is not None:
                self.surface.start_layer(msg.layer)
            self.layer = msg.layer
        self.direction = msg.direction
        self._window = window
        if max(len(msg.y), len(msg.z)) > self.max_points:
            g = OVERSIZED  # refused before its points are converted (a flood costs nothing)
        else:
            y, z = profile_points(msg)
            g = extract_geometry(y, z, self.params, max_points=self.max_points)
        if not g.valid:
            self.invalid_lines += 1
        self._geoms.append(g)
        self._s.append(msg.s)

    def _check_stamp(self, msg: LineProfile) -> bool:
        """False for a line to drop (duplicated, older stamp, or stamped more than
        FUTURE_TOLERANCE_S ahead of the node's clock: kept, it would become the reference
        every later line of the layer is older than); reports gaps."""
        t_ns = to_ns(msg.header.stamp)
        now = self.get_clock().now().nanoseconds
        if now > 0 and t_ns > now + int(FUTURE_TOLERANCE_S * 1e9):
            self.dropped['future'] += 1
            self._warn('future', msg, 'dropped a laser line stamped %.3f s ahead of the clock '
                       '(stamp %.4f s)' % ((t_ns - now) * 1e-9, t_ns * 1e-9))
            return False
        if msg.layer != self.layer:
            self._last_ns, self._warned = None, set()
        last = self._last_ns
        self._last_ns = t_ns if last is None else max(t_ns, last)
        if last is None:
            return True
        if t_ns <= last:
            kind = 'duplicated' if t_ns == last else 'out_of_order'
            self.dropped[kind] += 1
            self._warn(kind, msg, 'dropped a %s laser line (stamp %.4f s, newest %.4f s)'
                       % (kind.replace('_', '-'), t_ns * 1e-9, last * 1e-9))
            return False
        gap = (t_ns - last) * 1e-9
        if gap > self.gap_warning:
            self.gaps += 1
            self._warn('gap', msg, 'no laser lines for %.2f s (scanner stopped?) up to '
                       's = %.4f m' % (gap, msg.s))
        return True

    def _warn(self, kind: str, msg: LineProfile, text: str) -> None:
        if kind in self._warned:
            return
        self._warned.add(kind)
        self.get_logger().warn(text)
        self._diagnose(msg.header.stamp, text, [
            KeyValue(key='layer', value=str(msg.layer)),
            KeyValue(key='duplicated_lines_total', value=str(self.dropped['duplicated'])),
            KeyValue(key='out_of_order_lines_total', value=str(self.dropped['out_of_order'])),
            KeyValue(key='future_lines_total', value=str(self.dropped['future'])),
            KeyValue(key='gaps_total', value=str(self.gaps))])

    def _flush_if_due(self) -> None:
        if self._window is None:
            return
        now = self.get_clock().now().nanoseconds * 1e-9
        if now >= (self._window + 1) * self.period + self.flush_delay:
            self._flush()

    def _flush(self) -> None:
        geoms, svals, window = self._geoms, self._s, self._window
        self._geoms, self._s, self._window = [], [], None
        if not geoms:
            return
        valid, top, width, s = window_geometry(geoms, svals, min_valid=self.min_valid)
        m = BeadGeometry()
        m.header.stamp = to_stamp((window + 1) * self.period)
        m.header.frame_id = PATH_FRAME
        m.layer = self.layer
        m.direction = self.direction
        m.n_profiles = sum(1 for g in geoms if g.valid)
        m.s = float(s) if math.isfinite(s) else float(svals[len(svals) // 2])
        if valid:
            prev = self.surface.previous(s)
            self.surface.add(s, top)
            dh = top - prev
            valid = math.isfinite(dh)
        if valid:
            m.valid = True
            m.layer_height, m.width, m.total_height = float(dh), float(width), float(top)
        else:
            m.valid = False
            m.layer_height = m.width = m.total_height = float('nan')
            m.reason = 'only %d of %d lines readable' % (m.n_profiles, len(geoms)) \
                if m.n_profiles < self.min_valid else 'no previous-layer surface at s'
            self._report(m)
        self._pub.publish(m)

    def _report(self, m: BeadGeometry) -> None:
        self._diagnose(m.header.stamp, 'invalid bead geometry: ' + m.reason, [
            KeyValue(key='layer', value=str(m.layer)),
            KeyValue(key='s', value='%.4f' % m.s),
            KeyValue(key='invalid_lines_total', value=str(self.invalid_lines))])

    def _diagnose(self, stamp, message: str, values) -> None:
        d = DiagnosticArray()
        d.header.stamp = stamp
        st = DiagnosticStatus(level=DiagnosticStatus.WARN, name='profile_processor',
                              message=message, hardware_id='line_scanner')
        st.values = list(values)
        d.status = [st]
        self._diag.publish(d)


def main(args=None):
    raise SystemExit(run_node(ProfileProcessor, args))


if __name__ == '__main__':
    main()
