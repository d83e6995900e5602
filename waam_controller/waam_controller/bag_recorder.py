"""Bag recorder: every topic of the graph into a rosbag2 bag (rosbags), crash-tolerant.

Discovers topics as they appear (all of them, or the `topics` list), subscribes to each with
the reliability and durability its publishers offer (as rosbag2 does), and writes the
serialized messages unchanged with the message definitions embedded, stamped with the
receive time on the node clock (sim time in simulation). With sqlite3 storage it commits
and rewrites metadata.yaml every `checkpoint_period`, so a SIGKILL loses at most that.

It publishes, latched on `recorder_status`, which topics it records and for each how many
of the publishers in the graph its subscription has matched (`matched/known`): a build
should start only once the control-path topics are all matched, or their first messages
are published before the middleware connects them to the recorder and are not in the bag.
Its value `layer_records` counts the layer records received: a client that stops the graph
after a build waits for its last layer record to be counted.
"""
import importlib
import os
import re
import struct
import time

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from waam_common import qos
from waam_common.bag_types import waam_typestore
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param, ParameterError
from waam_common.stamps import to_ns
from waam_common.take import drain
from waam_interfaces.msg import LayerPlan

from waam_controller.bags.writer import BagWriter, STORAGES

SKIP = ('/rosout', '/parameter_events')
RECORDS_KEY = 'layer_records'   # recorder_status value: layer records received
# at shutdown, the recorder stops once no message has come for this long (s)
QUIET_S = 0.3
#: s, longest the recorder goes on taking messages after a stop signal: long enough for a
#: backlog of a loaded machine (writing a thousand messages can take seconds), short enough
#: that a stream that never goes quiet, from outside the graph, cannot keep the bag open
DRAIN_MAX_S = 8.0

PARAMS = [
    Param('bag_path', '', 'folder of the new bag (must not exist); "": recorder idle'),
    Param('split_by_build', False, 'one bag per build: bag_path is a folder, each build '
          '(layer_plan build_id) goes into bag_path/<build_id>'),
    Param('storage', 'sqlite3', 'rosbag2 storage', choices=tuple(STORAGES)),
    Param('topics', [''], 'topics to record ([""]: every topic of the graph; in a namespace, '
          'every topic under it), names relative to the namespace'),
    Param('repeat_latched', ['/layer_plan', '/active_model', '/model_update', '/arc_state'],
          'state topics whose last message starts every new bag (split_by_build), names '
          'relative to the namespace'),
    Param('discovery_period', 0.5, 's (wall) between looks for new topics', 0.05, 60.0),
    Param('checkpoint_period', 1.0, 's (wall) between commits (sqlite3)', 0.05, 60.0),
    Param('late_window', 5.0, 's (wall) after the plan of a new build during which a message '
          'stamped before that plan still goes into the previous build\'s bag (split_by_build; '
          'a reliable sample lost on the way is resent seconds later)', 0.0, 120.0),
]


def header_stamp_ns(data: bytes):
    """Stamp (ns) of a serialized message whose first field is a std_msgs/Header, read from
    its CDR bytes (4-byte encapsulation, then int32 sec, uint32 nanosec); None if unreadable."""
    if len(data) < 12 or data[1] not in (0, 1):
        return None
    sec, nsec = struct.unpack_from('<iI' if data[1] == 1 else '>iI', data, 4)
    return sec * 1_000_000_000 + nsec


def message_class(type_name: str):
    """'pkg/msg/Name' -> the generated Python class."""
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module('%s.%s' % (pkg, kind)), name)


def build_bag_path(root: str, build_id: str) -> str:
    """A new bag folder for `build_id` inside `root`, whatever the id holds.

    The id is untrusted (it comes in a message): characters other than letters, digits,
    '.', '_' and '-' become '_', leading dots are dropped, it is cut to 100 characters, and
    an existing folder gets a '-2', '-3', ... suffix, so nothing is written outside `root`
    and no earlier bag is touched.
    """
    name = re.sub(r'[^A-Za-z0-9._-]', '_', str(build_id)).lstrip('.')[:100] or 'build'
    path = os.path.join(root, name)
    n = 2
    while os.path.exists(path):
        path = os.path.join(root, '%s-%d' % (name, n))
        n += 1
    return path


class BagRecorder(Node):
    """Records the graph's topics."""

    def __init__(self, **kwargs):
        super().__init__('bag_recorder', **kwargs)
        p = declare_all(self, PARAMS)
        # In a namespace (two cells in one ROS domain) only the topics under it are this
        # cell's; the bag keeps their full names, the parameters and the status name them
        # relative to it.
        ns = self.get_namespace().rstrip('/')
        self._ns = ns
        self.only = {'/' + t.lstrip('/') for t in p['topics'] if t}
        self._repeat = {'/' + t.lstrip('/') for t in p['repeat_latched'] if t}
        self.p = p
        self.writer = None
        self.bags = []
        # the previous build's bag, kept open for late messages: (writer, cut ns, until)
        self._previous = None
        self.late_to_previous = 0
        self._stamped = set()       # topics whose messages start with a std_msgs/Header
        self._subs = {}
        self._kinds = {}            # topic -> (type name, latched)
        self._latched = {}          # topic -> (type, last message) to repeat in a new bag
        self._build = None
        self._failed = None         # path of a bag that could not be written
        self._failure = ''          # what went wrong with it
        self.write_errors = 0
        self.lost_after_error = 0
        self.skipped = set()
        self._status = None
        self.layer_records = 0      # layer records received (published on recorder_status)
        self._record_topic = ns + '/layer_record'
        self._last_write = time.monotonic()
        self._status_pub = self.create_publisher(DiagnosticStatus, 'recorder_status',
                                                 qos.LATCHED)
        if p['bag_path']:
            if p['split_by_build']:
                os.makedirs(p['bag_path'], exist_ok=True)
                self.create_subscription(LayerPlan, 'layer_plan', self._on_plan, qos.LATCHED)
            else:
                self._open(p['bag_path'])
            self.create_timer(p['discovery_period'], self._discover,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
            self._discover()

    def _open(self, path: str) -> None:
        try:
            self.writer = BagWriter(path, waam_typestore(), self.p['storage'],
                                    self.p['checkpoint_period'])
        except Exception as err:  # an existing folder, no permission, ...
            raise ParameterError("parameter 'bag_path': cannot create bag %r (%s)"
                                 % (path, err))
        self.bags.append(path)
        now = self.get_clock().now().nanoseconds
        try:
            for topic, (type_name, data) in self._latched.items():
                self.writer.write(topic, type_name, now, data)
        except Exception as err:   # noqa: BLE001 - the disk, again
            self._write_failed(err)

    def _on_plan(self, msg: LayerPlan) -> None:
        if not msg.active or not msg.build_id or msg.build_id == self._build:
            return
        self._build = msg.build_id
        # What is queued now was received before this plan: the end of the previous build
        # (its last bead geometry, its layer record) belongs in the previous bag. So does
        # what is stamped before the plan and comes later (a sample resent after a loss):
        # the previous bag stays open for `late_window` s for those.
        self._drain_all()
        self._close_previous()
        if self.writer is not None and self.p['late_window'] > 0.0:
            cut = to_ns(msg.header.stamp)
            cut = cut if cut > 0 else self.get_clock().now().nanoseconds
            self._previous = (self.writer, cut, time.monotonic() + self.p['late_window'])
            self.writer = None
        else:
            self._close()
        path = build_bag_path(self.p['bag_path'], msg.build_id)
        try:
            self._open(path)
        except ParameterError as err:
            self.get_logger().error('build %r not recorded: %s' % (msg.build_id, err))
            return
        self.get_logger().info('recording build %s into %s' % (msg.build_id, self.bags[-1]))

    def _drain_all(self, latched_too: bool = False) -> int:
        """Write what is queued on the recorded topics; return how many messages."""
        n = 0
        for topic, (type_name, latched) in self._kinds.items():
            if latched_too or not latched:
                for queued in drain(self._subs[topic], 100000):
                    self._write(topic, type_name, queued, latched)
                    n += 1
        return n

    def prepare_shutdown(self, reason: str, graceful: bool = True):
        """A stop signal (any): write what is queued, then keep taking messages until none
        has come for QUIET_S (those still on their way from nodes that stopped just before),
        at most DRAIN_MAX_S."""
        t0 = time.monotonic()
        n = self._drain_all(latched_too=True)
        self.get_logger().info('%s: wrote the %d queued messages in %.2f s; taking what is '
                               'still arriving' % (reason, n, time.monotonic() - t0))
        self._last_write = time.monotonic()
        deadline = self._last_write + DRAIN_MAX_S

        def done():
            if time.monotonic() > deadline:
                self.get_logger().warn('messages still arriving %.0f s after the stop: '
                                       'closing the bag' % DRAIN_MAX_S)
                return True
            return (self._drain_all(latched_too=True) == 0
                    and time.monotonic() - self._last_write > QUIET_S)
        return done

    def _relative(self, topic: str) -> str:
        """The name under this node's namespace ('/cellA/layer_plan' -> '/layer_plan');
        None for a topic outside it."""
        if not self._ns:
            return topic
        return topic[len(self._ns):] if topic.startswith(self._ns + '/') else None

    def _wanted(self, topic: str) -> bool:
        rel = self._relative(topic)
        if rel is None or rel in SKIP or '/_action/' in rel or rel.startswith('/_'):
            return False
        return not self.only or rel in self.only

    def _discover(self) -> None:
        self._close_previous(due_only=True)
        self._resume()
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self.skipped or not self._wanted(topic):
                continue
            type_name = types[0]
            if not self.get_publishers_info_by_topic(topic):
                continue  # known only from subscribers so far: its QoS comes with a publisher
            try:
                cls = message_class(type_name)
                waam_typestore().generate_msgdef(type_name)
            except Exception as err:
                self.skipped.add(topic)
                self.get_logger().warn('not recording %s (%s): %s' % (topic, type_name, err))
                continue
            profile = self._qos_for(topic)
            latched = profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
            self._kinds[topic] = (type_name, latched)
            fields = list(cls.get_fields_and_field_types().items())
            if fields and fields[0] == ('header', 'std_msgs/Header'):
                self._stamped.add(topic)
            self._subs[topic] = self.create_subscription(
                cls, topic,
                lambda data, t=topic, n=type_name, keep=latched: self._on_raw(t, n, data, keep),
                profile, raw=True)
        self._publish_status()  # the matched counts change without new topics

    def matched(self) -> dict:
        """topic -> (publishers matched by our subscription, publishers in the graph)."""
        return {t: (sub.get_publisher_count(), self.count_publishers(t))
                for t, sub in self._subs.items()}

    def _publish_status(self) -> None:
        values = sorted(self.matched().items())
        failed = self._failed is not None     # ERROR until it records again
        key = (tuple(values), self.layer_records, failed)
        if key == self._status:
            return
        self._status = key
        st = DiagnosticStatus(level=DiagnosticStatus.ERROR if failed else DiagnosticStatus.OK,
                              name='bag_recorder',
                              hardware_id=self._failed if failed else (
                                  self.bags[-1] if self.bags else ''),
                              message=self._failure if failed else
                              'recording %d topics' % len(values))
        st.values = [KeyValue(key=self._relative(t), value='%d/%d' % mk) for t, mk in values]
        st.values.append(KeyValue(key=RECORDS_KEY, value=str(self.layer_records)))
        self._status_pub.publish(st)

    def _qos_for(self, topic: str) -> QoSProfile:
        infos = self.get_publishers_info_by_topic(topic)
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                      for i in infos)
        return QoSProfile(depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE if reliable
                          else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                          else DurabilityPolicy.VOLATILE)

    def _on_raw(self, topic: str, type_name: str, data: bytes, latched: bool) -> None:
        """Write the message, then those already queued on the topic (a 250 Hz stream comes
        in bursts; one executor round per message costs more than writing it)."""
        self._write(topic, type_name, data, latched)
        if latched:
            # latched topics are slow, and layer_plan starts the next build's bag in
            # _on_plan, which must see each plan before the plan is written
            return
        for queued in drain(self._subs[topic], 1000):
            self._write(topic, type_name, queued, latched)

    def _write(self, topic: str, type_name: str, data: bytes, latched: bool) -> None:
        self._last_write = time.monotonic()
        if topic == self._record_topic:
            # a client that ends the graph after a build waits for its last record here
            self.layer_records += 1
            self._publish_status()
        if latched and self._relative(topic) in self._repeat:
            self._latched[topic] = (type_name, data)
        if self._previous is not None and not latched and topic in self._stamped:
            writer, cut, _ = self._previous
            stamp = header_stamp_ns(data)
            if stamp is not None and 0 < stamp < cut:
                try:
                    writer.write(topic, type_name, self.get_clock().now().nanoseconds, data)
                    self.late_to_previous += 1
                except Exception as err:   # noqa: BLE001 - the previous bag is done
                    self.get_logger().error('bag %s: late message not written (%s)'
                                            % (writer.path, err))
                    self._close_previous()
                return
        if self.writer is not None:
            try:
                self.writer.write(topic, type_name, self.get_clock().now().nanoseconds, data)
            except Exception as err:   # noqa: BLE001 - a full disk, a folder removed, ...
                self._write_failed(err)
        elif self._failed is not None:
            self.lost_after_error += 1

    def _write_failed(self, err: Exception) -> None:
        """The bag cannot be written (disk full, folder removed, I/O error): say so on
        recorder_status, close it with what it holds (as far as the disk lets), and record
        on into a new bag beside it once its folder can be written again (`_discover`)."""
        writer, self.writer = self.writer, None
        self._failed = writer.path
        self.write_errors += 1
        try:
            writer.close()
            kept = 'closed with the %d messages written before' % writer.count
        except Exception as close_err:   # noqa: BLE001
            kept = 'could not be closed (%s): what was committed stays readable' % close_err
        message = 'bag %s: write failed (%s: %s); %s; recording stops until its folder can ' \
                  'be written again' % (writer.path, type(err).__name__, err, kept)
        self.get_logger().error(message)
        self._failure = message
        self._publish_status()

    def _resume(self) -> None:
        """After a write error: a new bag next to the failed one, once its folder exists
        and can be written (checked by creating the bag)."""
        if self._failed is None or not os.path.isdir(os.path.dirname(
                os.path.abspath(self._failed))):
            return
        n = 2
        while os.path.exists('%s_%d' % (self._failed, n)):
            n += 1
        path = '%s_%d' % (self._failed, n)
        try:
            self._open(path)
        except ParameterError:
            return
        self.get_logger().warn('recording again, into %s (%d messages lost while the bag '
                               'could not be written)' % (path, self.lost_after_error))
        self._failed = None
        self._status = None

    def _close_previous(self, due_only: bool = False) -> None:
        if self._previous is None or (due_only and time.monotonic() < self._previous[2]):
            return
        writer = self._previous[0]
        self._previous = None
        try:
            writer.close()
        except Exception as err:   # noqa: BLE001
            self.get_logger().error('bag %s: could not be closed (%s)' % (writer.path, err))
            return
        self.get_logger().info('bag closed: %d messages in %s (%d came after the next '
                               "build's plan)" % (writer.count, writer.path,
                                                  self.late_to_previous))
        self.late_to_previous = 0

    def _close(self) -> None:
        self._close_previous()
        if self.writer is not None:
            writer, self.writer = self.writer, None
            try:
                writer.close()
            except Exception as err:   # noqa: BLE001
                self.get_logger().error('bag %s: could not be closed (%s)' % (writer.path, err))
                return
            self.get_logger().info('bag closed: %d messages in %s'
                                   % (writer.count, writer.path))

    def destroy_node(self):
        try:
            self._drain_all(latched_too=True)
        except Exception:   # noqa: BLE001 - the context went first: close what we have
            pass
        self._close()
        return super().destroy_node()


def main(args=None):
    raise SystemExit(run_node(BagRecorder, args))


if __name__ == '__main__':
    main()
