"""LineProfile <-> numpy, kept in one place (fast paths for 250 Hz streams)."""
from array import array

import numpy as np


def to_float32_array(values: np.ndarray) -> array:
    """numpy -> array('f'), the type rosidl's float32[] setter accepts without a copy loop."""
    out = array('f')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float32).tobytes())
    return out


def profile_points(msg) -> tuple[np.ndarray, np.ndarray]:
    """LineProfile -> (y, z) float64 arrays (m)."""
    y = np.frombuffer(msg.y, dtype=np.float32).astype(np.float64) if len(msg.y) else np.empty(0)
    z = np.frombuffer(msg.z, dtype=np.float32).astype(np.float64) if len(msg.z) else np.empty(0)
    return y, z
