"""One frozen, validated configuration, read from one TOML file.

Every process reads the same file (``--config FILE``; none → the defaults below) and uses its
own section. The file has the sections of :class:`Config`; a per-sensor table lives under
``[tracker.sensors.<name>]``. Unknown keys, wrong types and out-of-range values raise
:class:`~fusion_svc.errors.ConfigError` naming the key, the expected and the found value, at
start-up. Nothing is mutated after start (all dataclasses are frozen).

Import every name from here; this module re-exports what lives in its siblings, split off by
size (STYLE rule 2), each standard library only:

- here: the sections ``[tracker]`` (with ``[tracker.sensors.<name>]``), ``[actuator]``,
  ``[sim]``, ``[pipes]``, ``[supervisor]``, the :class:`Config` they make up, and the two
  entry points :func:`load_config` and :func:`config_from_dict`;
- :mod:`fusion_svc.config_central`: ``[central]`` (:class:`CentralConfig`), the largest
  section, whose docstring is the reference of its keys;
- :mod:`fusion_svc.config_load`: the schema-free machinery, TOML file → tables → dataclasses
  key by key, with the types checked and unknown keys refused (:func:`unknown_key_message`);
- :mod:`fusion_svc.config_base`: :data:`SENSORS` and the checks every section uses.

Each section's docstring lists its keys with their units; the defaults are the fields'.

Example::

    [central]
    sensor_timeout_s = 0.3

    [tracker.sensors.xbox360]
    R_mm2 = 80.0
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from .config_base import SENSORS, check, check_slow_taus
from .config_central import CentralConfig
from .config_load import build_section, read_toml, unknown_key_message

__all__ = [
    "SENSORS",
    "SensorConfig",
    "TrackerConfig",
    "CentralConfig",
    "ActuatorConfig",
    "SimConfig",
    "PipesConfig",
    "SupervisorConfig",
    "Config",
    "load_config",
    "config_from_dict",
    "unknown_key_message",
]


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


@dataclass(frozen=True, slots=True)
class ActuatorConfig:
    """Actuator (valves) settings.

    backend : ``sim`` | ``myrio``
    watchdog_s : no valid command for this long → hold (both valves closed), 0.01..1 s
    max_command_age_s : a command older than this (``now − t_send``) is refused, not applied,
        0 < v ≤ 1 s: one queued in a pipe while the actuator was down must not move a valve
    max_slew_mA_s : how fast a valve current may rise, mA/s (0: no limit); closing is always
        immediate. The default, 2000 mA/s, is well above what the controllers command (their
        largest steps are below ~50 mA per 48 ms tick ≈ 1000 mA/s), so tracking is untouched,
        yet a wild command takes ≥ 95 ms to open a valve fully (190 mA)
    max_inlet_mA, max_outlet_mA : current limits of the valve drivers, mA
    ts_s : the actuator's loop period, s (the sim plant is stepped at this period)
    myrio_host, myrio_port : the myRIO agent (backend ``myrio``)
    estop_mode : what an e-stop does when its flag does not say (SIGUSR1 alone, an unreadable
        flag): ``hold`` closes both valves, ``vent`` opens the outlet
    myrio_key_file : the key shared with the myRIO agent (mode 0600, owned by the actuator's
        user; ``docs/myrio-agent.md``); required with backend ``myrio``
    myrio_ack_timeout_s : a frame the agent has not acknowledged for this long makes the
        backend's ``applied`` unknown and its ``fault`` say so, 0.01..1 s
    model : path of a ``model.toml`` with an identified input map (a Hammerstein model from
        ``sysid fit``): the actuator applies its inverse, so the controller sees a linear
        valve; empty (the default): commands go to the valves as they are
    """

    backend: str = "sim"
    watchdog_s: float = 0.25
    max_command_age_s: float = 0.1
    max_slew_mA_s: float = 2000.0
    max_inlet_mA: float = 190.0
    max_outlet_mA: float = 190.0
    ts_s: float = 0.048
    myrio_host: str = ""
    myrio_port: int = 5005
    myrio_key_file: str = ""
    myrio_ack_timeout_s: float = 0.15
    model: str = ""
    estop_mode: str = "hold"

    def __post_init__(self) -> None:
        check(
            self.backend in ("sim", "myrio"), "actuator.backend", "'sim' or 'myrio'", self.backend
        )
        check(
            self.estop_mode in ("hold", "vent"),
            "actuator.estop_mode",
            "'hold' or 'vent'",
            self.estop_mode,
        )
        check(0.01 <= self.watchdog_s <= 1, "actuator.watchdog_s", "0.01..1 s", self.watchdog_s)
        check(
            0 < self.max_command_age_s <= 1,
            "actuator.max_command_age_s",
            "0 < v <= 1 s",
            self.max_command_age_s,
        )
        check(
            0 <= self.max_slew_mA_s <= 1e6,
            "actuator.max_slew_mA_s",
            "0..1e6 mA/s (0: off)",
            self.max_slew_mA_s,
        )
        check(
            0 < self.max_inlet_mA <= 1000, "actuator.max_inlet_mA", "0..1000 mA", self.max_inlet_mA
        )
        check(
            0 < self.max_outlet_mA <= 1000,
            "actuator.max_outlet_mA",
            "0..1000 mA",
            self.max_outlet_mA,
        )
        check(0.001 <= self.ts_s <= 1.0, "actuator.ts_s", "0.001..1 s", self.ts_s)
        check(
            0.01 <= self.myrio_ack_timeout_s <= 1.0,
            "actuator.myrio_ack_timeout_s",
            "0.01..1 s",
            self.myrio_ack_timeout_s,
        )


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Simulated testbed.

    rest_mm : resting head depth with the inlet held at ``rest_current_mA``, mm
    rest_current_mA : inlet current that holds the head at ``rest_mm`` (the operating point)
    dead_band_mA : inlet current below which the valve passes no flow
    saturation_mA : inlet current above which the flow grows no more
    travel_mm : bladder travel; the head stays within [zero-flow depth − travel, zero-flow depth]
    noise_var_mm2 : per-sensor static-target depth variance, mm² (real cameras)
    noise_slow_var_mm2, noise_slow_tau_s : per sensor, the part of ``noise_var_mm2`` that is
        slow (a Gauss–Markov error of this variance, mm², and time constant, s) instead of
        white; empty (the default): all white. ``config/sim-recorded-noise.toml`` sets the
        real cameras' fitted values
    dropout_prob : probability that a depth frame has no valid depth at the face
    warmup_drift_mm, warmup_tau_s : depth drift at start, decaying with this time constant
    seed : random seed of the camera noise
    model : path of a ``model.toml`` (``sysid fit``) for the plant's linear part; empty (the
        default): the published model. ``config/sim-testbed.toml`` sets the model fitted to
        the real closed-loop runs (``docs/testbed-model.md``); its period is the sim's step
    valve_jump : the inlet valve above its dead band: 0 (the default) opens straight to the
        dead band's flow, 1 lets the flow grow from zero (``max(0, u − dead band)``)
    """

    rest_mm: float = 700.0
    rest_current_mA: float = 100.0
    dead_band_mA: float = 60.0
    saturation_mA: float = 190.0
    travel_mm: float = 80.0
    noise_var_mm2: Mapping[str, float] = field(
        default_factory=lambda: {"xbox360": 22.7, "kinect_v2": 11.5}
    )
    noise_slow_var_mm2: Mapping[str, float] = field(default_factory=dict)
    noise_slow_tau_s: Mapping[str, float] = field(default_factory=dict)
    dropout_prob: float = 0.01
    warmup_drift_mm: float = 3.0
    warmup_tau_s: float = 10.0
    seed: int = 2015
    model: str = ""
    valve_jump: float = 0.0

    def __post_init__(self) -> None:
        check(100 <= self.rest_mm <= 4000, "sim.rest_mm", "100..4000 mm", self.rest_mm)
        check(
            0 <= self.dead_band_mA < self.saturation_mA,
            "sim.dead_band_mA/saturation_mA",
            "0 <= dead band < saturation",
            (self.dead_band_mA, self.saturation_mA),
        )
        check(
            self.dead_band_mA <= self.rest_current_mA <= self.saturation_mA,
            "sim.rest_current_mA",
            "between dead band and saturation",
            self.rest_current_mA,
        )
        check(self.travel_mm > 0, "sim.travel_mm", "> 0 mm", self.travel_mm)
        check(0 <= self.valve_jump <= 1, "sim.valve_jump", "0..1", self.valve_jump)
        check(0 <= self.dropout_prob < 1, "sim.dropout_prob", "0 <= p < 1", self.dropout_prob)
        for k, v in self.noise_var_mm2.items():
            check(k in SENSORS and v >= 0, f"sim.noise_var_mm2.{k}", "a sensor and >= 0", v)
        object.__setattr__(self, "noise_var_mm2", MappingProxyType(dict(self.noise_var_mm2)))
        for k, v in self.noise_slow_var_mm2.items():
            check(
                k in SENSORS and 0 < v <= self.noise_var_mm2.get(k, 0.0),
                f"sim.noise_slow_var_mm2.{k}",
                f"a sensor and 0 < var <= sim.noise_var_mm2 ({self.noise_var_mm2.get(k)!r})",
                v,
            )
        check_slow_taus(self, "sim", "noise_slow_var_mm2", "noise_slow_tau_s")


@dataclass(frozen=True, slots=True)
class PipesConfig:
    """Pipe directory settings. group : pipes ``0660`` owned by this group; empty → ``0600``."""

    group: str = ""


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """``fusion-svc up``'s restart policy (the systemd units repeat the crash-loop bound in
    ``StartLimitBurst``/``StartLimitIntervalSec``: change both together).

    max_crashes, crash_window_s : a child that dies ``max_crashes`` times within
        ``crash_window_s`` (s) is FATAL, a crash loop (2..1000 deaths, 1..3600 s)
    start_timeout_s : a child that has written no status file this long after its start is
        killed and restarted, s (1..600: generous, a loaded machine imports slowly)
    """

    max_crashes: int = 5
    crash_window_s: float = 60.0
    start_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        check(2 <= self.max_crashes <= 1000, "supervisor.max_crashes", "2..1000", self.max_crashes)
        check(
            1.0 <= self.crash_window_s <= 3600.0,
            "supervisor.crash_window_s",
            "1..3600 s",
            self.crash_window_s,
        )
        check(
            1.0 <= self.start_timeout_s <= 600.0,
            "supervisor.start_timeout_s",
            "1..600 s",
            self.start_timeout_s,
        )


@dataclass(frozen=True, slots=True)
class Config:
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    central: CentralConfig = field(default_factory=CentralConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    pipes: PipesConfig = field(default_factory=PipesConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)


def config_from_dict(data: dict[str, Any]) -> Config:
    """Build and validate a :class:`Config` from a plain mapping (the parsed TOML)."""
    return build_section(Config, data, "")


def load_config(path: str | Path | None) -> Config:
    """Read ``path`` (TOML) into a validated :class:`Config`; ``None`` gives the defaults."""
    if path is None:
        return Config()
    return config_from_dict(read_toml(path))
