"""The tracker section, ``[tracker]``, and its per-camera tables ``[tracker.sensors.<name>]``.

Part of :mod:`fusion_svc.config`, split from it by size (STYLE rule 2); import
:class:`TrackerConfig` and :class:`SensorConfig` from :mod:`fusion_svc.config`, which
re-exports them. Together they are what a tracker process (capture → detect → depth → local
KF) reads: the detection and filter settings shared by both cameras, and each camera's own
(image size, rate, calibration, measurement variance) with its defaults per camera. The
other sections are in :mod:`fusion_svc.config` and :mod:`fusion_svc.config_central`; the
checks they use in :mod:`fusion_svc.config_base`. Standard library only: a tracker imports
this before its heavy modules.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

from .config_base import SENSORS, check

__all__ = ["SensorConfig", "TrackerConfig"]


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """Per-camera settings.

    R_mm2 : measurement variance of the local KF, mm²
    depth_scale, depth_offset_mm : calibration into the v2 frame, ``d_v2 = a·d + b``
    width, height : colour image size the tracker works on, px
    fps : capture rate, Hz
    face_cascade : OpenCV Haar cascade file name (in ``cv2.data.haarcascades``) or a path
    """

    R_mm2: float = 60.0
    depth_scale: float = 1.0
    depth_offset_mm: float = 0.0
    width: int = 640
    height: int = 480
    fps: float = 30.0
    face_cascade: str = "haarcascade_frontalface_alt.xml"

    def __post_init__(self) -> None:
        check(self.R_mm2 > 0, "R_mm2", "> 0 mm²", self.R_mm2)
        check(self.depth_scale > 0, "depth_scale", "> 0", self.depth_scale)
        check(
            16 <= self.width <= 8192 and 16 <= self.height <= 8192,
            "width/height",
            "16..8192 px",
            (self.width, self.height),
        )
        check(0 < self.fps <= 240, "fps", "0 < fps <= 240 Hz", self.fps)


def _default_sensors() -> dict[str, SensorConfig]:
    return {
        "xbox360": SensorConfig(
            R_mm2=70.0, width=640, height=480, face_cascade="haarcascade_frontalface_alt2.xml"
        ),
        # v2 colour is 1920×1080; the tracker works on it downscaled to 960×540
        "kinect_v2": SensorConfig(
            R_mm2=60.0, width=960, height=540, face_cascade="haarcascade_frontalface_alt.xml"
        ),
    }


@dataclass(frozen=True, slots=True)
class TrackerConfig:
    """Tracker (capture → detect → depth → local KF) settings.

    sigma_a2 : acceleration variance q of the constant-velocity model, mm²/s⁴
    downsample : the image is shrunk by this factor before detection (linear interpolation)
    scale_factor, min_neighbors : Haar ``detectMultiScale`` parameters
    min_face_px : smallest face searched, px in the downsampled image
    roi_margin : search window around the last face, as a fraction of its size
    full_search_every : frames between forced full-image searches while tracking
    eye_cascade : Haar cascade for the eyes (searched only inside the face)
    depth_window_px : side of the square window at each eye centre for the depth median
    depth_min_mm, depth_max_mm : valid depth range
    warmup_s : time after start during which the state is ``warming_up``
    lost_after_s : time without a detection after which ``searching`` becomes ``lost``
    roi_scale_factor, roi_min_neighbors : Haar parameters of the ROI search (its size range
        is narrow, so a finer pyramid is cheap there)
    gate_nis : innovation gate, a measurement with ``y²/S`` above it is rejected (0: off)
    detector : cascade backend ``auto`` | ``cpu`` | ``opencl`` | ``cuda``
    """

    sigma_a2: float = 2000.0
    downsample: float = 2.0
    scale_factor: float = 1.2
    min_neighbors: int = 3
    min_face_px: int = 30
    roi_margin: float = 0.3
    full_search_every: int = 30
    eye_cascade: str = "haarcascade_eye.xml"
    depth_window_px: int = 5
    depth_min_mm: float = 400.0
    depth_max_mm: float = 4500.0
    warmup_s: float = 1.0
    lost_after_s: float = 1.0
    roi_scale_factor: float = 1.1
    roi_min_neighbors: int = 2
    gate_nis: float = 25.0
    detector: str = "cpu"
    sensors: Mapping[str, SensorConfig] = field(default_factory=_default_sensors)

    def __post_init__(self) -> None:
        check(self.sigma_a2 > 0, "tracker.sigma_a2", "> 0", self.sigma_a2)
        check(1.0 <= self.downsample <= 8.0, "tracker.downsample", "1..8", self.downsample)
        check(
            1.0 < self.scale_factor <= 2.0, "tracker.scale_factor", "1 < s <= 2", self.scale_factor
        )
        check(0 <= self.min_neighbors <= 50, "tracker.min_neighbors", "0..50", self.min_neighbors)
        check(self.depth_window_px >= 1, "tracker.depth_window_px", ">= 1", self.depth_window_px)
        check(
            0 <= self.depth_min_mm < self.depth_max_mm,
            "tracker.depth_min_mm/depth_max_mm",
            "0 <= min < max",
            (self.depth_min_mm, self.depth_max_mm),
        )
        check(self.warmup_s >= 0, "tracker.warmup_s", ">= 0 s", self.warmup_s)
        check(self.lost_after_s > 0, "tracker.lost_after_s", "> 0 s", self.lost_after_s)
        check(
            1.0 < self.roi_scale_factor <= 2.0,
            "tracker.roi_scale_factor",
            "1 < s <= 2",
            self.roi_scale_factor,
        )
        check(
            0 <= self.roi_min_neighbors <= 50,
            "tracker.roi_min_neighbors",
            "0..50",
            self.roi_min_neighbors,
        )
        check(self.gate_nis >= 0, "tracker.gate_nis", ">= 0 (0: no gate)", self.gate_nis)
        check(
            self.detector in ("auto", "cpu", "opencl", "cuda"),
            "tracker.detector",
            "'auto', 'cpu', 'opencl' or 'cuda'",
            self.detector,
        )
        for name in self.sensors:
            check(name in SENSORS, "tracker.sensors", f"names in {SENSORS}", name)
        object.__setattr__(self, "sensors", MappingProxyType(dict(self.sensors)))  # read-only
