"""A rosbags type store that knows ROS 2 Jazzy's standard types and the waam_interfaces ones.

The .msg texts come from the installed waam_interfaces share folder (or the source tree), so
bags carry the exact definitions and other rosbag2 tools can read them.
"""
import functools
import os

from rosbags.typesys import get_types_from_msg, get_typestore, Stores


def _msg_dir() -> str:
    try:
        from ament_index_python.packages import get_package_share_directory
        return os.path.join(get_package_share_directory('waam_interfaces'), 'msg')
    except Exception:  # no ament index: running from the source tree
        here = os.path.dirname(os.path.abspath(__file__))
        return os.path.join(here, '..', 'msg')


@functools.lru_cache(maxsize=1)
def waam_typestore():
    """The Jazzy type store with every waam_interfaces/msg/* type registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    folder = _msg_dir()
    types = {}
    for name in sorted(os.listdir(folder)):
        if name.endswith('.msg'):
            with open(os.path.join(folder, name)) as f:
                types.update(get_types_from_msg(f.read(), 'waam_interfaces/msg/' + name[:-4]))
    store.register(types)
    return store
