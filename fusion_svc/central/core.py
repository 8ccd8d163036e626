"""One control tick of central, without I/O: frames in → gate → fuse → control → command values.

:class:`CentralCore` is handed its components — a :class:`~.fusion.base.Fuser`, a
:class:`~.gate.health.SafetyMonitor`, a :class:`~.control.base.Controller`, a
:class:`~.control.reference.Reference` and optionally a disagreement test (a
:class:`~.gate.base.DisagreementTest`), a :class:`~.control.trajectory.Trajectory` and a
:class:`~.gate.position.PositionGate` — and is called once per control period with the
time; the process loop (:mod:`fusion_svc.central.loop`) owns the pipes and the clock, and the
benchmarks drive the same core with a simulated clock. One tick::

    health      SafetyMonitor.assess(t): the healthy cameras (none → hold)
    gate        CameraGate.update(t, healthy): the disagreement test, the shifted camera left
                out → the trusted cameras, and why the beam is held
    fuse        Fuser.estimate(t, trusted)
    control     Reference.at(t): the set-point (the script's, or the last one accepted by
                set_setpoint, between ticks); Trajectory.step: the reference moving to it;
                Controller.step → the command
    position    PositionGate.update: the beam held while the head is out of tolerance,
                moving, or not yet settled
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..wire import TrackFrame
from .control.base import Controller
from .control.reference import Reference
from .control.refit import RefitController, RefitState
from .control.trajectory import REPLAN_HOLD_TICKS, Trajectory, TrajectoryState
from .fusion.base import FusedEstimate, Fuser
from .gate.base import Disagreement, DisagreementTest
from .gate.camera_gate import CameraGate
from .gate.health import HOLD_U_MA, SafetyDecision, SafetyMonitor
from .gate.position import PositionGate

__all__ = ["Tick", "CentralCore", "HOLD_CODES"]


@dataclass(frozen=True, slots=True)
class Tick:
    """The outcome of one control tick (the values of one command frame, and why).

    t : float, s, the control instant
    mode : ``track`` | ``hold``;  beam_hold : bool;  reason : '' or why beam_hold / hold
    u_mA : float, mA, command (0 on hold)
    ref_mm : float, mm, the set-point (0.0 while not yet known)
    est_mm : float, mm, fused depth (the last known one on hold; 0.0 before any)
    t_capture : float, s, capture time of the oldest camera frame behind the command (``t``
        itself when no estimate is behind it)
    estimate : the fused estimate, or None on hold
    decision : the safety decision (None for the final hold sent on stop)
    track_mm : float or None, mm, the reference the controller tracked: the trajectory
        toward ``ref_mm`` (``ref_mm`` itself without a trajectory; None on hold)
    code : '' when the beam is not held, else the hold reason's code for the ``beam`` pipe
        (:data:`HOLD_CODES`)
    """

    t: float
    mode: str
    beam_hold: bool
    reason: str
    u_mA: float
    ref_mm: float
    est_mm: float
    t_capture: float
    estimate: FusedEstimate | None
    decision: SafetyDecision | None
    track_mm: float | None = None
    code: str = ""


#: the hold reason codes a tick gives (the ``beam`` frame's ``reason``), and when:
#: ``no_camera`` no healthy (or no trusted) camera; ``disagree`` the cameras disagree or are
#: not compared yet; ``fusion`` no plausible fused estimate; ``command`` the controller's
#: command is not finite; ``startup`` / ``settling`` / ``position`` the position gate
#: (:mod:`.gate.position`); ``commissioning`` the controller's own test is moving the head
#: (or refused the model); ``refit`` the controller re-plans a move on a refitted gain or
#: corrects the head's own shift (:mod:`.control.refit`). The loop adds ``estop``,
#: ``actuator`` and ``stopping``.
HOLD_CODES = (
    "no_camera",
    "disagree",
    "fusion",
    "command",
    "startup",
    "settling",
    "position",
    "commissioning",
    "refit",
)


class CentralCore:
    """Central's pure per-tick logic. Call :meth:`add` for every frame, :meth:`tick` per period."""

    def __init__(
        self,
        *,
        fuser: Fuser,
        safety: SafetyMonitor,
        controller: Controller,
        reference: Reference,
        disagreement: DisagreementTest | None = None,
        trajectory: Trajectory | None = None,
        position: PositionGate | None = None,
    ) -> None:
        self.fuser = fuser
        self.safety = safety
        self.controller = controller
        self.reference = reference
        self.disagreement = disagreement
        self.trajectory = trajectory
        self.position = position
        self.control_state = controller.initial_state()
        self.traj: TrajectoryState | None = None  # the trajectory toward the set-point
        self._t_last: float | None = None
        # ticks in a row that held the valves: after REPLAN_HOLD_TICKS the next tracking tick
        # plans the trajectory again, at rest from the fused depth
        self._held = 0
        self.last_est_mm = 0.0
        self.last_disagreement: float | None = None  # difference test statistic
        self.last_cross: float | None = None  # cross test statistic
        self.gate = CameraGate(disagreement)
        self.shifted = self.gate.shifted

    def add(self, frame: TrackFrame) -> None:
        """Feed one track frame (arrival order)."""
        self.safety.add(frame)
        self.fuser.add(frame)
        if self.disagreement is not None:
            self.disagreement.add(frame)

    def set_setpoint(
        self, t: float, *, ref_mm: float | None = None, by_mm: float | None = None
    ) -> float:
        """Move the set-point at time ``t`` (s): to ``ref_mm``, or by ``by_mm`` (mm; exactly
        one). Returns the new set-point, mm; from the next tick the reference (the trajectory,
        with one) moves to it. Raises :class:`~fusion_svc.errors.SetpointRefused`, the
        set-point unchanged, when it breaks a limit (:meth:`Reference.change`)."""
        return self.reference.change(t, ref_mm=ref_mm, by_mm=by_mm)

    def resume(self, setpoint_mm: float, *, u0_mA: float | None) -> float:
        """Resume after a restart: the saved set-point (:meth:`Reference.resume`, which may
        raise :class:`~fusion_svc.errors.SetpointRefused`) and the controller starting from
        ``u0_mA``, the current the valves apply now (None: unknown), so the first command
        does not jump. The trajectory starts from the first fused depth, as on any start."""
        v = self.reference.resume(setpoint_mm)
        self.control_state = self.controller.initial_state(u0_mA=u0_mA)
        return v

    def _gate(
        self, t: float, healthy: tuple[str, ...]
    ) -> tuple[Disagreement | None, tuple[str, ...]]:
        """The disagreement test's tick and the trusted sensors (:class:`CameraGate`)."""
        res, trusted = self.gate.update(t, healthy)
        # None: the test did not run, or could not compare the cameras yet (its window is
        # filling), or has no cross test
        self.last_disagreement = None if res is None or math.isnan(res.statistic) else res.statistic
        self.last_cross = None if res is None else res.fast_statistic
        return res, trusted

    def _beam_reason(self, res: Disagreement | None) -> str:
        """Why the cameras keep the beam held while tracking ('' when they do not)."""
        if res is not None and res.flagged and math.isnan(res.diff_mm):
            return (
                "cameras not compared yet: the disagreement test's window is filling "
                "(after a start, or an outage longer than the window)"
            )
        test = self.disagreement
        if res is not None and res.flagged and test is not None:
            who = (
                f"{res.suspect} shifted (cross test {res.fast_statistic:.1f}); "
                if res.suspect
                else ""
            )
            return (
                f"cameras disagree: {who}{test.a} − {test.b} ≈ {res.diff_mm:+.1f} mm, "
                f"{test.label} {res.statistic:.1f} (limit {res.threshold:.1f})"
            )
        if self.shifted.name:
            return (
                f"{self.shifted.name} was found shifted: out of the fusion until the "
                f"cameras agree for {self.shifted.clear_s:g} s"
            )
        return ""

    def tick(self, t: float, *, t_grid: float | None = None) -> Tick:
        """Run one control period at time ``t`` (s). ``t_grid``: the period's time on the
        control grid (default ``t``), which moves the trajectory on: a tick that runs a
        little late (waiting for a frame) must not move the reference by more than a period,
        since the controller's feed-forward inverts the plant over exactly one period."""
        decision = self.safety.assess(t)
        est = None
        code = "no_camera"  # the code of the hold, if the beam ends up held
        if decision.mode == "track":
            dis, trusted = self._gate(t, decision.healthy)
            if not trusted:
                decision = SafetyDecision(
                    "hold",
                    True,
                    (),
                    f"no trusted sensor: {self.shifted.name} was found "
                    "shifted by the disagreement test and no other camera is healthy",
                    decision.sensors,
                )
            else:
                reason = self._beam_reason(dis)
                if reason:
                    decision = self.safety.assess(t, disagreement=reason)
                    code = "disagree"
                est, why = self._estimate(t, trusted)
                if est is None:
                    decision = SafetyDecision("hold", True, (), why, decision.sensors)
                    code = "fusion"
        else:
            self._gate(t, ())  # no camera: the test starts afresh
        tg = t if t_grid is None else t_grid
        dt = 0.0 if self._t_last is None else max(0.0, tg - self._t_last)
        self._t_last = tg
        if est is not None:
            d_mm = float(est.x[0])
            self.last_est_mm = d_mm
            setpoint = self.reference.at(t, d_mm)
            ref, moving = self._track(setpoint, d_mm, dt)
            out = self.controller.step(self.control_state, d_mm, ref)
            if not math.isfinite(out.u_mA):  # never command a number that is not one
                return self._hold(
                    t,
                    SafetyDecision(
                        "hold",
                        True,
                        (),
                        f"the controller's command is not finite ({out.u_mA!r})",
                        decision.sensors,
                    ),
                    "command",
                )
            self.control_state = out.state
            beam_hold, reason = decision.beam_hold, decision.reason
            if self.position is not None:
                held = self.position.update(
                    t, d_mm, math.sqrt(max(0.0, float(est.P[0, 0]))), setpoint, moving=moving
                )
                if held and not beam_hold:
                    code = self.position.held
                beam_hold, reason = beam_hold or bool(held), reason or held
            busy = self.controller.beam_hold_reason(self.control_state)
            if busy and not beam_hold:  # the controller's own move: its test or a re-plan
                code = "refit" if busy.startswith("refit:") else "commissioning"
            beam_hold, reason = beam_hold or bool(busy), reason or busy
            return Tick(
                t,
                "track",
                beam_hold,
                reason,
                out.u_mA,
                setpoint,
                d_mm,
                est.t_capture_oldest,
                est,
                decision,
                ref,
                code if beam_hold else "",
            )
        return self._hold(t, decision, code)

    def hold_for(self, t: float, code: str, reason: str) -> Tick:
        """A tick at ``t`` (s) that holds the valves and the beam for a reason from outside
        the core (the e-stop): the controller holds too (no wind-up while the valves are shut),
        and the cameras keep being watched (their frames are still added). The position gate
        starts afresh: after it the beam waits until the head has settled in tolerance."""
        if self.position is not None:
            self.position.reset()
        self._t_last = t  # the trajectory waits while held, as on the core's own holds
        decision = self.safety.assess(t)
        return self._hold(t, SafetyDecision("hold", True, (), reason, decision.sensors), code)

    def _hold(self, t: float, decision: SafetyDecision, code: str) -> Tick:
        """The tick with the valves closed (mode ``hold``) for ``decision``'s reason."""
        self.control_state = self.controller.hold(self.control_state)
        self._held += 1
        ref = self.reference.at(t, self.last_est_mm) if self.reference.t0 is not None else 0.0
        return Tick(
            t,
            "hold",
            True,
            decision.reason,
            HOLD_U_MA,
            ref,
            self.last_est_mm,
            t,
            None,
            decision,
            None,
            code,
        )

    #: how far the fused depth may lie outside the fused cameras' own depths, mm, beyond
    #: three of their standard deviations: a fusion that lands further off is broken
    SPAN_MARGIN_MM = 10.0

    def _estimate(self, t: float, trusted: tuple[str, ...]) -> tuple[FusedEstimate | None, str]:
        """The fused estimate, or None with the reason when there is none or it is not
        plausible: not finite, not a covariance, or outside the cameras' span (a numerical
        failure of a fusion method holds the loop instead of ending it)."""
        try:
            est = self.fuser.estimate(t, trusted)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            return None, f"fusion failed: {type(exc).__name__}: {exc}"
        if est is None:
            return None, "fusion produced no estimate"
        if not (np.all(np.isfinite(est.x)) and np.all(np.isfinite(est.P)) and est.P[0, 0] > 0):
            return None, f"fusion produced an implausible estimate: x {est.x.tolist()}"
        frames = [f for f in (self.safety.newest(s) for s in est.sensors) if f is not None]
        if frames:
            depths = [f.x[0] for f in frames]
            margin = self.SPAN_MARGIN_MM + 3.0 * math.sqrt(max(f.P[0][0] for f in frames))
            lo, hi = min(depths) - margin, max(depths) + margin
            if not lo <= est.x[0] <= hi:
                return None, (
                    f"fusion produced an implausible depth {est.x[0]:.1f} mm: outside "
                    f"the cameras' span [{lo:.1f}, {hi:.1f}] mm"
                )
        return est, ""

    def _track(self, setpoint: float, d_mm: float, dt: float) -> tuple[float, bool]:
        """The reference to track toward ``setpoint`` and whether it is still moving: the
        trajectory (started at the first fused depth ``d_mm``) moved on by ``dt`` s, or the
        set-point itself without a trajectory."""
        held, self._held = self._held, 0
        if self.trajectory is None:
            return setpoint, False
        if held >= REPLAN_HOLD_TICKS and self.traj is not None:
            # a long hold of the valves (an e-stop, the cameras lost): the head has left the
            # plan, and the trajectory starts again at rest from where it is (the feed-forward
            # steering the model on along the old plan while the head had sunk swung it 10 mm
            # past the set-point); the controller starts its reference model there too (its
            # hold counts the same ticks). A shorter hold lets the plan go on where it waited
            self.traj, dt = TrajectoryState(d_mm), 0.0
        if self.traj is None:
            self.traj = TrajectoryState(d_mm)
        self.traj = self.trajectory.step(self.traj, setpoint, dt)
        return self.traj.r_mm, not self.trajectory.settled(self.traj, setpoint)

    def refit_state(self) -> Any:
        """The state of a refitting controller (:class:`~.control.refit.RefitState`: its
        ``rho``, ``shifts``, …), itself or the one a commissioning test wraps, or None."""
        st = self.control_state
        for _ in range(3):
            if isinstance(st, RefitState):
                return st
            st = getattr(st, "inner", None)
        return None

    def model_gain(self) -> float | None:
        """The plant's gain over the model's that the controller adopted on a move
        (:mod:`.control.refit`: 1.0 until one is), or None for a controller that does not
        refit (or while a commissioning test runs). Under ``central.commissioning = adapt``
        the model is the one the sign check adapted, not the configured one."""
        st = self.refit_state()
        return None if st is None else float(st.rho)

    def model_speed(self) -> float | None:
        """The factor of the model's time constants the refit adopted (1.0 until one is), or
        None as for :meth:`model_gain`."""
        st = self.refit_state()
        return None if st is None else float(st.speed)

    def model_id(self) -> str | None:
        """The fingerprint of the model a refitting controller's gain is relative to
        (:meth:`.control.refit.RefitController.model_id`), or None: no refit in charge, or a
        commissioning check in charge (its model is the one the check adapts: its refit's
        figures are not saved, and the check runs again after a restart)."""
        c = self.controller
        return c.model_id() if isinstance(c, RefitController) else None

    def resume_gain(
        self, model_gain: float, model_id: str, *, u0_mA: float | None, model_speed: float = 1.0
    ) -> str:
        """After :meth:`resume`: the controller starts on the gain (and speed) a refit adopted
        before the restart, from ``u0_mA``. Returns '' when it does, else why not (another
        controller or model, a value out of range): then it starts from the model as it is
        and refits on the next move."""
        c = self.controller
        if not isinstance(c, RefitController):
            return (
                "the controller in charge does not refit, or a commissioning check runs "
                "first and the refit starts after it"
            )
        if model_id != c.model_id():
            return "it was fitted on another model"
        try:
            self.control_state = c.initial_state(
                u0_mA=u0_mA, model_gain=model_gain, model_speed=model_speed
            )
        except ValueError as exc:
            return str(exc)
        return ""

    @staticmethod
    def fused_summary(est: FusedEstimate | None) -> dict[str, object] | None:
        """The fused state as plain numbers (status files)."""
        if est is None:
            return None
        return {
            "x": [round(float(v), 4) for v in est.x],
            "P": np.round(est.P, 4).tolist(),
            "sensors": list(est.sensors),
        }
