"""The simulated runs of ``fusion-svc bench fusion``: scenarios and the two simulated trackers.

No processes: the two local trackers are simulated with the trackers' own filter
(:mod:`fusion_svc.motion` constant-velocity model, σ_a² = 2000 mm²/s⁴, R = 70 mm² for
``xbox360`` and 60 mm² for ``kinect_v2``), each camera at 30 Hz with capture jitter
(N(0, 3 ms)) and a random phase, measuring the true depth plus the real cameras' static-target
noise (22.7 mm² Xbox, 11.5 mm² v2). Each frame reaches central 10–30 ms after capture
(detection time), so frames arrive out of capture order across cameras. One camera and its
tracker is a :class:`SimTracker`, run capture by capture (the control bench runs it in the
closed loop, on the depth the simulated plant makes); :func:`simulate_frames` runs two over a
scenario.

Scenarios (30 s each, the event at 10 s): ``static`` head at 700 mm; ``raise`` the demo's
commanded 10 mm raise as the closed loop makes it (:class:`ClosedLoopRaise`: the published LQG
on the simulated bladder: slow, with an overshoot, still settling at the end of the run);
``step`` a 10 mm move in 2 s (minimum jerk: faster than the bladder
can move the head, a patient's own move); ``drift`` 0.3 mm/s; ``dropout`` the v2 tracker dies
for 5 s and restarts (new filter, ``seq`` from 0); ``bias`` the Xbox reads 5 mm long from 10 s
on. Beside them, ``matched`` (20 s): truth drawn from the filters' own motion model and noise
at the filters' R — the one case where NEES can be judged against a known-right model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Mapping

import numpy as np

from .. import motion
from ..wire import TrackFrame

__all__ = [
    "Q",
    "R_FILTER",
    "NOISE_VAR",
    "TS",
    "Scenario",
    "ClosedLoopRaise",
    "SCENARIOS",
    "static_truth",
    "matched_scenario",
    "SimTracker",
    "simulate_frames",
]

Q = 2000.0
R_FILTER = {"xbox360": 70.0, "kinect_v2": 60.0}
NOISE_VAR = {"xbox360": 22.7, "kinect_v2": 11.5}
TS = 0.048
_GATE_NIS = 25.0  # the trackers' innovation gate (TrackerConfig.gate_nis)


def _min_jerk(t: float, t0: float, T: float, amp: float) -> tuple[float, float]:
    """Minimum-jerk move of ``amp`` mm from ``t0`` over ``T`` s: (offset mm, rate mm/s)."""
    s = min(max((t - t0) / T, 0.0), 1.0)
    pos = amp * (10 * s**3 - 15 * s**4 + 6 * s**5)
    vel = amp * (30 * s**2 - 60 * s**3 + 30 * s**4) / T if 0.0 < s < 1.0 else 0.0
    return pos, vel


@dataclass(frozen=True, slots=True)
class Scenario:
    """A simulated run: ``truth(t) -> (d mm, ḋ mm/s)``; optional dropout and bias."""

    name: str
    truth: Callable[[float], tuple[float, float]]
    duration_s: float = 30.0
    dropout: tuple[str, float, float] | None = None  # sensor, from s, to s
    bias: tuple[str, float, float] | None = None  # sensor, from s, mm
    noise: str = "camera"  # camera: the real cameras' noise; filter: the filters' R


def static_truth(t: float) -> tuple[float, float]:
    """A head at rest at 700 mm: ``(d mm, ḋ mm/s)`` at any ``t`` (s)."""
    return 700.0, 0.0


def _step(t: float) -> tuple[float, float]:
    p, v = _min_jerk(t, 10.0, 2.0, -10.0)
    return 700.0 + p, v


def _drift(t: float) -> tuple[float, float]:
    return 700.0 + 0.3 * t, 0.3


def matched_scenario(
    seed: int, *, duration_s: float = 20.0, block_s: float = 1 / 30, dt: float = 1 / 3000
) -> Scenario:
    """Truth drawn from the filters' own model and, in :func:`simulate_frames`, noise at the
    filters' R: the case where the models are (nearly) right and ``centralized`` optimal, a
    consistency check of NEES. The model is the discrete white-noise acceleration one: an
    acceleration constant over each ``block_s`` (the cameras' period), of variance σ_a² = 2000
    (exact only for a filter whose steps coincide with the blocks; the jittered captures do
    not quite)."""
    rng = np.random.default_rng(seed)
    n = int(duration_s / dt) + 2
    per_block = int(round(block_s / dt))
    acc = np.repeat(math.sqrt(Q) * rng.standard_normal(n // per_block + 1), per_block)[:n]
    vel = np.concatenate([[0.0], np.cumsum(acc[:-1] * dt)])
    pos = 700.0 + np.concatenate([[0.0], np.cumsum((vel[:-1] + 0.5 * acc[:-1] * dt) * dt)])

    def truth(t: float) -> tuple[float, float]:
        k = min(n - 1, max(0, int(round(t / dt))))
        return float(pos[k]), float(vel[k])

    return Scenario("matched", truth, duration_s=duration_s, noise="filter")


class ClosedLoopRaise:
    """Truth of a commanded raise: the published LQG (:class:`~fusion_svc.central.control.lqg.
    LQGController`, default settings) drives the simulated bladder
    (:class:`~fusion_svc.sim.plant.BladderPlant`, default valve and operating point 700 mm at
    100 mA) from rest, with the reference ``offset_mm`` away from ``at_s`` on, as in the demo.
    The controller is fed the true depth (its gain is < 0.01 mA per 10 mm, so the command is
    the feed-forward of the reference and the same for every fusion method). The plant's
    samples (period ``TS``) are joined linearly: ``(d, ḋ)`` at any time.

    Parameters
    ----------
    at_s : float, s, when the reference moves
    offset_mm : float, mm, how far (negative: closer to the camera, a raise)
    duration_s : float, s, how long the plant is run (held at rest beyond it)
    """

    def __init__(
        self, *, at_s: float = 10.0, offset_mm: float = -10.0, duration_s: float = 30.0
    ) -> None:
        self.at_s, self.offset_mm, self.duration_s = at_s, offset_mm, duration_s

    @cached_property
    def depths(self) -> np.ndarray:
        from ..central.control.lqg import LQGController
        from ..sim.plant import BladderPlant

        plant, lqg = BladderPlant(), LQGController()
        s, st = plant.rest_state(), lqg.initial_state()
        ref0 = s.depth_mm
        out = []
        for k in range(int(self.duration_s / TS) + 2):
            ref = ref0 + (self.offset_mm if k * TS >= self.at_s else 0.0)
            o = lqg.step(st, s.depth_mm, ref)
            st = o.state
            out.append(s.depth_mm)
            s = plant.step(s, o.u_mA)
        return np.array(out)

    def __call__(self, t: float) -> tuple[float, float]:
        d = self.depths
        x = t / TS
        if not 0.0 <= x <= len(d) - 1:  # held at rest beyond the ends
            return float(d[0] if x < 0 else d[-1]), 0.0
        k = min(int(x), len(d) - 2)
        return float(d[k] + (d[k + 1] - d[k]) * (x - k)), float((d[k + 1] - d[k]) / TS)


SCENARIOS = (
    Scenario("static", static_truth),
    Scenario("raise", ClosedLoopRaise()),
    Scenario("step", _step),
    Scenario("drift", _drift),
    Scenario("dropout", static_truth, dropout=("kinect_v2", 10.0, 15.0)),
    Scenario("bias", static_truth, bias=("xbox360", 10.0, 5.0)),
)


class SimTracker:
    """One simulated camera and its local tracker, run online: capture after capture.

    The camera captures at 30 Hz from a random phase in ``[0, 1/30)`` s, each period jittered
    by N(0, 3 ms) (at least 20 ms), and measures ``z = d + n`` (``d`` the true depth at the
    capture time, mm; ``n`` white noise of standard deviation ``noise_sd`` mm, or the next
    value of ``noise_seq``). The tracker's filter is the trackers' own (:mod:`fusion_svc.motion`
    constant velocity, σ_a² = ``Q``, measurement variance ``R_FILTER[sensor]``), started at the
    first measurement with ``P = diag(R, 1000)``; like the real trackers (``tracker.gate_nis``
    25) it leaves out a measurement more than 5σ from its prediction (the frame's ``K`` is then
    None). Each frame is sent 10–30 ms after its capture (detection time).

    Random draws, in this order, all from ``rng``: the phase at construction; per capture the
    noise (drawn even when ``noise_seq`` replaces it), the send delay, the next period's jitter.

    Parameters
    ----------
    sensor : camera name (``xbox360`` | ``kinect_v2``)
    rng : the generator the draws come from (shared or not: the caller decides)
    noise_sd : float, mm, standard deviation of the white measurement noise
    noise_seq : (n,) array or None, mm, measurement errors to use instead, one per capture; the
        tracker stops sending when it runs out
    bias : (from_s, mm) or None, the camera reads ``mm`` long from ``from_s`` s on
    dropout : (from_s, to_s) or None, the tracker is dead over ``[from_s, to_s)`` and restarts
        after it with a new filter, ``seq`` from 0
    """

    def __init__(
        self,
        sensor: str,
        rng: np.random.Generator,
        *,
        noise_sd: float,
        noise_seq: np.ndarray | None = None,
        bias: tuple[float, float] | None = None,
        dropout: tuple[float, float] | None = None,
    ) -> None:
        self.sensor = sensor
        self.R = R_FILTER[sensor]
        self.rng = rng
        self.noise_sd = noise_sd
        self.noise_seq = noise_seq
        self.bias = bias
        self.dropout = dropout
        self.t_next = float(rng.uniform(0.0, 1 / 30))  # s, the next capture
        self.done = False  # the noise series ran out
        self._x: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._t_prev = 0.0
        self._seq = 0
        self._k_noise = 0

    def frames_until(self, t_end: float, truth: Callable[[float], float]) -> list[TrackFrame]:
        """The frames of every capture before ``t_end`` (s) not yet made, in capture order.

        ``truth(t)`` is the true depth (mm) at capture time ``t`` (s); it is called once per
        capture, in time order."""
        out = []
        while not self.done and self.t_next < t_end:
            frame = self.capture(truth)
            if frame is not None:
                out.append(frame)
        return out

    def capture(self, truth: Callable[[float], float]) -> TrackFrame | None:
        """Capture at :attr:`t_next`, update the filter and advance :attr:`t_next`; the frame,
        or None (the tracker is dead, or its noise series ran out: then :attr:`done`)."""
        t = self.t_next
        if self.dropout and self.dropout[0] <= t < self.dropout[1]:
            self._x = None  # the tracker is dead; it restarts with a new filter
            self._seq = 0
            self.t_next = t + 1 / 30
            return None
        d = truth(t)
        if self.bias and t >= self.bias[0]:
            d += self.bias[1]
        n = self.noise_sd * self.rng.standard_normal()
        if self.noise_seq is not None:
            if self._k_noise >= len(self.noise_seq):
                self.done = True
                return None
            n, self._k_noise = float(self.noise_seq[self._k_noise]), self._k_noise + 1
        z = d + n
        R = self.R
        if self._x is None:
            x, P, K = np.array([z, 0.0]), np.diag([R, 1000.0]), None
        else:
            x, P = motion.predict(self._x, self._P, t - self._t_prev, Q)
            S = P[0, 0] + R
            K = None
            if (z - x[0]) ** 2 <= _GATE_NIS * S:
                K = P[:, 0] / S
                x = x + K * (z - x[0])
                P = P - np.outer(K, P[0, :])
                P = 0.5 * (P + P.T)
        self._x, self._P = x, P
        frame = TrackFrame(
            src=f"tracker.{self.sensor}",
            seq=self._seq,
            t_send=t + self.rng.uniform(0.010, 0.030),
            sensor=self.sensor,
            t_capture=t,
            x=(float(x[0]), float(x[1])),
            P=((float(P[0, 0]), float(P[0, 1])), (float(P[1, 0]), float(P[1, 1]))),
            z=float(z),
            R=R,
            K=None if K is None else (float(K[0]), float(K[1])),
            state="tracking",
            face=None,
            fps=30.0,
            detector="cpu",
        )
        self._seq += 1
        self._t_prev = t
        self.t_next = t + max(0.02, 1 / 30 + 0.003 * self.rng.standard_normal())
        return frame


def simulate_frames(
    sc: Scenario, *, seed: int, noise_seq: Mapping[str, np.ndarray] | None = None
) -> list[TrackFrame]:
    """The two simulated trackers' frames (:class:`SimTracker`), in arrival (``t_send``) order.

    ``noise_seq`` gives a sensor's measurement errors (mm, one per frame, in order) instead of
    white noise: a recorded error series (:mod:`fusion_svc.bench.recorded_noise`); a sensor
    whose series runs out stops sending. One generator seeded with ``seed`` serves both
    trackers, the Xbox's whole run first."""
    rng = np.random.default_rng(seed)
    frames: list[TrackFrame] = []
    for sensor in ("xbox360", "kinect_v2"):
        tracker = SimTracker(
            sensor,
            rng,
            noise_sd=math.sqrt(NOISE_VAR[sensor] if sc.noise == "camera" else R_FILTER[sensor]),
            noise_seq=None if noise_seq is None else noise_seq.get(sensor),
            bias=sc.bias[1:] if sc.bias and sc.bias[0] == sensor else None,
            dropout=sc.dropout[1:] if sc.dropout and sc.dropout[0] == sensor else None,
        )
        frames += tracker.frames_until(sc.duration_s, lambda t: sc.truth(t)[0])
    frames.sort(key=lambda f: f.t_send)
    return frames
