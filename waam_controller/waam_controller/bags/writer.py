"""Crash-tolerant rosbag2 writing on top of rosbags.

`BagWriter` writes serialized CDR messages as they arrive. With the sqlite3 storage it
commits every `checkpoint_period` seconds and rewrites metadata.yaml to describe what is
committed, so a recorder killed abruptly (SIGKILL) leaves a bag that rosbags and rosbag2
open, missing at most the last period. `close()` finishes it the normal way.
"""
import os
import time
from typing import Dict

from rosbags.rosbag2 import StoragePlugin, Writer
from ruamel.yaml import YAML

STORAGES = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}


class BagWriter:
    """Append messages to a new rosbag2 bag folder."""

    def __init__(self, path: str, typestore, storage: str = 'sqlite3',
                 checkpoint_period: float = 1.0):
        if storage not in STORAGES:
            raise ValueError('storage %r unknown; allowed: %s' % (storage, ', '.join(STORAGES)))
        self.path = path
        self.storage = storage
        self.typestore = typestore
        self.period = checkpoint_period
        self._writer = Writer(path, version=Writer.VERSION_LATEST,
                              storage_plugin=STORAGES[storage])
        self._writer.open()
        self._connections: Dict[str, object] = {}
        self._last_checkpoint = time.monotonic()
        self.count = 0

    def connection(self, topic: str, msgtype: str, qos_profiles=None):
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                               serialization_format='cdr',
                                               offered_qos_profiles=qos_profiles or [])
            self._connections[topic] = conn
        return conn

    def write(self, topic: str, msgtype: str, timestamp_ns: int, data: bytes) -> None:
        self._writer.write(self.connection(topic, msgtype), timestamp_ns, data)
        self.count += 1
        if self.storage == 'sqlite3' and time.monotonic() - self._last_checkpoint >= self.period:
            self.checkpoint()

    def checkpoint(self) -> None:
        """Commit what was written and describe it in metadata.yaml (sqlite3 only)."""
        self._last_checkpoint = time.monotonic()
        storage = self._writer.storage
        if storage is None or self.storage != 'sqlite3':
            return
        storage.conn.commit()
        w = self._writer
        start = w.min_timestamp if self.count else 0
        duration = max(0, w.max_timestamp - w.min_timestamp) if self.count else 0
        name = os.path.basename(str(storage.path))
        info = {
            'version': w.version, 'storage_identifier': 'sqlite3',
            'relative_file_paths': [name], 'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start}, 'message_count': self.count,
            'topics_with_message_count': [{
                'topic_metadata': {'name': c.topic, 'type': c.msgtype,
                                   'serialization_format': 'cdr', 'offered_qos_profiles': [],
                                   'type_description_hash': c.digest},
                'message_count': w.counts[c.id]} for c in w.connections],
            'compression_format': '', 'compression_mode': '',
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': self.count}],
            'custom_data': None, 'ros_distro': 'rosbags'}
        yaml = YAML(typ='safe')
        yaml.default_flow_style = False
        tmp = os.path.join(self.path, 'metadata.yaml.tmp')
        with open(tmp, 'w') as f:
            yaml.dump({'rosbag2_bagfile_information': info}, f)
        os.replace(tmp, os.path.join(self.path, 'metadata.yaml'))

    def close(self) -> None:
        if self._writer.storage is not None:
            self._writer.close()
