"""Conversions between ROS stamps and seconds."""
from builtin_interfaces.msg import Time


def to_sec(stamp) -> float:
    """builtin_interfaces/Time -> seconds (float)."""
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_ns(seconds: float) -> int:
    """Seconds -> integer nanoseconds (rounded)."""
    return int(round(seconds * 1e9))


def to_stamp(seconds: float) -> Time:
    """Seconds -> builtin_interfaces/Time (rounded to the nanosecond)."""
    ns = sec_to_ns(seconds)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def to_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec
