"""Which bag topics hold the camera, depth, odometry, GPS, IMU and static transforms.

Defaults are TartanDrive 2.0's (Yamaha Viking ATV with a Carnegie Robotics MultiSense S21):
``/multisense/left/image_rect_color`` and ``.../camera_info`` are the topics of the dataset's own
camera-intrinsics dump (castacks/tartan_drive_2.0, ``assets/multisense_intrinsics.txt``, frame
``multisense/left_camera_optical_frame``) and of its extraction config (ut-amrl/tartan_drive_2.0,
``config/extract.yaml``, which also names ``/odometry/filtered_odom``); ``/multisense/depth`` is the
MultiSense ROS driver's depth image; ``/multisense/imu/imu_data`` and ``/tf_static`` appear in the
TartanDrive ``rosbag info`` listings. The NovAtel GPS topic name is not documented publicly, so
``/gps/fix`` is a guess that auto-detection backs up: when a configured topic is absent and the
bag holds exactly one topic of the expected message type, that topic is used (and logged).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields, replace
from typing import Mapping

from ..errors import TopicNotFoundError

__all__ = ["TopicConfig", "ResolvedTopics", "resolve_topics", "IMAGE_TYPES", "format_topic_table"]

log = logging.getLogger(__name__)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
DISPARITY_TYPE = "stereo_msgs/msg/DisparityImage"

#: role -> message types accepted for it
_ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "image": IMAGE_TYPES,
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "depth": IMAGE_TYPES + (DISPARITY_TYPE,),
    "odometry": ("nav_msgs/msg/Odometry",),
    "gps": ("sensor_msgs/msg/NavSatFix",),
    "imu": ("sensor_msgs/msg/Imu",),
    "tf_static": ("tf2_msgs/msg/TFMessage",),
}


@dataclass(frozen=True)
class TopicConfig:
    """Topic names (None disables a stream) and frame ids; TartanDrive 2.0 defaults."""

    image: str = "/multisense/left/image_rect_color"  #: colour image (Image or CompressedImage)
    camera_info: str | None = "/multisense/left/image_rect_color/camera_info"  #: its CameraInfo
    depth: str | None = "/multisense/depth"  #: depth registered to the colour image (or a DisparityImage)
    odometry: str | None = "/odometry/filtered_odom"  #: nav_msgs/Odometry of the base
    gps: str | None = "/gps/fix"  #: sensor_msgs/NavSatFix
    imu: str | None = "/multisense/imu/imu_data"  #: sensor_msgs/Imu (read on request only)
    tf_static: str | None = "/tf_static"  #: tf2_msgs/TFMessage with the camera extrinsics
    base_frame: str = "base_link"  #: robot body frame that T_base_cam maps into
    auto_detect: bool = True  #: fall back to the only topic of the right type when one is absent
    required: tuple[str, ...] = ("image", "camera_info", "depth")  #: roles that must resolve

    def with_overrides(self, **kwargs: str | None) -> "TopicConfig":
        """A copy with some names replaced (``None`` values in kwargs are ignored)."""
        return replace(self, **{k: v for k, v in kwargs.items() if v is not None})


@dataclass(frozen=True)
class ResolvedTopics:
    """The topic actually used for each role (None when absent and not required)."""

    image: str
    camera_info: str | None
    depth: str | None
    odometry: str | None
    gps: str | None
    imu: str | None
    tf_static: str | None
    types: Mapping[str, str]  #: topic -> message type, for every topic in the bag
    auto: tuple[str, ...] = ()  #: roles whose topic was auto-detected

    def msgtype(self, role: str) -> str | None:
        topic = getattr(self, role)
        return None if topic is None else self.types[topic]


def format_topic_table(types: Mapping[str, str], counts: Mapping[str, int] | None = None) -> str:
    """One line per topic: ``name  type  [count]``, sorted by name."""
    if not types:
        return "  (the bag has no topics)"
    width = max(len(t) for t in types)
    twidth = max(len(ty) for ty in types.values())
    lines = []
    for t in sorted(types):
        n = f"  {counts[t]:>7} msgs" if counts is not None and t in counts else ""
        lines.append(f"  {t:<{width}}  {types[t]:<{twidth}}{n}".rstrip())
    return "\n".join(lines)


def resolve_topics(
    types: Mapping[str, str], config: TopicConfig, bag: str = "bag", roles: tuple[str, ...] | None = None
) -> ResolvedTopics:
    """Map each role of ``config`` to a topic of the bag (``types``: topic -> message type).

    ``roles`` limits the resolution to some roles (the others resolve to None).

    Raises ``TopicNotFoundError`` (listing every topic with its type) when a required role has no
    topic, or a configured topic has a message type that does not fit its role.
    """
    chosen: dict[str, str | None] = {}
    auto: list[str] = []
    for f in fields(TopicConfig):
        role = f.name
        if role not in _ROLE_TYPES:
            continue
        if roles is not None and role not in roles:
            chosen[role] = None
            continue
        want = getattr(config, role)
        accepted = _ROLE_TYPES[role]
        if want is not None and want in types:
            if types[want] not in accepted:
                raise TopicNotFoundError(
                    f"{bag}: topic {want} ({role}) has type {types[want]}, expected {' or '.join(accepted)}; "
                    f"topics in the bag:\n{format_topic_table(types)}"
                )
            chosen[role] = want
            continue
        pick = None
        if role == "camera_info" and chosen.get("image") and config.auto_detect:
            pick = _sibling_info(str(chosen["image"]), types)
        cands: list[str] = []
        if pick is None and config.auto_detect and (want is not None or role in config.required):
            cands = _candidates(role, types, accepted, taken={v for v in chosen.values() if v})
            pick = cands[0] if len(cands) == 1 else None
        if pick is not None:
            log.warning("%s: %s topic %r not in the bag; using %s (%s) (auto-detected by message type)",
                           bag, role, want, pick, types[pick])
            auto.append(role)
        elif len(cands) > 1 and role not in config.required:
            log.warning("%s: %s topic %r not in the bag and %d candidates (%s); not using any - name one in TopicConfig",
                        bag, role, want, len(cands), ", ".join(sorted(cands)))
        elif role in config.required:
            raise TopicNotFoundError(
                f"{bag}: no {role} topic: {want!r} is not in the bag"
                + (" and no single topic of type " + " or ".join(accepted) + " exists" if config.auto_detect else "")
                + f"; topics in the bag:\n{format_topic_table(types)}"
            )
        chosen[role] = pick
    return ResolvedTopics(types=dict(types), auto=tuple(auto), **chosen)  # type: ignore[arg-type]


def _candidates(role: str, types: Mapping[str, str], accepted: tuple[str, ...], taken: set[str]) -> list[str]:
    """Topics that could serve ``role``; image roles are told apart by name and type."""
    cands = [t for t, ty in types.items() if ty in accepted and t not in taken]
    if role in ("image", "depth"):
        cands = [t for t in cands if (types[t] == DISPARITY_TYPE or _looks_like_depth(t, types[t])) == (role == "depth")]
        if role == "depth" and len(cands) > 1:  # prefer real depth images over disparity
            cands = [t for t in cands if types[t] != DISPARITY_TYPE] or cands
    return cands


def _looks_like_depth(topic: str, msgtype: str) -> bool:
    name = topic.lower()
    return "depth" in name or "disparity" in name or "compresseddepth" in name


def _sibling_info(image: str, types: Mapping[str, str]) -> str | None:
    """The CameraInfo published beside an image topic (``<image>/camera_info`` or ``<ns>/camera_info``)."""
    base = image[: -len("/compressed")] if image.endswith("/compressed") else image
    for cand in (base + "/camera_info", base.rsplit("/", 1)[0] + "/camera_info"):
        if types.get(cand) == "sensor_msgs/msg/CameraInfo":
            return cand
    return None
