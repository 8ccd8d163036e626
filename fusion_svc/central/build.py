"""One function maps central's configuration and command line to its components.

:func:`build_core` validates and builds the fuser, the sensor health, the disagreement test,
the controller (``central.controller``: ``paper-lqg`` or ``lqi``), the reference and its
set-point limits (the initial set-point and the script checked against them here), the
trajectory (``lqi`` only: ``paper-lqg`` is the published design, unchanged) and the position
gate, and hands them to :class:`~.core.CentralCore`. The process loop (:mod:`.loop`) and the
benchmarks build their core here, so they run what ``fusion-svc central`` runs.
"""

from __future__ import annotations

import logging
import math

from ..config import SENSORS, Config
from ..errors import ConfigError, SetpointRefused
from ..model import PUBLISHED, LinearModel, travel_range_mm
from .control.base import CONTROLLERS, Controller
from .control.commissioning import CommissionedController, SignCheck
from .control.lqg import LQGController, load_controller_model
from .control.lqi import LQIController
from .control.reference import (
    Reference,
    SetpointLimits,
    check_script,
    parse_ref_script,
)
from .control.refit import RefitController, RefitSettings
from .control.trajectory import Trajectory
from .core import CentralCore
from .fusion import ImmParams, make_fuser
from .gate.cusum import CusumDisagreement
from .gate.health import ActuatorHealth, SafetyMonitor
from .gate.position import PositionGate
from .gate.window import WindowDisagreement

__all__ = ["build_core", "build_actuator_health"]


def build_core(
    cfg: Config,
    *,
    fusion: str | None = None,
    ref_mm: float | None = None,
    ref_script: str = "",
    model_path: str | None = None,
    controller: str | None = None,
) -> CentralCore:
    """Central's components from the configuration and the command line (validated).

    ``fusion``, ``ref_mm``, ``ref_script``, ``model_path`` and ``controller`` override the
    configuration's ``central.fusion``, ``ref_mm``, (none), ``model`` and ``controller``.
    """
    c = cfg.central
    name = controller or c.controller
    if name not in CONTROLLERS:
        raise ConfigError(f"controller: expected one of {', '.join(CONTROLLERS)}, found {name!r}")
    model = load_controller_model(model_path or c.model)
    if not math.isclose(model.ts, c.ts_s, rel_tol=1e-6):
        raise ConfigError(
            f"central: the model's period {model.ts:g} s differs from central.ts_s = {c.ts_s:g} s"
        )
    limits = {"u_min_mA": -cfg.actuator.max_outlet_mA, "u_max_mA": cfg.actuator.max_inlet_mA}
    op = {"op_depth_mm": c.op_depth_mm, "op_current_mA": c.op_current_mA}

    def lqi_design(model: LinearModel, scale: float = 1.0) -> LQIController:
        """``lqi`` on ``model``; the price of current ``r_u`` × ``scale``². With ``scale``
        the model's gain over the one the weights were chosen for, that gives the closed loop
        the weights give the nominal one; the refit passes less while it takes a move over on
        a slower plant (a faster loop: ``central/control/refit.py``, decisions §4e, §4f)."""
        return LQIController(
            model,
            q_y_mm2=c.lqi_q_y_mm2,
            q_z_mm2s2=c.lqi_q_z_mm2s2,
            r_u_mA2=c.lqi_r_u_mA2 * abs(scale) ** 2,
            kf_q=c.lqi_kf_q_mm2 * 1e-6,  # the model's units: m²
            kf_r=c.lqi_kf_r_mm2 * 1e-6,
            du_max_mA_s=c.lqi_du_max_mA_s or None,
            delay=round(c.lqi_delay_s / c.ts_s),
            **op,
            **limits,
        )

    def design(model: LinearModel) -> Controller:
        if name == "paper-lqg":
            return LQGController(
                model, lqr_q=c.lqr_q, lqr_r=c.lqr_r, kf_q=c.kf_q, kf_r=c.kf_r, **op, **limits
            )
        return lqi_design(model)

    trajectory = None
    if name != "paper-lqg":
        trajectory = Trajectory(v_max_mm_s=c.ref_rate_mm_s, a_max_mm_s2=c.ref_accel_mm_s2)
    refit = None
    if trajectory is not None and c.lqi_refit_band > 0:  # the gain refitted on each move
        refit = RefitSettings(
            c.ts_s,
            band=c.lqi_refit_band,
            window_s=c.lqi_refit_window_s,
            fit_speed=c.lqi_refit_speed,
            shift_mm=c.lqi_shift_mm,
        )

    def designed(model: LinearModel) -> Controller:
        """``design``, refitting the gain on each move when ``central.lqi_refit_band`` asks."""
        if refit is None or trajectory is None:
            return design(model)
        return RefitController(
            model,
            lqi_design,
            trajectory=trajectory,
            settings=refit,
            report=logging.getLogger(RefitController.__module__).warning,
            note=logging.getLogger(RefitController.__module__).info,
        )

    ctrl = designed(model)
    if c.commissioning != "off":  # the sign check first (issue 19)
        check = SignCheck(c.ts_s, bump_mA=c.commission_bump_mA, bump_s=c.commission_bump_s)
        ctrl = CommissionedController(
            model,
            designed,
            check=check,
            policy=c.commissioning,
            u_rest_mA=c.op_current_mA,
            report=logging.getLogger(__name__).warning,
        )
    ref_name = "--ref-mm"
    if ref_mm is None and c.ref_mm > 0:
        ref_mm, ref_name = c.ref_mm, "central.ref_mm"
    reference = _reference(cfg, ref_mm, ref_name, ref_script)
    params = ImmParams(
        q_quiet=c.fusion_q_quiet,
        q_move=c.fusion_q_move,
        tau_quiet=c.fusion_tau_quiet_s,
        tau_move=c.fusion_tau_move_s,
        noise_window_s=c.noise_window_s,
        slow=tuple(
            (s, c.fusion_slow_var_mm2[s], c.fusion_slow_tau_s[s])
            for s in sorted(c.fusion_slow_var_mm2)
        ),
    )
    return CentralCore(
        fuser=make_fuser(
            fusion or c.fusion,
            sigma_a2=cfg.tracker.sigma_a2,
            params=params,
            blend_s=c.fusion_blend_s,
            blend_max_mm=c.fusion_blend_max_mm,
        ),
        safety=SafetyMonitor(SENSORS, timeout_s=c.sensor_timeout_s),
        controller=ctrl,
        reference=reference,
        trajectory=trajectory,
        position=PositionGate(tolerance_mm=c.tolerance_mm, z=c.position_z, settle_s=c.settle_s),
        disagreement=(
            WindowDisagreement(
                SENSORS, window_s=c.disagreement_window_s, level_mm=c.disagreement_level_mm
            )
            if c.disagreement_window_s > 0
            else CusumDisagreement(
                SENSORS,
                bias_mm=c.disagreement_bias_mm,
                h=c.disagreement_h,
                h_fast=c.disagreement_h_fast,
                noise_q=c.fusion_q_quiet,
                noise_window_s=c.noise_window_s,
            )
        ),
    )


def build_actuator_health(cfg: Config) -> ActuatorHealth:
    """The actuator's health for the beam permit (``central.actuator_max_age_s``)."""
    return ActuatorHealth(max_age_s=cfg.central.actuator_max_age_s)


def _setpoint_limits(cfg: Config) -> SetpointLimits:
    """``central.setpoint_*``; a bound of 0 is the simulated plant's travel.

    The plant (``sim/plant.py``, not imported: product code reaches the sim only by name) is the
    published model around the ``sim`` operating point; ``sim.rest_current_mA`` lies between the
    valve's dead band and saturation (``SimConfig`` checks it), where the valve passes it
    unchanged, so it is the flow at rest.
    """
    c = cfg.central
    lo, hi = travel_range_mm(
        rest_mm=cfg.sim.rest_mm,
        rest_flow_mA=cfg.sim.rest_current_mA,
        dc_gain_mm_per_mA=1000.0 * PUBLISHED.dc_gain_m_per_mA,
        travel_mm=cfg.sim.travel_mm,
    )
    return SetpointLimits(
        min_mm=c.setpoint_min_mm or lo,
        max_mm=c.setpoint_max_mm or hi,
        max_step_mm=c.setpoint_max_step_mm,
    )


def _reference(cfg: Config, ref_mm: float | None, ref_name: str, ref_script: str) -> Reference:
    """The reference, its initial set-point (named ``ref_name``) and ``--ref-script`` checked
    against the set-point limits: a ConfigError naming the option, at start-up."""
    limits = _setpoint_limits(cfg)
    script = parse_ref_script(ref_script)
    try:
        if ref_mm is not None:
            limits.check(ref_mm, what="initial set-point")
    except SetpointRefused as exc:
        raise ConfigError(f"{ref_name}: {exc}") from None
    try:
        check_script(script, limits, base_mm=ref_mm)
    except SetpointRefused as exc:
        raise ConfigError(f"--ref-script: {exc}") from None
    return Reference(ref_mm, script, limits=limits)
