"""``bevloc localize --rerun RUN.rrd``: a rerun recording of a localization run, to look at.

``open_recorder(path, ...)`` gives a ``Recorder`` that ``localize_bag`` calls once per frame
(``recorder.frame(frame, result, localizer)``) and closes at the end; with no path it gives a
``NullRecorder`` whose calls do nothing, and rerun is never imported.

Timelines: ``stamp`` (the bag's image stamps: a timestamp when they are Unix times, else a duration
in seconds) and ``frame`` (the 0-based index of the frame in the run). Entities:

* ``camera/rgb`` (JPEG) and ``camera/depth`` (every other pixel, uint16 millimetres, ``meter`` =
  1000, 0 = no depth), every frame;
* ``bev``: what was matched, at every registration with a new correlation volume: the coloured local
  BEV (classical mode) or the first three principal components of the ground BEV features of the
  window (learned mode; the projection is fitted at the first registration and kept, so colours
  mean the same throughout), forward up;
* ``aerial``: the north-up aerial crop (JPEG) around the estimate at every registration, with the
  registration's mean (``aerial/registration``) and 1/2/3-sigma covariance ellipses (``aerial/covariance``), its
  best-scoring cell (``aerial/peak``) and the estimate (``aerial/estimate``), in crop pixels;
* ``volume``: the correlation volume of that registration as a colour-mapped image (viridis,
  min..max of the finite scores; black = not scanned): classical, the best NCC over yaw at each
  offset, north up (east right); learned, the fine scores of the best window at its yaw (the
  position volume), forward up;
* ``map``: a 3-D view looked at from above, in *map coordinates relative to the map's lower-left
  corner* (x = easting - E0, y = northing - N0, metres; E0, N0 and the CRS are in the static text
  ``map/origin`` and the recording's properties; rerun draws in float32, which would lose the
  decimetres of UTM coordinates): the aerial map (static, textured quad), the online estimate
  (``map/estimate``: a segment per frame, the pose arrow and its 2-sigma ellipse), the odometry
  anchored at the first estimate (``map/odometry``), the GPS fixes (``map/gps``), the ground truth
  (``map/ground_truth``, static, with ``--gt``) and the registrations (``map/registrations``; green
  accepted, magenta refused);
* ``plots/...``: registration score, sigma (largest std-dev) and accepted (1/0) per registration;
  the estimate's largest position std-dev per frame and, with ``--gt``, its error; ``log`` the
  registration outcome (``ok`` or the reason it was refused) as text.

The file is written to a temporary name next to ``path`` and renamed when the run ends, however it
ends: Ctrl-C leaves a complete recording of the frames processed. A killed process (SIGKILL, power
loss) leaves ``RUN.partial.rrd``: rerun flushes its buffers every 200 ms, so it holds the frames up to
then but no footer: ``rerun rrd verify`` refuses it, ``rerun.chunk.RrdReader(path).stream()`` reads it
(with a warning; ``.store()`` needs the footer), and ``rerun rrd optimize RUN.partial.rrd -o RUN.rrd``
writes a complete file (measured: 64 frames of a run killed with SIGKILL, verified after). The default blueprint (the
layout) is sent with the recording at the first estimate, so that the map view starts over it.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .recording_images import BevPca, bev_image, ellipse, volume_image

__all__ = ["open_recorder", "NullRecorder", "Recorder", "blueprint"]

#: the largest side of the map texture (GPU texture limits; a larger map is downsampled)
MAX_TEXTURE_PX = 4096
#: half-width of the aerial crop around the estimate, m
CROP_HALF_M = 40.0
#: the depth image is recorded every this many pixels (raw uint16 mm: a full 512 x 384 frame is
#: 390 kB, and PNG-compressing it would cost about 15 ms a frame)
DEPTH_STRIDE = 2
#: JPEG quality of the camera image and the aerial crop
JPEG_QUALITY = 85
#: height of the map view's eye over the estimate it follows, m
EYE_HEIGHT_M = 120.0
#: a stamp above this is a Unix time (the ``stamp`` timeline is then a timestamp)
UNIX_STAMP_MIN = 1e8
#: the entity paths that get one row per registration with a new volume, and per frame
REGISTRATION_ENTITIES = ("bev", "aerial", "aerial/covariance", "aerial/registration", "aerial/estimate", "volume")
FRAME_ENTITIES = ("camera/rgb", "camera/depth", "map/estimate", "map/estimate/pose", "map/estimate/covariance",
                  "map/odometry", "plots/estimate_sigma_m")


class NullRecorder:
    """What ``localize_bag`` calls without ``--rerun``: nothing."""

    path = None

    def frame(self, frame, result, localizer) -> None:  # noqa: D102 - does nothing
        pass

    def close(self) -> None:  # noqa: D102 - does nothing
        pass


def open_recorder(path: str | Path | None, aerial_map, mode: str, gt: "str | Path | np.ndarray | None" = None,
                  bag: str | Path | None = None) -> NullRecorder | Recorder:
    """A ``Recorder`` writing ``path`` (a ``.rrd`` file), or a ``NullRecorder`` when ``path`` is None."""
    if path is None:
        return NullRecorder()
    return Recorder(path, aerial_map, mode, gt=gt, bag=bag)


def _import_rerun():
    from ..errors import ConfigError

    try:
        import rerun as rr
        import rerun.blueprint  # noqa: F401 - the layout
    except ImportError as e:
        raise ConfigError(f"--rerun needs the rerun SDK, which is not installed ({e}): pip install 'bevloc[viz]' "
                          "(or pip install 'rerun-sdk>=0.46,<0.47')") from e
    return rr


def blueprint(mode: str, with_gt: bool, start: np.ndarray | None = None):
    """The default layout: camera and depth, the map from above (following the estimate from
    ``EYE_HEIGHT_M`` over ``start``, map coordinates of the first estimate), what the
    registration matched, and the plots with the outcome log."""
    import rerun as rr
    import rerun.blueprint as rrb

    trail = rr.VisibleTimeRange("stamp", start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.cursor_relative())
    trails = {p: [trail] for p in ("/map/estimate", "/map/odometry", "/map/gps", "/map/registrations")}
    bev_name, vol_name = {
        "classical": ("colour BEV (forward up)", "max NCC over yaw (north up)"),
        "learned": ("BEV features, PCA (forward up)", "fine scores at the window yaw (forward up)"),
        "dense": ("colour BEV (forward up)", "max dot score over yaw (north up)"),
    }.get(mode, ("the shown registration's BEV: colour or feature PCA (forward up)",
                 "its volume: max NCC or dot score over yaw (north up), or fine scores (forward up)"))
    eye = None
    if start is not None:
        x, y = float(start[0]), float(start[1])
        eye = rrb.archetypes.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[x, y - 1.0, EYE_HEIGHT_M], look_target=[x, y, 0.0],
                                           eye_up=[0.0, 0.0, 1.0], tracking_entity="/map/estimate/pose")
    plots = [rrb.TimeSeriesView(origin="/plots", contents=["/plots/score"], name="registration score"),
             rrb.TimeSeriesView(origin="/plots", contents=["/plots/sigma_m", "/plots/estimate_sigma_m"], name="sigma (m)"),
             rrb.TimeSeriesView(origin="/plots", contents=["/plots/accepted"], name="accepted")]
    if with_gt:
        plots.append(rrb.TimeSeriesView(origin="/plots", contents=["/plots/error_m"], name="error vs ground truth (m)"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial2DView(origin="/camera/rgb", name="camera"),
                         rrb.Spatial2DView(origin="/camera/depth", name="depth")),
            rrb.Spatial3DView(origin="/map", name="map (x east, y north, m from map/origin)", overrides=trails,
                              line_grid=rrb.archetypes.LineGrid3D(visible=False), eye_controls=eye),
            rrb.Vertical(rrb.Spatial2DView(origin="/bev", name=bev_name),
                         rrb.Spatial2DView(origin="/aerial", name="aerial, registration, 1-3 sigma (north up)"),
                         rrb.Spatial2DView(origin="/volume", name=vol_name)),
            rrb.Vertical(*plots, rrb.TextLogView(origin="/log", name="registrations")),
            column_shares=[1.0, 2.0, 1.0, 1.2],
        ),
        rrb.TimePanel(timeline="stamp"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


class Recorder:
    """Writes one localization run to a ``.rrd`` file (see the module doc)."""

    def __init__(self, path: str | Path, aerial_map, mode: str, gt: "str | Path | np.ndarray | None" = None, bag: str | Path | None = None) -> None:
        rr = _import_rerun()
        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f"{self.path.stem}.partial{self.path.suffix or '.rrd'}")
        self.map = aerial_map
        self.mode = mode
        self.rec = rr.RecordingStream("bevloc", recording_id=f"localize-{os.getpid()}-{id(self):x}")
        self.gt = None
        if isinstance(gt, (str, Path)):
            from ..trajectory import read_tum

            self.gt = read_tum(gt)
        elif gt is not None:  # (N, 4) [stamp, x, y, yaw] rows already in the map's working frame
            self.gt = np.asarray(gt, dtype=np.float64)
        self.rec.save(self.tmp)  # the layout follows at the first estimate (the map view looks at it), else at close
        self._blueprint_sent = False
        h, w = aerial_map.height, aerial_map.width
        res = aerial_map.resolution
        self.origin = np.array([aerial_map.top_left[0], aerial_map.top_left[1] - h * res])  # lower-left corner
        self._timeline: str | None = None
        self._prev: dict[str, np.ndarray] = {}
        self._first: tuple[np.ndarray, np.ndarray] | None = None
        self._pca = BevPca()  # learned mode: the projection of the BEV features, fitted once
        self._n_reg = 0
        self.closed = False
        self._static(bag)

    # -- static ---------------------------------------------------------------------------------
    def _static(self, bag) -> None:
        rr, rec, m = self.rr, self.rec, self.map
        crs = m.crs.to_string() if m.crs is not None else "local metric frame (no CRS)"
        text = (f"Map coordinates relative to the map's lower-left corner: x = easting - {self.origin[0]:.3f}, "
                f"y = northing - {self.origin[1]:.3f} (metres, {crs}).")
        rec.send_property("bevloc", rr.AnyValues(mode=self.mode, bag=str(bag or ""), map_crs=crs, origin_easting=float(self.origin[0]),
                                                 origin_northing=float(self.origin[1])))
        rec.log("map", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("map/origin", rr.TextDocument(text), static=True)
        img = np.asarray(m.image)
        if img.dtype != np.uint8:
            img = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        img = img[..., :3] if img.shape[2] >= 3 else np.repeat(img[..., :1], 3, axis=2)
        scale = MAX_TEXTURE_PX / max(img.shape[:2])
        if scale < 1.0:
            import cv2

            img = cv2.resize(img, (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale))), interpolation=cv2.INTER_AREA)
        wm, hm = m.width * m.resolution, m.height * m.resolution
        rec.log("map/aerial", rr.Mesh3D(
            vertex_positions=[[0.0, hm, -0.05], [wm, hm, -0.05], [wm, 0.0, -0.05], [0.0, 0.0, -0.05]],
            triangle_indices=[[0, 1, 2], [0, 2, 3]], vertex_texcoords=[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
            albedo_texture=np.ascontiguousarray(img)), static=True)
        if self.gt is not None and len(self.gt):
            rec.log("map/ground_truth", rr.LineStrips3D([self._xyz(self.gt[:, 1:3])], colors=[[255, 255, 255]], radii=[0.25]), static=True)
        for name, colour in (("score", [230, 160, 30]), ("sigma_m", [230, 60, 60]), ("estimate_sigma_m", [60, 120, 230]),
                             ("accepted", [60, 200, 90]), ("error_m", [200, 200, 200])):
            rec.log(f"plots/{name}", rr.SeriesLines(colors=[colour], names=[name.replace("_", " ")]), static=True)
        rec.log("plots/accepted", rr.SeriesPoints(colors=[[60, 200, 90]], markers=["circle"], marker_sizes=[3.0]), static=True)

    def _xyz(self, xy: np.ndarray, z: float = 0.0) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2) - self.origin
        return np.column_stack([xy, np.full(len(xy), z)]).astype(np.float32)

    # -- per frame ------------------------------------------------------------------------------
    def _set_time(self, frame) -> None:
        if self._timeline is None:
            self._timeline = "timestamp" if frame.stamp > UNIX_STAMP_MIN else "duration"
        self.rec.set_time("stamp", **{self._timeline: float(frame.stamp)})
        self.rec.set_time("frame", sequence=int(frame.index))

    def _segment(self, name: str, xy: np.ndarray, colour, radius: float, z: float) -> None:
        prev = self._prev.get(name)
        self._prev[name] = xy
        pts = self._xyz(np.stack([xy if prev is None else prev, xy]), z)
        self.rec.log(name, self.rr.LineStrips3D([pts], colors=[colour], radii=[radius]))

    def frame(self, frame, result, localizer) -> None:
        """Log one frame: its images, the estimate, odometry and GPS, and the registration if any."""
        import cv2

        from ..trajectory import odom_in_world

        rr, rec = self.rr, self.rec
        self._set_time(frame)
        ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(np.ascontiguousarray(frame.rgb), cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        rec.log("camera/rgb", rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg"))
        d = DEPTH_STRIDE
        depth = np.nan_to_num(np.asarray(frame.depth[d // 2 :: d, d // 2 :: d], dtype=np.float32) * 1000.0, nan=0.0, posinf=0.0, neginf=0.0)
        rec.log("camera/depth", rr.DepthImage(np.clip(depth, 0, 65535).astype(np.uint16), meter=1000.0, colormap="turbo"))
        if frame.gps is not None and frame.gps.status >= 0:
            try:
                g = self.map.latlon_to_world(frame.gps.latitude, frame.gps.longitude).reshape(-1)[:2]
            except Exception:  # noqa: BLE001 - a fix that does not project is not drawn (as in localize_bag)
                g = None
            if g is not None:
                rec.log("map/gps", rr.Points3D(self._xyz(g, 0.1), colors=[[255, 255, 255]], radii=[0.6]))
        e = result.estimate
        if e is None:
            return
        xy = np.array([e.x, e.y])
        odom = np.asarray(result.odom, dtype=np.float64)
        if self._first is None:
            self._first = (np.array([e.x, e.y, e.yaw]), odom)
            self._send_blueprint(self._xyz(xy)[0])
        o = odom_in_world(odom[None], *self._first)[0]
        self._segment("map/odometry", o[:2], [255, 165, 0], 0.3, 0.2)
        self._segment("map/estimate", xy, [230, 30, 30], 0.35, 0.3)
        rec.log("map/estimate/pose", rr.Arrows3D(origins=self._xyz(xy, 0.4), vectors=[[6.0 * math.cos(e.yaw), 6.0 * math.sin(e.yaw), 0.0]],
                                                 colors=[[230, 30, 30]], radii=[0.4]))
        cov = np.asarray(e.covariance, dtype=np.float64)[:2, :2]
        rec.log("map/estimate/covariance", rr.LineStrips3D([self._xyz(ellipse(xy, cov, 2.0), 0.4)], colors=[[230, 30, 30]], radii=[0.15]))
        rec.log("plots/estimate_sigma_m", rr.Scalars(math.sqrt(max(float(np.linalg.eigvalsh(cov).max()), 0.0))))
        if self.gt is not None and len(self.gt) > 1 and self.gt[0, 0] <= e.stamp <= self.gt[-1, 0]:
            gx = np.interp(e.stamp, self.gt[:, 0], self.gt[:, 1])
            gy = np.interp(e.stamp, self.gt[:, 0], self.gt[:, 2])
            rec.log("plots/error_m", rr.Scalars(float(math.hypot(e.x - gx, e.y - gy))))
        if result.registration is not None:
            self._registration(result.registration, result.registration_status, e, localizer)

    def _registration(self, reg, status: str | None, e, loc) -> None:
        rr, rec = self.rr, self.rec
        self._n_reg += 1
        accepted = status is not None and status.startswith("ok")
        status = status or reg.reason
        sigma = reg.extras.get("sigma_max")
        if sigma is None and np.all(np.isfinite(reg.covariance)):
            sigma = math.sqrt(max(float(np.linalg.eigvalsh(np.asarray(reg.covariance)).max()), 0.0))
        rec.log("log", rr.TextLog(f"registration {self._n_reg}: {status} (score {reg.score:.3f}, sigma "
                                  f"{'n/a' if sigma is None else f'{sigma:.2f} m'})",
                                  level=rr.TextLogLevel.INFO if accepted else rr.TextLogLevel.WARN))
        rec.log("plots/accepted", rr.Scalars(1.0 if accepted else 0.0))
        if math.isfinite(reg.score):
            rec.log("plots/score", rr.Scalars(float(reg.score)))
        if sigma is not None and math.isfinite(sigma):
            rec.log("plots/sigma_m", rr.Scalars(float(sigma)))
        colour = [40, 220, 90] if accepted else [230, 60, 230]  # green / magenta
        rxy = np.array([reg.x, reg.y])
        rec.log("map/registrations", rr.Points3D(self._xyz(rxy, 0.5), colors=[colour], radii=[0.8]))
        scan = reg.diagnostics.scan
        if scan is None:
            return  # refused before any scan (coverage, off the map): nothing new was matched
        self.rec.log("bev", rr.Image(bev_image(scan, loc.window, self._pca)))
        self.rec.log("volume", rr.Image(volume_image(scan)))
        self._log_aerial(reg, e, colour)

    def _log_aerial(self, reg, e, colour) -> None:
        """The north-up aerial crop around the estimate, the registration and the estimate on it."""
        rr, rec, m = self.rr, self.rec, self.map
        res = m.resolution
        s = int(math.ceil(2.0 * CROP_HALF_M / res))
        u0 = int(math.floor((e.x - CROP_HALF_M - m.top_left[0]) / res))
        v0 = int(math.floor((m.top_left[1] - (e.y + CROP_HALF_M)) / res))
        crop = np.zeros((s, s, 3), dtype=np.uint8)
        src = np.asarray(m.image)
        a0, a1 = max(v0, 0), min(v0 + s, m.height)
        b0, b1 = max(u0, 0), min(u0 + s, m.width)
        if a1 > a0 and b1 > b0:
            part = src[a0:a1, b0:b1]
            if part.dtype != np.uint8:
                part = (np.clip(part, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
            crop[a0 - v0 : a1 - v0, b0 - u0 : b1 - u0] = part[..., :3] if part.shape[2] >= 3 else part[..., :1]
        left, top = m.top_left[0] + u0 * res, m.top_left[1] - v0 * res

        def px(xy: np.ndarray) -> np.ndarray:  # world (N, 2) -> crop pixels (corner of pixel (0, 0) at 0)
            xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
            return np.column_stack([(xy[:, 0] - left) / res, (top - xy[:, 1]) / res]).astype(np.float32)

        import cv2

        _, jpg = cv2.imencode(".jpg", cv2.cvtColor(crop, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        rec.log("aerial", rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg"))
        rxy = np.array([reg.x, reg.y])
        cov = np.asarray(reg.covariance, dtype=np.float64)
        strips = [px(ellipse(rxy, cov, k)) for k in (1.0, 2.0, 3.0)] if np.all(np.isfinite(cov)) and cov.max() < 1e5 else []
        rec.log("aerial/covariance", rr.LineStrips2D(strips, colors=[colour], radii=[0.6]))
        rec.log("aerial/registration", rr.Points2D(px(rxy), colors=[colour], radii=[2.5]))
        peak = reg.extras.get("peak_xyyaw") or reg.extras.get("peak_xy")
        if peak is not None:
            rec.log("aerial/peak", rr.Points2D(px(np.asarray(peak[:2])), colors=[[255, 255, 0]], radii=[2.0]))
        rec.log("aerial/estimate", rr.Points2D(px(np.array([e.x, e.y])), colors=[[230, 30, 30]], radii=[2.0]))

    def _send_blueprint(self, start: np.ndarray | None) -> None:
        if not self._blueprint_sent:
            self._blueprint_sent = True
            self.rec.send_blueprint(blueprint(self.mode, self.gt is not None, start), make_active=True, make_default=True)

    # -- end ------------------------------------------------------------------------------------
    def close(self) -> None:
        """Send the layout if no estimate did, flush, write the footer and move the file to its name
        (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self._send_blueprint(None)
        self.rec.flush()
        self.rec.disconnect()
        os.replace(self.tmp, self.path)
