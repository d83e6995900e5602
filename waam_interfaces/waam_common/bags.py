"""Reading rosbag2 bags of the stack: what a bag folder is, the bags under a folder, and
opening one with the stack's message definitions (rosbags, no ROS needed).

The one place the model's training data (waam_model.data), the reports and the replay
(waam_tools) find and open bags, and the errors a damaged bag raises.
"""
import os
from pathlib import Path
import sqlite3
import struct
from typing import List, Union

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from waam_common.bag_types import waam_typestore

PathLike = Union[str, os.PathLike]


def _sqlite_errors():
    errors = (sqlite3.Error,)
    try:   # rosbags' SQLite layer, when it uses one
        import apsw
        errors += (apsw.Error,)
    except ImportError:
        pass
    return errors


#: what rosbags, its SQLite layer, the mcap reader and the CDR decoder raise on a damaged
#: bag or on data that does not match its message definition
READ_ERRORS = (AnyReaderError, ReaderError, SerdeError, TypesysError, OSError, struct.error,
               EOFError, KeyError, IndexError, TypeError, ValueError,
               AssertionError) + _sqlite_errors()


def is_bag(path: PathLike) -> bool:
    """Whether ``path`` is a rosbag2 bag folder (contains ``metadata.yaml``)."""
    return (Path(path) / 'metadata.yaml').is_file()


def find_bags(folder: PathLike) -> List[Path]:
    """Bag folders at or below ``folder`` (recursive, sorted; a bag's own subfolders skipped)."""
    folder = Path(folder)
    if is_bag(folder):
        return [folder]
    bags = []
    for root, dirs, _ in os.walk(folder):
        if is_bag(root):
            bags.append(Path(root))
            dirs.clear()
        else:
            dirs.sort()
    return sorted(bags)


def open_bag(path: PathLike) -> AnyReader:
    """An open AnyReader of one bag, with the stack's types for a bag that carries none.
    Raises one of READ_ERRORS if it cannot be opened."""
    reader = AnyReader([Path(path)], default_typestore=waam_typestore())
    reader.open()
    return reader
