"""OpenCV references of the tiling kernels (``bevloc._core.extract_chips`` and friends).

Each chip is one ``cv2.warpAffine`` with ``WARP_INVERSE_MAP`` and a ``dsize`` of S x S, so only
the chip is computed. The affine maps output pixel (col = j, row = i) to the map position
``(u, v) = (cu + cos x - sin y, cv - (sin x + cos y))`` with ``x = (i + 0.5 - S/2) s``,
``y = (j + 0.5 - S/2) s`` (the layout of ``rust/src/tiling/mod.rs``). Validity is the definition
``0 <= u <= W - 1 and 0 <= v <= H - 1`` evaluated on those positions; invalid samples are 0.

OpenCV's uint8 output is rounded to integers (|error| <= 0.5). Older OpenCV builds (and, in
OpenCV 5, 2-channel images) also round each sample position to 1/32 pixel (``INTER_BITS = 5``)
and use fixed-point weights; ``cv2_quantizes_positions()`` tells which behaviour this build has,
and the tests derive their tolerance from it. 2-channel groups are warped one channel at a time.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["chip_affine", "cv2_quantizes_positions", "chip_positions", "extract_cells_cv2", "extract_chips_cv2", "rotate_crop_cv2"]

#: OpenCV warps handle at most 4 channels per call.
_CV_MAX_CHANNELS = 4


def chip_affine(center: tuple[float, float], yaw: float, size: int, scale: float = 1.0) -> np.ndarray:
    """(2, 3) float64 matrix mapping chip (col j, row i, 1) to map (u, v) (cv2 inverse map)."""
    c, s = np.cos(yaw), np.sin(yaw)
    off = (0.5 - size / 2.0) * scale
    # x = i * scale + off, y = j * scale + off
    u0 = center[0] + c * off - s * off
    v0 = center[1] - (s * off + c * off)
    return np.array([[-s * scale, c * scale, u0], [-c * scale, -s * scale, v0]], dtype=np.float64)


def chip_positions(center: tuple[float, float], yaw: float, size: int, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of every chip sample, two (S, S) float64 arrays indexed [i, j]."""
    m = chip_affine(center, yaw, size, scale)
    i, j = np.meshgrid(np.arange(size, dtype=np.float64), np.arange(size, dtype=np.float64), indexing="ij")
    return m[0, 0] * j + m[0, 1] * i + m[0, 2], m[1, 0] * j + m[1, 1] * i + m[1, 2]


def cv2_quantizes_positions() -> bool:
    """True when this OpenCV build rounds warp positions to 1/32 pixel (probed on a ramp)."""
    ramp = np.tile(np.arange(8, dtype=np.float32), (4, 1))
    m = np.array([[1.0, 0.0, 0.01], [0.0, 1.0, 0.0]])  # shift by 0.01 px < 1/64 px
    out = cv2.warpAffine(ramp, m, (4, 2), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    return bool(abs(float(out[1, 2]) - 2.01) > 1e-4)


def _channel_groups(channels: int) -> list[slice]:
    """Groups of at most 4 channels, never 2 (OpenCV 5 warps 2-channel images on a slower,
    position-quantised path)."""
    groups, k = [], 0
    while k < channels:
        n = min(_CV_MAX_CHANNELS, channels - k)
        n = 1 if n == 2 else n
        groups.append(slice(k, k + n))
        k += n
    return groups


def _warp(image: np.ndarray, m: np.ndarray, size: int) -> np.ndarray:
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    parts = []
    for group in _channel_groups(image.shape[2]):
        band = np.ascontiguousarray(image[:, :, group])
        out = cv2.warpAffine(band, m, (size, size), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        parts.append(out.reshape(size, size, band.shape[2]))
    return np.concatenate(parts, axis=2)


def extract_chips_cv2(
    image: np.ndarray, centers: np.ndarray, yaws: np.ndarray, size: int, scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Reference of ``_core.extract_chips``: (B, S, S, C) float32 chips and (B, S, S) validity."""
    h, w = image.shape[:2]
    chips = np.zeros((len(centers), size, size, image.shape[2]), dtype=np.float32)
    valid = np.zeros((len(centers), size, size), dtype=bool)
    for b, (center, yaw) in enumerate(zip(centers, yaws)):
        u, v = chip_positions((center[0], center[1]), float(yaw), size, scale)
        ok = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
        out = _warp(image, chip_affine((center[0], center[1]), float(yaw), size, scale), size).astype(np.float32)
        out[~ok] = 0.0
        chips[b], valid[b] = out, ok
    return chips, valid


def rotate_crop_cv2(image: np.ndarray, center: tuple[float, float], yaw: float, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Reference of ``_core.rotate_crop``."""
    chips, valid = extract_chips_cv2(image, np.array([center]), np.array([yaw]), size)
    return chips[0], valid[0]


def extract_cells_cv2(
    image: np.ndarray, center: tuple[float, float], crop_size: int, cell_size: int, stride: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference of ``_core.extract_cells``: (N, S_cell, S_cell, C) cells, (N, 2) centres (u, v)
    and validity. When the cells sit on the crop's pixel lattice (even leftover
    ``S_crop - (n - 1) stride - S_cell``) the whole yaw-0 crop is warped once and the cells are
    sliced out of it; otherwise each cell is warped on its own."""
    stride = cell_size if stride is None else stride
    n = (crop_size - cell_size) // stride + 1
    mid = (n - 1) / 2.0
    centers = np.array(
        [[center[0] + (a - mid) * stride, center[1] - (b - mid) * stride] for a in range(n) for b in range(n)],
        dtype=np.float64,
    )
    leftover = crop_size - (n - 1) * stride - cell_size
    if leftover % 2:
        cells, valid = extract_chips_cv2(image, centers, np.zeros(len(centers)), cell_size)
        return cells, centers, valid
    crop, crop_valid = rotate_crop_cv2(image, center, 0.0, crop_size)
    o = leftover // 2
    # crop[i, j]: i east, j north from the crop's south-west corner; cell (a, b) likewise.
    cells = np.stack([crop[o + a * stride : o + a * stride + cell_size, o + b * stride : o + b * stride + cell_size] for a in range(n) for b in range(n)])
    valid = np.stack([crop_valid[o + a * stride : o + a * stride + cell_size, o + b * stride : o + b * stride + cell_size] for a in range(n) for b in range(n)])
    return cells, centers, valid
