"""Georeferenced aerial maps: loading and saving (GeoTIFF, map_server PNG + YAML), world <-> pixel
<-> lat/lon transforms, and chips/cells cut out of the map by the Rust tiling kernels.

World coordinates are the map CRS's easting/northing in metres; pixels are ``(u, v)`` with pixel
centres at integers, u east, v south. See ``bevloc.maps.aerial`` for the frames.
"""

from __future__ import annotations

from .aerial import AerialMap
from .geotiff import load_geotiff, save_geotiff
from .io import load_map, save_map
from .mapyaml import load_yaml_map, save_yaml_map
from .tiling import Cells, Chips, extract_cells, extract_chips, rotate_crop

__all__ = [
    "AerialMap",
    "Cells",
    "Chips",
    "extract_cells",
    "extract_chips",
    "load_geotiff",
    "load_map",
    "load_yaml_map",
    "rotate_crop",
    "save_geotiff",
    "save_map",
    "save_yaml_map",
]
