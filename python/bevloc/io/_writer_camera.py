"""The camera messages of ``BagWriter`` (``bevloc.io.writer``): camera info, colour images
(compressed or raw), depth (raw or ``compressedDepth``) and disparity."""

from __future__ import annotations

from typing import Any, Literal, Sequence

import cv2
import numpy as np

from ..errors import BagError, ConfigError, DtypeError, InvalidValueError, ShapeError
from ._bagfile import BagFile, check_matrix
from .encodings import encode_compressed_depth, encode_disparity, encode_image

__all__ = ["CameraMessages"]


class CameraMessages(BagFile):
    """``BagFile`` plus the ``write_*`` methods of camera topics."""

    def write_camera_info(
        self,
        topic: str,
        stamp: float,
        K: np.ndarray,
        width: int,
        height: int,
        frame_id: str,
        D: Sequence[float] | np.ndarray | None = None,
        P: np.ndarray | None = None,
    ) -> None:
        """``sensor_msgs/CameraInfo``: K (3, 3), optional D (plumb_bob, 5 or 8), P (3, 4); R = I."""
        K = check_matrix(K, (3, 3), "K")
        Dv = np.zeros(5) if D is None else np.asarray(D, dtype=np.float64).ravel()
        if not np.all(np.isfinite(Dv)):
            raise InvalidValueError("D: contains NaN/inf")
        Pm = np.hstack([K, np.zeros((3, 1))]) if P is None else check_matrix(P, (3, 4), "P")
        if int(width) <= 0 or int(height) <= 0:
            raise InvalidValueError(f"width/height: expected positive, got {width}x{height}")
        model = "rational_polynomial" if Dv.size == 8 else "plumb_bob"
        fields = {"D": Dv, "K": K.ravel(), "R": np.eye(3).ravel(), "P": Pm.ravel()}
        if self.ros2:
            fields = {k.lower(): v for k, v in fields.items()}
        Roi = self._T["sensor_msgs/msg/RegionOfInterest"]
        msg = self._T["sensor_msgs/msg/CameraInfo"](
            header=self._header(topic, stamp, frame_id),
            height=int(height),
            width=int(width),
            distortion_model=model,
            binning_x=0,
            binning_y=0,
            roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
            **fields,
        )
        self.write_message(topic, "sensor_msgs/msg/CameraInfo", msg, stamp)

    def write_image(
        self,
        topic: str,
        stamp: float,
        rgb: np.ndarray,
        frame_id: str,
        compressed: bool | None = None,
        *,
        encoding: str = "rgb8",
        format: Literal["jpeg", "png"] = "jpeg",
    ) -> None:
        """Colour image from ``rgb`` (H, W, 3) uint8 in RGB order.

        Compressed (``compressed=True``, or ``None`` with ``compress_images``): a
        ``CompressedImage`` in ``format`` (JPEG or lossless PNG). Otherwise a ``sensor_msgs/Image``
        in ``encoding``: rgb8, bgr8, rgba8 (alpha 255), bgra8 or mono8 (ITU-R 601 luma).
        """
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8:
            raise DtypeError(f"rgb: expected uint8, got {rgb.dtype}")
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] == 0 or rgb.shape[1] == 0:
            raise ShapeError(f"rgb: expected shape (H, W, 3), got {rgb.shape}")
        use_compressed = self.compress_images if compressed is None else bool(compressed)
        header = self._header(topic, stamp, frame_id)
        if use_compressed:
            if format not in ("jpeg", "png"):
                raise ConfigError(f"format: expected 'jpeg' or 'png', got {format!r}")
            ext = ".jpg" if format == "jpeg" else ".png"
            params = [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality] if format == "jpeg" else []
            ok, buf = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
            if not ok:
                raise BagError(f"topic {topic}: OpenCV failed to encode a {format} image")
            msg = self._T["sensor_msgs/msg/CompressedImage"](
                header=header, format=f"rgb8; {format} compressed bgr8", data=buf.ravel()
            )
            self.write_message(topic, "sensor_msgs/msg/CompressedImage", msg, stamp)
            return
        data, step, channels = encode_image(rgb, encoding)
        self.write_image_raw(topic, stamp, data, rgb.shape[0], rgb.shape[1], encoding, step, frame_id, header=header)

    def write_image_raw(
        self,
        topic: str,
        stamp: float,
        data: bytes | np.ndarray,
        height: int,
        width: int,
        encoding: str,
        step: int,
        frame_id: str,
        is_bigendian: bool = False,
        header: Any = None,
        record_time: float | None = None,
    ) -> None:
        """A ``sensor_msgs/Image`` from already-laid-out bytes (any encoding, padding, endianness)."""
        buf = np.frombuffer(bytes(data) if not isinstance(data, np.ndarray) else data.tobytes(), dtype=np.uint8)
        if buf.size < int(step) * int(height):
            raise ShapeError(f"data: expected at least step*height = {int(step) * int(height)} bytes, got {buf.size}")
        msg = self._T["sensor_msgs/msg/Image"](
            header=header if header is not None else self._header(topic, stamp, frame_id),
            height=int(height),
            width=int(width),
            encoding=str(encoding),
            is_bigendian=1 if is_bigendian else 0,
            step=int(step),
            data=buf,
        )
        self.write_message(topic, "sensor_msgs/msg/Image", msg, stamp, record_time=record_time)

    def write_depth(
        self,
        topic: str,
        stamp: float,
        depth_m: np.ndarray,
        frame_id: str,
        encoding: Literal["16UC1", "32FC1"] = "16UC1",
        compressed: bool = False,
    ) -> None:
        """Depth image from ``depth_m`` (H, W) float32 metres, NaN = invalid.

        ``16UC1``: millimetres, rounded, NaN and non-positive -> 0, clipped to 65535.
        ``32FC1``: metres, NaN kept. ``compressed=True`` writes image_transport's
        ``compressedDepth`` PNG (lossless for 16UC1; inverse-depth quantised for 32FC1).
        """
        d = np.asarray(depth_m)
        if d.dtype != np.float32:
            raise DtypeError(f"depth_m: expected float32, got {d.dtype}")
        if d.ndim != 2 or d.size == 0:
            raise ShapeError(f"depth_m: expected shape (H, W), got {d.shape}")
        if encoding not in ("16UC1", "32FC1"):
            raise ConfigError(f"encoding: expected '16UC1' or '32FC1', got {encoding!r}")
        header = self._header(topic, stamp, frame_id)
        if compressed:
            fmt, data = encode_compressed_depth(d, encoding, ros2=self.ros2)
            msg = self._T["sensor_msgs/msg/CompressedImage"](header=header, format=fmt, data=data)
            self.write_message(topic, "sensor_msgs/msg/CompressedImage", msg, stamp)
            return
        data, step, _ = encode_image(d, encoding)
        self.write_image_raw(topic, stamp, data, d.shape[0], d.shape[1], encoding, step, frame_id, header=header)

    def write_disparity(
        self,
        topic: str,
        stamp: float,
        depth_m: np.ndarray,
        frame_id: str,
        f: float,
        baseline: float,
    ) -> None:
        """``stereo_msgs/DisparityImage`` (32FC1 disparity px = f * baseline / depth; -1 invalid)
        of ``depth_m`` (H, W) float32 metres, ``f`` the focal length (px), ``baseline`` (m)."""
        d = np.asarray(depth_m)
        if d.dtype != np.float32:
            raise DtypeError(f"depth_m: expected float32, got {d.dtype}")
        if d.ndim != 2 or d.size == 0:
            raise ShapeError(f"depth_m: expected shape (H, W), got {d.shape}")
        if not (np.isfinite(f) and np.isfinite(baseline) and f > 0 and baseline > 0):
            raise InvalidValueError(f"f/baseline: expected positive, got {f}, {baseline}")
        disp = encode_disparity(d, float(f), float(baseline))
        h, w = d.shape
        T_ = self._T
        header = self._header(topic, stamp, frame_id)
        image = T_["sensor_msgs/msg/Image"](
            header=header, height=h, width=w, encoding="32FC1", is_bigendian=0, step=4 * w,
            data=np.frombuffer(disp.astype("<f4").tobytes(), np.uint8),
        )
        valid = disp[disp > 0]
        roi = T_["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=h, width=w, do_rectify=False)
        fields = {"t" if self.ros2 else "T": float(baseline)}
        msg = T_["stereo_msgs/msg/DisparityImage"](
            header=header, image=image, f=float(f), valid_window=roi,
            min_disparity=0.0, max_disparity=float(valid.max()) if valid.size else 0.0, delta_d=0.0, **fields,
        )
        self.write_message(topic, "stereo_msgs/msg/DisparityImage", msg, stamp)
