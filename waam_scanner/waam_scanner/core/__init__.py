"""ROS-free numeric core of the WAAM line-scanner package (SI units, m)."""

from waam_scanner.core.height_map import LayerHeightMap
from waam_scanner.core.profile import extract_geometry
from waam_scanner.core.profile import Geometry
from waam_scanner.core.profile import INVALID_REASONS
from waam_scanner.core.profile import lateral_grid
from waam_scanner.core.profile import render_profile
from waam_scanner.core.profile import ScannerParams
from waam_scanner.core.profile import window_geometry
from waam_scanner.core.profile import WindowMeasurement

__all__ = [
    'extract_geometry',
    'Geometry',
    'INVALID_REASONS',
    'LayerHeightMap',
    'lateral_grid',
    'render_profile',
    'ScannerParams',
    'window_geometry',
    'WindowMeasurement',
]
