"""One frozen, validated configuration, read from one TOML file.

Every process reads the same file (``--config FILE``; none → the defaults) and uses its own
section. The file has the sections of :class:`Config`; a per-sensor table lives under
``[tracker.sensors.<name>]``. Unknown keys, wrong types and out-of-range values raise
:class:`~fusion_svc.errors.ConfigError` naming the key, the expected and the found value, at
start-up. Nothing is mutated after start (all dataclasses are frozen).

Example::

    [central]
    sensor_timeout_s = 0.3

    [tracker.sensors.xbox360]
    R_mm2 = 80.0

Import every name from here; this module re-exports what lives in its siblings, split off by
size (STYLE rule 2), each standard library only:

- here: the sections ``[actuator]``, ``[sim]``, ``[pipes]``, ``[supervisor]``, the
  :class:`Config` all sections make up, and the two entry points :func:`load_config` and
  :func:`config_from_dict`;
- :mod:`fusion_svc.config_tracker`: ``[tracker]`` (:class:`TrackerConfig`) with its
  per-camera tables ``[tracker.sensors.<name>]`` (:class:`SensorConfig`);
- :mod:`fusion_svc.config_central`: ``[central]`` (:class:`CentralConfig`), the largest
  section, whose docstring is the reference of its keys;
- :mod:`fusion_svc.config_load`: the schema-free machinery, TOML file → tables → dataclasses
  key by key, with the types checked and unknown keys refused (:func:`unknown_key_message`);
- :mod:`fusion_svc.config_base`: :data:`SENSORS` and the checks every section uses.

Each section's docstring lists its keys with their units; the defaults are the fields'.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from .config_base import SENSORS, check, check_slow_taus
from .config_central import CentralConfig
from .config_load import build_section, read_toml, unknown_key_message
from .config_tracker import SensorConfig, TrackerConfig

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
