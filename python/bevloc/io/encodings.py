"""Image payloads of ``sensor_msgs/Image`` and ``sensor_msgs/CompressedImage``, both directions.

Colour decodes to RGB ``uint8`` (H, W, 3); depth decodes to ``float32`` metres (H, W) with NaN for
invalid pixels. Raw images honour ``step`` (row padding) and ``is_bigendian``. Compressed depth
follows image_transport's ``compressedDepth`` layout: a 12-byte header (int32 format, two float32
inverse-depth quantisation parameters) followed by a 16-bit PNG.
"""

from __future__ import annotations

import struct
from typing import Any

import cv2
import numpy as np

from ..errors import CorruptBagError, EncodingError

__all__ = [
    "COLOR_ENCODINGS",
    "DEPTH_ENCODINGS",
    "encode_image",
    "decode_color",
    "decode_depth",
    "encode_compressed_depth",
    "encode_disparity",
]

#: raw colour encodings -> (channels, order of the stored channels)
COLOR_ENCODINGS: dict[str, tuple[int, str]] = {
    "rgb8": (3, "rgb"),
    "bgr8": (3, "bgr"),
    "rgba8": (4, "rgba"),
    "bgra8": (4, "bgra"),
    "mono8": (1, "gray"),
    "8UC1": (1, "gray"),  # cv_bridge reads a plain 8-bit single channel as mono
    "8UC3": (3, "bgr"),  # cv_bridge's convention for an untyped 3-channel image
}
#: raw depth encodings -> (numpy kind, scale to metres)
DEPTH_ENCODINGS: dict[str, tuple[str, float]] = {
    "32FC1": ("f4", 1.0),
    "16UC1": ("u2", 1e-3),
    "mono16": ("u2", 1e-3),  # some drivers label millimetre depth mono16
}

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: image_transport compressedDepth defaults (depth_quantization, depth_max) for 32FC1
_DEPTH_QUANT_Z0 = 100.0
_DEPTH_MAX_M = 60.0


def encode_image(a: np.ndarray, encoding: str) -> tuple[bytes, int, int]:
    """Lay out ``a`` as a raw Image payload; returns ``(data, step, channels)`` (little-endian).

    Colour encodings take RGB ``uint8`` (H, W, 3); ``16UC1``/``32FC1`` take float32 metres (H, W).
    """
    h, w = a.shape[:2]
    if encoding in DEPTH_ENCODINGS:
        if encoding == "32FC1":
            return a.astype("<f4").tobytes(), 4 * w, 1
        with np.errstate(invalid="ignore"):
            mm = np.where(np.isfinite(a) & (a > 0), np.rint(a.astype(np.float64) * 1000.0), 0.0)
        return np.clip(mm, 0, 65535).astype("<u2").tobytes(), 2 * w, 1
    if encoding not in COLOR_ENCODINGS:
        raise EncodingError(f"encoding: cannot write {encoding!r}; expected one of {sorted(COLOR_ENCODINGS)}")
    ch, order = COLOR_ENCODINGS[encoding]
    if order == "gray":
        out = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY)
    else:
        idx = {"r": 0, "g": 1, "b": 2}
        planes = [a[..., idx[c]] if c != "a" else np.full((h, w), 255, np.uint8) for c in order]
        out = np.stack(planes, axis=-1)
    return np.ascontiguousarray(out).tobytes(), ch * w, ch


def _raw_rows(msg: Any, topic: str, bytes_per_pixel: int) -> np.ndarray:
    """(H, W * bpp) uint8 view of a raw Image, padding stripped; checks step and size."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    buf = np.frombuffer(memoryview(msg.data), dtype=np.uint8)
    row = w * bytes_per_pixel
    if h <= 0 or w <= 0:
        raise CorruptBagError(f"topic {topic}: image has size {w}x{h}")
    if step < row:
        raise CorruptBagError(f"topic {topic}: step {step} < width*bytes_per_pixel {row} ({msg.encoding})")
    if buf.size < step * (h - 1) + row:
        raise CorruptBagError(f"topic {topic}: image data has {buf.size} bytes, {msg.encoding} {w}x{h} step {step} needs {step * h}")
    if buf.size < step * h:  # the last row's padding may be omitted
        buf = np.concatenate([buf, np.zeros(step * h - buf.size, np.uint8)])
    return buf[: step * h].reshape(h, step)[:, :row]


def _is_compressed(msgtype: str) -> bool:
    return msgtype.endswith("CompressedImage")


def decode_color(msg: Any, msgtype: str, topic: str) -> np.ndarray:
    """RGB uint8 (H, W, 3) from an Image (rgb8/bgr8/rgba8/bgra8/mono8) or a jpeg/png CompressedImage."""
    if _is_compressed(msgtype):
        fmt = str(msg.format).lower()
        if "compresseddepth" in fmt or (fmt and not any(k in fmt for k in ("jpeg", "jpg", "png"))):
            raise EncodingError(f"topic {topic}: compressed colour format {msg.format!r} is not jpeg/png")
        img = cv2.imdecode(np.frombuffer(memoryview(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise CorruptBagError(f"topic {topic}: {msg.format or 'compressed'} image data does not decode")
        if img.dtype != np.uint8:
            raise EncodingError(f"topic {topic}: compressed colour image is {img.dtype}, expected 8-bit")
        if img.ndim == 2:
            return np.repeat(img[:, :, None], 3, axis=2)
        code = cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
        return cv2.cvtColor(img, code)
    enc = str(msg.encoding)
    if enc not in COLOR_ENCODINGS:
        raise EncodingError(
            f"topic {topic}: image encoding {enc!r} is not supported; expected one of {sorted(COLOR_ENCODINGS)}"
        )
    ch, order = COLOR_ENCODINGS[enc]
    px = _raw_rows(msg, topic, ch).reshape(int(msg.height), int(msg.width), ch)
    if order == "gray":
        return np.repeat(px, 3, axis=2)
    return np.ascontiguousarray(px[..., [order.index(c) for c in "rgb"]])


def _depth_from_compressed(msg: Any, topic: str) -> np.ndarray:
    fmt = str(msg.format)
    raw = bytes(memoryview(msg.data))
    if "compresseddepth" in fmt.lower():
        base = fmt.split(";")[0].strip()
        header, png = (b"", raw) if raw.startswith(_PNG_MAGIC) else (raw[:12], raw[12:])
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint16 or img.ndim != 2:
            raise CorruptBagError(f"topic {topic}: compressedDepth payload does not decode to a 16-bit PNG")
        if base == "16UC1":
            return _mm_to_m(img)
        if base == "32FC1":
            if len(header) != 12:
                raise CorruptBagError(f"topic {topic}: 32FC1 compressedDepth lacks its 12-byte header")
            _, qa, qb = struct.unpack("<iff", header)
            inv = img.astype(np.float32)
            with np.errstate(divide="ignore", invalid="ignore"):
                d = (np.float32(qa) / (inv - np.float32(qb))).astype(np.float32)
            d[img == 0] = np.nan
            return d
        raise EncodingError(f"topic {topic}: compressedDepth base encoding {base!r} is not 16UC1/32FC1")
    if "png" in fmt.lower():
        img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint16 or img.ndim != 2:
            raise EncodingError(f"topic {topic}: png depth must be single-channel 16-bit millimetres")
        return _mm_to_m(img)
    raise EncodingError(f"topic {topic}: compressed depth format {fmt!r} is not compressedDepth/png")


def _mm_to_m(mm: np.ndarray) -> np.ndarray:
    d = mm.astype(np.float32) * np.float32(1e-3)
    d[mm == 0] = np.nan
    return d


def decode_depth(msg: Any, msgtype: str, topic: str) -> np.ndarray:
    """float32 metres (H, W), NaN invalid, from 32FC1 / 16UC1 (mm) Images, compressedDepth, or a
    ``stereo_msgs/DisparityImage`` (depth = f * T / disparity, as the MultiSense driver publishes)."""
    if msgtype.endswith("DisparityImage"):
        return _depth_from_disparity(msg, topic)
    if _is_compressed(msgtype):
        return _depth_from_compressed(msg, topic)
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise EncodingError(
            f"topic {topic}: depth encoding {enc!r} is not supported; expected one of {sorted(DEPTH_ENCODINGS)}"
        )
    kind, scale = DEPTH_ENCODINGS[enc]
    endian = ">" if int(msg.is_bigendian) else "<"
    rows = _raw_rows(msg, topic, int(kind[1]))
    vals = np.ascontiguousarray(rows).view(endian + kind).reshape(int(msg.height), int(msg.width))
    if kind == "u2":
        return _mm_to_m(vals)
    d = vals.astype(np.float32)
    d[~np.isfinite(d) | (d <= 0)] = np.nan
    return d


def _depth_from_disparity(msg: Any, topic: str) -> np.ndarray:
    img = msg.image
    if str(img.encoding) != "32FC1":
        raise EncodingError(f"topic {topic}: disparity encoding {img.encoding!r} is not supported; expected '32FC1'")
    endian = ">" if int(img.is_bigendian) else "<"
    disp = np.ascontiguousarray(_raw_rows(img, topic, 4)).view(endian + "f4").reshape(int(img.height), int(img.width))
    baseline = float(msg.T if hasattr(msg, "T") else msg.t)
    f = float(msg.f)
    if not (np.isfinite(f) and np.isfinite(baseline) and f > 0 and baseline > 0):
        raise CorruptBagError(f"topic {topic}: disparity image has focal length {f} and baseline {baseline}; expected > 0")
    lo = max(float(msg.min_disparity), 0.0)
    ok = np.isfinite(disp) & (disp > lo)
    if float(msg.max_disparity) > lo:
        ok &= disp <= float(msg.max_disparity)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(ok, np.float32(f * baseline) / disp, np.nan)
    return depth.astype(np.float32)


def encode_disparity(depth_m: np.ndarray, f: float, baseline: float) -> np.ndarray:
    """float32 disparity (px) of float32 metres: ``f * baseline / depth``; invalid depth -> -1."""
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.float32(f * baseline) / depth_m.astype(np.float32)
    d[~(np.isfinite(depth_m) & (depth_m > 0))] = -1.0
    return d.astype(np.float32)


def encode_compressed_depth(depth_m: np.ndarray, encoding: str, ros2: bool) -> tuple[str, np.ndarray]:
    """image_transport ``compressedDepth`` (format string, payload) of float32 metres."""
    fmt = f"{encoding}; compressedDepth" + (" png" if ros2 else "")
    if encoding == "16UC1":
        data, _, _ = encode_image(depth_m, "16UC1")
        img = np.frombuffer(data, "<u2").reshape(depth_m.shape)
        header = struct.pack("<iff", 0, 0.0, 0.0)
    else:
        qa = _DEPTH_QUANT_Z0 * (_DEPTH_QUANT_Z0 + 1.0)
        qb = 1.0 - qa / _DEPTH_MAX_M
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = qa / depth_m.astype(np.float64) + qb
        ok = np.isfinite(depth_m) & (depth_m > 0) & (depth_m <= _DEPTH_MAX_M)
        img = np.where(ok, np.clip(np.rint(inv), 1, 65535), 0).astype(np.uint16)
        header = struct.pack("<iff", 0, qa, qb)
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise EncodingError(f"depth: OpenCV failed to encode a {encoding} compressedDepth PNG")
    return fmt, np.frombuffer(header + png.tobytes(), np.uint8)
