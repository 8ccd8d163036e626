"""The central section, ``[central]``: fusion, control, beam interlock and set-point limits.

Part of :mod:`fusion_svc.config`, split from it by size (STYLE rule 2); import
:class:`CentralConfig` from :mod:`fusion_svc.config`, which re-exports it. It is a module of
its own because it is the largest section by far: its docstring is the reference of every
``[central]`` key (meaning, unit, the reason for a default) and its ``__post_init__`` the
checks of their ranges and of the keys that bound each other. The other sections are in
:mod:`fusion_svc.config` and :mod:`fusion_svc.config_tracker`; the checks it uses in
:mod:`fusion_svc.config_base`.
Standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

from .config_base import SENSORS, check, check_slow_taus

__all__ = ["CentralConfig"]


@dataclass(frozen=True, slots=True)
class CentralConfig:
    """Central (fuse → control) settings.

    ts_s : control period, s (the identification data's 0.048 s)
    align_wait_s : once a tick is due, central waits up to this long for the next camera
        frame and ticks as soon as it is in, so a command is sent on an estimate that is
        fresh (``central/loop.py``); 0: tick at the period's grid, whatever the frames' age.
        At most half the period (the ticks stay on their grid on average)
    sensor_timeout_s : a sensor silent for longer leaves the fusion
    fusion : fusion method name (``naive``, ``bar-shalom-campo``, ``ci``, ``centralized``,
        ``adaptive``)
    lqr_q, lqr_r : LQR weights, Q = lqr_q·I₂, R = lqr_r (published design)
    kf_q, kf_r : estimator noise, Qe = kf_q·I₂, Re = kf_r (published design)
    model : path of a ``model.toml`` from ``sysid fit``; empty → the published model
    ref_mm : initial reference depth, mm; 0 → hold the first fused depth
    op_depth_mm, op_current_mA : operating point of the model (depth held by that inlet
        current; the sim's rest point): sets the depth offset y0 of the model's output
    fusion_q_quiet, fusion_q_move : ``adaptive`` fusion: CWNA densities, mm²/s³, of the head
        at rest on the bladder (its dynamics are slow) and of a repositioning
    fusion_tau_quiet_s, fusion_tau_move_s : ``adaptive``: mean sojourn times of the two modes, s
        (chosen on the bench's commanded raise: ``docs/decisions.md``)
    noise_window_s : forgetting time constant of the camera-noise estimate R̂, s
    fusion_slow_var_mm2, fusion_slow_tau_s : ``adaptive``: per sensor, the variance (mm²) and
        time constant (s) of the camera's slow depth error, carried as a state
        (``central/fusion/slow.py``); empty (the default, right for the simulator's white
        noise): none. ``config/testbed.toml`` has the real cameras' values
    fusion_blend_s : when the set of fused cameras changes (one leaves or rejoins), the step
        of the fused depth (their slow errors' difference) fades out linearly over this time,
        s (``central/fusion/blend.py``); 0: off, the estimate jumps. 1 s: a 2 mm step moves
        the depth ≤ 0.1 mm per 48 ms tick, and the fault suite's storm of kills stays under
        1 mm per tick, while nothing is carried for longer than a second
    fusion_blend_max_mm : a larger step is not slow errors but a camera that was wrong: it
        passes through unblended, mm (3: below the disagreement tests' 4 mm and 5 mm)
    disagreement_bias_mm : the camera bias the CUSUM disagreement test is tuned for, mm
    disagreement_h : the difference test's alarm threshold, nats (higher: fewer false beam
        holds, later flags)
    disagreement_h_fast : the cross test's threshold, nats (0: off; it names the shifted
        camera, which then leaves the fusion while the flag is up)
    disagreement_window_s, disagreement_level_mm : > 0: instead of the CUSUM tests, the
        window test of ``central/gate/window.py`` (the cameras' mean depths over this
        window differ by this much), for cameras with slow errors; 0 (the default): off
    controller : ``paper-lqg`` (the published LQG, tracking by feed-forward) or ``lqi`` (with
        integral action: ``central/control/lqi.py``)
    lqi_q_y_mm2, lqi_q_z_mm2s2, lqi_r_u_mA2 : ``lqi``'s LQR weights, per mm² of tracking
        error, per (mm·s)² of its integral, per mA² of command
    lqi_kf_q_mm2, lqi_kf_r_mm2 : ``lqi``'s estimator: process noise per period on each model
        state and the fused depth's noise variance, mm²
    lqi_du_max_mA_s : ``lqi``'s rate limit of the command, mA/s (0: none)
    lqi_delay_s : how long the fused depth lags the head, s: ``lqi``'s estimator compares it
        with its own output that long ago (0: no lag modelled)
    lqi_refit_band : > 1 (default 1.5): ``lqi`` fits the plant's gain against the model's on
        each set-point move and, when the fit is clear and outside ``[1/band, band]``, designs
        itself again on the fitted gain and re-plans the rest of the move
        (``central/control/refit.py``); 0: off
    lqi_refit_window_s : how long a move is recorded for that fit, s (1..60; default 10: a
        shorter window mistakes a slower plant for a weaker one, ``docs/decisions.md`` §4e)
    lqi_refit_speed : with the refit on, whether a move that the model's own speed does not
        explain but another speed (its time constants × 0.5..2.8) does makes ``lqi`` design
        itself on that speed, and follow later moves along limits that model can follow
        (default true; false: such a fit is only kept out)
    lqi_shift_mm : > 0: with the refit on, a sudden departure of the fused depth from the
        set-point at rest by more than this is taken as the patient's own move of the head and
        corrected along a plan (``central/control/refit.py``); 0 (the default): off, the
        integrator corrects it (``docs/decisions.md`` §4e)
    ref_rate_mm_s, ref_accel_mm_s2 : ``lqi`` tracks a set-point change along a trajectory of
        at most this rate and acceleration (``central/control/trajectory.py``)
    tolerance_mm : the clinical tolerance on |fused depth − set-point|, mm: outside it the
        beam is held (reason ``position``)
    position_z : the error must exceed the tolerance by this many standard deviations of the
        fused depth before the beam is held for position (noise alone must not hold it)
    settle_s : after a start, a set-point move or a position hold, the head must stay within
        the tolerance this long before the beam is released, s
    state_max_age_s : a restarted central resumes from its saved state (set-point, last
        command) if it was written less than this long ago, s; else it starts afresh
    setpoint_min_mm, setpoint_max_mm : the allowed set-points, mm (the initial one, the
        script's and those on the ``setpoint`` pipe; outside them one is refused, never
        clipped). 0 (the default) derives the bound from the simulated plant's bladder
        travel ``[d₀ − sim.travel_mm, d₀]``, with the zero-flow depth
        ``d₀ = sim.rest_mm − g·sim.rest_current_mA`` and ``g`` the published model's DC gain
        (≈ −0.42 mm/mA: the defaults give [662.0, 742.0] mm). On the real testbed set both
    setpoint_max_step_mm : the largest change of the set-point one request or one script item
        may make, mm. 20 mm: a quarter of the 80 mm travel and twice the demo's 10 mm raise,
        a repositioning an operator makes in one go, while a typo (70 for 700 mm) or a sign
        slip of ``--by`` is refused. A larger move is several requests, each one deliberate.
        How fast the head moves is not this limit's business but the controller's (``lqi``:
        the trajectory's ``ref_rate_mm_s``, ``ref_accel_mm_s2``; 20 mm take ≈ 7 s at the
        defaults)
    actuator_max_age_s : the beam is held (reason ``actuator``) unless the newest frame on the
        ``actuator`` pipe is younger than this and says it applies the commands, s, 0.02..1
    commissioning : ``off`` (the default), ``refuse`` or ``adapt``: before the controller
        takes over, a step of ``commission_bump_mA`` down from the start current for
        ``commission_bump_s`` checks the sign of the model's gain against the head's response
        (``central/control/commissioning.py``); a contradicting or unclear sign keeps the start
        current (``refuse``), or (``adapt``, contradicting only) the controller is designed on
        the model with the measured sign and gain. ``config/testbed.toml`` and
        ``config/sim-testbed.toml`` set ``adapt`` (``docs/testbed-model.md``)
    commission_bump_mA, commission_bump_s : the test's step, mA (> 0) and s (> 0)
    """

    ts_s: float = 0.048
    align_wait_s: float = 0.02
    sensor_timeout_s: float = 0.5
    fusion: str = "adaptive"
    lqr_q: float = 1.0566
    lqr_r: float = 0.058006
    kf_q: float = 0.4511
    kf_r: float = 0.01
    model: str = ""
    ref_mm: float = 0.0
    op_depth_mm: float = 700.0
    op_current_mA: float = 100.0
    fusion_q_quiet: float = 0.02
    fusion_q_move: float = 30.0
    fusion_tau_quiet_s: float = 100.0
    fusion_tau_move_s: float = 1.0
    noise_window_s: float = 30.0
    fusion_slow_var_mm2: Mapping[str, float] = field(default_factory=dict)
    fusion_slow_tau_s: Mapping[str, float] = field(default_factory=dict)
    fusion_blend_s: float = 1.0
    fusion_blend_max_mm: float = 3.0
    disagreement_bias_mm: float = 5.0
    disagreement_h: float = 10.0
    disagreement_h_fast: float = 10.0
    disagreement_window_s: float = 0.0
    disagreement_level_mm: float = 4.0
    controller: str = "lqi"
    lqi_q_y_mm2: float = 1.0
    lqi_q_z_mm2s2: float = 0.1
    lqi_r_u_mA2: float = 1.0
    lqi_kf_q_mm2: float = 1e-4
    lqi_kf_r_mm2: float = 0.2
    lqi_du_max_mA_s: float = 0.0
    lqi_delay_s: float = 0.0
    lqi_refit_band: float = 1.5
    lqi_refit_window_s: float = 10.0
    lqi_refit_speed: bool = True
    lqi_shift_mm: float = 0.0
    ref_rate_mm_s: float = 3.3
    ref_accel_mm_s2: float = 3.3
    tolerance_mm: float = 1.0
    position_z: float = 2.0
    settle_s: float = 1.0
    state_max_age_s: float = 10.0
    setpoint_min_mm: float = 0.0
    setpoint_max_mm: float = 0.0
    setpoint_max_step_mm: float = 20.0
    actuator_max_age_s: float = 0.15

    commissioning: str = "off"
    commission_bump_mA: float = 30.0
    commission_bump_s: float = 10.0

    def __post_init__(self) -> None:
        check(
            0.02 <= self.actuator_max_age_s <= 1,
            "central.actuator_max_age_s",
            "0.02..1 s",
            self.actuator_max_age_s,
        )
        check(
            self.commissioning in ("off", "refuse", "adapt"),
            "central.commissioning",
            "'off', 'refuse' or 'adapt'",
            self.commissioning,
        )
        check(
            0 < self.commission_bump_mA <= 190,
            "central.commission_bump_mA",
            "0 < mA <= 190",
            self.commission_bump_mA,
        )
        check(
            0 < self.commission_bump_s <= 120,
            "central.commission_bump_s",
            "0 < s <= 120",
            self.commission_bump_s,
        )
        for k in (
            "fusion_q_quiet",
            "fusion_q_move",
            "fusion_tau_quiet_s",
            "fusion_tau_move_s",
            "noise_window_s",
            "disagreement_bias_mm",
            "disagreement_h",
        ):
            check(getattr(self, k) > 0, f"central.{k}", "> 0", getattr(self, k))
        check(
            math.isfinite(self.fusion_blend_s) and 0 <= self.fusion_blend_s <= 10,
            "central.fusion_blend_s",
            "0..10 s (0: off)",
            self.fusion_blend_s,
        )
        check(
            math.isfinite(self.fusion_blend_max_mm) and 0 < self.fusion_blend_max_mm <= 20,
            "central.fusion_blend_max_mm",
            "0 < mm <= 20",
            self.fusion_blend_max_mm,
        )
        check(
            self.disagreement_h_fast >= 0,
            "central.disagreement_h_fast",
            ">= 0 (0: off)",
            self.disagreement_h_fast,
        )
        check(
            0 <= self.disagreement_window_s <= 600,
            "central.disagreement_window_s",
            "0..600 s (0: the CUSUM tests)",
            self.disagreement_window_s,
        )
        check(
            self.disagreement_level_mm > 0,
            "central.disagreement_level_mm",
            "> 0 mm",
            self.disagreement_level_mm,
        )
        check(
            self.fusion_q_quiet < self.fusion_q_move,
            "central.fusion_q_quiet",
            f"< central.fusion_q_move ({self.fusion_q_move!r})",
            self.fusion_q_quiet,
        )
        check(
            100 <= self.op_depth_mm <= 4000, "central.op_depth_mm", "100..4000 mm", self.op_depth_mm
        )
        check(
            -1000 <= self.op_current_mA <= 1000,
            "central.op_current_mA",
            "-1000..1000 mA",
            self.op_current_mA,
        )
        check(0.001 <= self.ts_s <= 1.0, "central.ts_s", "0.001..1 s", self.ts_s)
        check(
            0.0 <= self.align_wait_s <= self.ts_s / 2,
            "central.align_wait_s",
            f"0..{self.ts_s / 2:g} s (half of central.ts_s)",
            self.align_wait_s,
        )
        check(self.sensor_timeout_s > 0, "central.sensor_timeout_s", "> 0 s", self.sensor_timeout_s)
        for k in ("lqr_q", "lqr_r", "kf_q", "kf_r"):
            v = getattr(self, k)
            check(v > 0, f"central.{k}", "> 0", v)
        check(
            self.controller in ("paper-lqg", "lqi"),
            "central.controller",
            "'paper-lqg' or 'lqi'",
            self.controller,
        )
        for k in (
            "lqi_q_y_mm2",
            "lqi_q_z_mm2s2",
            "lqi_r_u_mA2",
            "lqi_kf_q_mm2",
            "lqi_kf_r_mm2",
            "ref_rate_mm_s",
            "ref_accel_mm_s2",
            "tolerance_mm",
            "state_max_age_s",
        ):
            v = getattr(self, k)
            check(math.isfinite(v) and v > 0, f"central.{k}", "a finite number > 0", v)
        for k in ("lqi_du_max_mA_s", "lqi_delay_s", "position_z", "settle_s"):
            v = getattr(self, k)
            check(math.isfinite(v) and v >= 0, f"central.{k}", "a finite number >= 0", v)
        check(
            self.lqi_refit_band == 0
            or (math.isfinite(self.lqi_refit_band) and self.lqi_refit_band > 1),
            "central.lqi_refit_band",
            "0 (off) or a finite number > 1",
            self.lqi_refit_band,
        )
        check(
            math.isfinite(self.lqi_refit_window_s) and 1 <= self.lqi_refit_window_s <= 60,
            "central.lqi_refit_window_s",
            "1..60 s",
            self.lqi_refit_window_s,
        )
        check(
            math.isfinite(self.lqi_shift_mm) and 0 <= self.lqi_shift_mm <= 20,
            "central.lqi_shift_mm",
            "0 (off) .. 20 mm",
            self.lqi_shift_mm,
        )
        check(self.ref_mm >= 0, "central.ref_mm", ">= 0 mm", self.ref_mm)
        for k in ("setpoint_min_mm", "setpoint_max_mm"):
            v = getattr(self, k)
            check(
                math.isfinite(v) and 0 <= v <= 10_000,
                f"central.{k}",
                "0..10000 mm (0: the simulated plant's travel)",
                v,
            )
        if self.setpoint_min_mm > 0 and self.setpoint_max_mm > 0:
            check(
                self.setpoint_min_mm < self.setpoint_max_mm,
                "central.setpoint_min_mm",
                f"< central.setpoint_max_mm ({self.setpoint_max_mm!r})",
                self.setpoint_min_mm,
            )
        check(
            math.isfinite(self.setpoint_max_step_mm) and self.setpoint_max_step_mm > 0,
            "central.setpoint_max_step_mm",
            "a finite number > 0 mm",
            self.setpoint_max_step_mm,
        )
        for k, v in self.fusion_slow_var_mm2.items():
            check(
                k in SENSORS and v > 0,
                f"central.fusion_slow_var_mm2.{k}",
                "a sensor and > 0 mm²",
                v,
            )
        check_slow_taus(self, "central", "fusion_slow_var_mm2", "fusion_slow_tau_s")
