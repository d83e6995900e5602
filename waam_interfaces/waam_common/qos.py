"""QoS profiles per stream (ros2/demos quality_of_service_demo; nav2 conventions)."""
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

# Raw sensor streams at 250 Hz (line profiles, joint states): best effort, newest wins.
SENSOR = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                    reliability=ReliabilityPolicy.BEST_EFFORT,
                    durability=DurabilityPolicy.VOLATILE)
# A sensor stream delivered reliably (simulated scanner, or a driver that offers it).
RELIABLE_SENSOR = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
# Process commands, applied inputs, predictions, geometry: every sample matters.
CONTROL = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
# The same streams where every sample goes into a record (the build sequencer's per-layer
# statistics and the bag): CONTROL matching, depth 1000 on both ends. A subscriber needs
# the queue for a stalled executor (depth 20 is 80 ms of wall time at 10 Hz and 25x real
# time); the publisher needs the history for a reliable resend to a reader that fell
# behind, since a sample pushed out of a KEEP_LAST writer's history is lost to any reader
# that had not acknowledged it (one reader then records it and the other does not).
CONTROL_RECORD = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
# Streamed robot state at 250 Hz: reliable so the sequencer sees the path end.
STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)
# Latched state: the active model, the layer plan, the arc state.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Per-layer records: reliable, a late joiner gets the recent layers.
RECORD = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
# /clock as rclpy's own time source subscribes to it.
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                   reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE)
