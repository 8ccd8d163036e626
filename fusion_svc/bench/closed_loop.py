"""One closed-loop run on the simulated plant: central's own core on a simulated clock.

No processes and no I/O: the two simulated trackers (:class:`~fusion_svc.bench.scenarios.
SimTracker`, one generator each), central's core as ``fusion-svc central`` builds it
(:func:`~fusion_svc.central.loop.build_core`, called in one place: ``_core``), the actuator's
valve mapping (:func:`~fusion_svc.actuator.valves.map_command`) and a
:class:`~fusion_svc.sim.plant.BladderPlant` with its own parameters (:mod:`.plants`). With
``Ts`` = ``central.ts_s`` and tick ``k`` at ``t_k = L + k·Ts`` (the cameras start at 0, ``L`` =
``CAMERA_LEAD_S`` before central's first tick: the trackers are up before central)::

    cameras     every capture before t_k samples the true depth at its capture time,
                d(t) = plant depth at the latest plant step ≤ t  +  disturbance(t), mm
    core        the frames with t_send ≤ t_k (send order) → core.add; then, as central's
                loop does (``central.align_wait_s``, :class:`~fusion_svc.central.frame_clock.
                FrameClock`), up to that long for fresh frames: the tick runs at the frame
                that makes it ready (or at the wait's end), the trajectory on the grid:
                core.tick(t_run, t_grid=t_k) → u_k
    valves      map_command(u_k, mode_k, limits).signed_mA → c_k  (hold: both closed, 0)
    plant       x(k+1) = plant.step(x(k), c_(k−1)): one period of computation delay — the
                command of tick k acts on the plant from t_(k+1) on

Start: the head rests at the plant's operating point with its rest current flowing (``c_−1``),
the testbed as the operator leaves it; the plant stays frozen there until the core's first
``track`` tick (as the sim backend does). The reference is the plant's rest depth
(``central.ref_mm``) plus the offsets of the reference script, in time since the first fused
estimate.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..actuator.valves import ValveLimits, map_command
from ..central.core import CentralCore
from ..central.frame_clock import FrameClock
from ..central.loop import build_core
from ..config import SENSORS, Config
from ..sim.plant import BladderPlant
from ..wire import TrackFrame
from .scenarios import NOISE_VAR, SimTracker

__all__ = ["CAMERA_LEAD_S", "OutputShift", "Trace", "run_closed_loop", "check_controller"]

#: s, the cameras run this long before central's first tick
CAMERA_LEAD_S = 1.0


@dataclass(frozen=True, slots=True)
class OutputShift:
    """An additive disturbance on the true depth: the head moves by itself and stays there.

    ``0`` before ``at_s``, then a linear ramp to ``amp_mm`` over ``ramp_s``, then ``amp_mm``
    (mm; positive: away from the camera). Call it with the time (s)."""

    at_s: float
    amp_mm: float
    ramp_s: float = 0.3

    def __call__(self, t: float) -> float:
        if t <= self.at_s:
            return 0.0
        if self.ramp_s <= 0.0 or t >= self.at_s + self.ramp_s:
            return self.amp_mm
        return self.amp_mm * (t - self.at_s) / self.ramp_s


@dataclass(frozen=True, slots=True)
class Trace:
    """One run, tick by tick (index ``k``: the tick at ``t[k]``).

    t : (N,) s, the cameras' start is 0
    true_mm : (N,) true depth at the tick (plant depth + disturbance), mm
    plant_mm : (N,) the plant's own depth, mm
    u_mA : (N,) the signed valve current the tick commanded, after the valve mapping, mA
    ref_mm : (N,) the set-point the core reported (``Tick.ref_mm``), mm
    est_mm : (N,) the fused depth the core reported, mm
    mode, reason : (N,) tuples of str;  beam_hold : (N,) bool
    t_ref0 : float or None, s, the first ``track`` tick: the reference script's time origin
    rest_mm : float, mm, the plant's rest depth (the initial set-point)
    limits_mm : (closest, farthest) depth of the plant's travel
    u_limits_mA : (outlet, inlet) limits of the valve drivers, mA (> 0)
    model_gain : the plant's gain over the model's that the controller had adopted at the end
        (:meth:`~fusion_svc.central.core.CentralCore.model_gain`; None: it does not refit)
    model_speed : the factor of the model's time constants it had adopted at the end (None:
        it does not refit)
    shifts : how many of the head's own shifts it took (None: it does not refit)
    """

    t: np.ndarray
    true_mm: np.ndarray
    plant_mm: np.ndarray
    u_mA: np.ndarray
    ref_mm: np.ndarray
    est_mm: np.ndarray
    mode: tuple[str, ...]
    reason: tuple[str, ...]
    beam_hold: np.ndarray
    t_ref0: float | None
    rest_mm: float
    limits_mm: tuple[float, float]
    u_limits_mA: tuple[float, float]
    model_gain: float | None = None
    model_speed: float | None = None
    shifts: int | None = None


def _core(cfg: Config, controller: str, ref_script: str) -> CentralCore:
    """Central's core, as ``fusion-svc central --controller NAME --ref-script SPEC`` builds it
    (the bench's only call of ``build_core``; an unknown name raises its ConfigError)."""
    return build_core(cfg, ref_script=ref_script, controller=controller)


def check_controller(cfg: Config, controller: str) -> None:
    """Build ``controller``'s core once: its ConfigError now, not minutes into a bench."""
    _core(cfg, controller, "")


def run_closed_loop(
    cfg: Config,
    plant: BladderPlant,
    *,
    controller: str,
    ref_script: str = "",
    seed: int,
    duration_s: float,
    disturbance: Callable[[float], float] | None = None,
) -> Trace:
    """Close the loop of the module docstring for ``duration_s`` (s).

    Parameters
    ----------
    cfg : central's configuration (``central.ref_mm`` is replaced by the plant's rest depth)
    plant : the plant, with its own parameters
    controller : ``central.controller`` name (``paper-lqg``, ``lqi``)
    ref_script : offsets ``'T:OFF,...'`` (s since the first fused estimate : mm, negative = a
        raise, toward the camera)
    seed : the trackers' generators are ``default_rng([seed, i])``, ``i`` the sensor's index
        (the same noise for every controller and plant at one seed)
    disturbance : ``f(t)`` mm added to the true depth (e.g. :class:`OutputShift`), or None
    """
    ts = cfg.central.ts_s
    rest = plant.rest_state()
    cfg = dataclasses.replace(cfg, central=dataclasses.replace(cfg.central, ref_mm=rest.depth_mm))
    core = _core(cfg, controller, ref_script)
    limits = ValveLimits(cfg.actuator.max_inlet_mA, cfg.actuator.max_outlet_mA)
    shift = disturbance or (lambda t: 0.0)
    trackers = [
        SimTracker(s, np.random.default_rng([seed, i]), noise_sd=math.sqrt(NOISE_VAR[s]))
        for i, s in enumerate(SENSORS)
    ]
    depths = [rest.depth_mm]  # the plant's depth at t_0, t_1, ... (frozen: the same)

    def truth(t_cap: float) -> float:
        k = min(len(depths) - 1, max(0, math.floor((t_cap - CAMERA_LEAD_S) / ts)))
        return depths[k] + shift(t_cap)

    n = max(1, int(round(duration_s / ts)))
    rec: dict[str, list] = {
        k: [] for k in ("t", "true", "plant", "u", "ref", "est", "mode", "reason", "hold")
    }
    pending: list[tuple[float, int, TrackFrame]] = []  # (t_send, arrival order, frame)
    order = 0
    state, c_prev, started, t_ref0 = rest, plant.rest_current_mA, False, None
    align = cfg.central.align_wait_s
    clock = FrameClock(SENSORS, ts)

    def take() -> float:  # the next frame in, as central's loop takes it; its t_send
        f = heapq.heappop(pending)[2]
        clock.arrive(f.sensor, f.t_send, f.t_send)
        core.add(f)
        return f.t_send

    for k in range(n):
        t = CAMERA_LEAD_S + k * ts
        until = t + align  # the latest the tick may run (central.align_wait_s)
        for trk in trackers:
            for f in trk.frames_until(until, truth):
                heapq.heappush(pending, (f.t_send, order, f))
                order += 1
        while pending and pending[0][0] <= t:
            take()
        t_run = t if align == 0 or clock.ready(t, t, until) is not None else None
        while t_run is None and pending and pending[0][0] <= until:
            now = take()
            t_run = now if clock.ready(t, now, until) is not None else None
        tick = core.tick(until if t_run is None else t_run, t_grid=t)
        c = map_command(tick.u_mA, tick.mode, limits).signed_mA
        if tick.mode == "track" and not started:
            started, t_ref0 = True, t
        for key, v in (
            ("t", t),
            ("true", state.depth_mm + shift(t)),
            ("plant", state.depth_mm),
            ("u", c),
            ("ref", tick.ref_mm),
            ("est", tick.est_mm),
            ("mode", tick.mode),
            ("reason", tick.reason),
            ("hold", tick.beam_hold),
        ):
            rec[key].append(v)
        if started:
            state = plant.step(state, c_prev)
            c_prev = c
        depths.append(state.depth_mm)
    refit = core.refit_state()
    return Trace(
        t=np.array(rec["t"]),
        true_mm=np.array(rec["true"]),
        plant_mm=np.array(rec["plant"]),
        u_mA=np.array(rec["u"]),
        ref_mm=np.array(rec["ref"]),
        est_mm=np.array(rec["est"]),
        mode=tuple(rec["mode"]),
        reason=tuple(rec["reason"]),
        beam_hold=np.array(rec["hold"], dtype=bool),
        t_ref0=t_ref0,
        rest_mm=rest.depth_mm,
        limits_mm=plant.limits_mm,
        u_limits_mA=(limits.max_outlet_mA, limits.max_inlet_mA),
        model_gain=core.model_gain(),
        model_speed=core.model_speed(),
        shifts=None if refit is None else int(refit.shifts),
    )
