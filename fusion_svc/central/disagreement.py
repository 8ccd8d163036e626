"""Camera disagreement: sequential (CUSUM) tests that a camera's depth has shifted.

A camera that starts reading ``b`` mm long (a bias, a slipped mount, a depth-map glitch) must
raise ``beam_hold`` quickly, and a head motion, which both cameras see, must not. Two tests
run side by side on the raw depths the trackers accepted
(:func:`~fusion_svc.central.noise.accepted_measurement`), each with the camera's real noise
variance ``R̂`` (:class:`~fusion_svc.central.noise.NoiseEstimator`; the declared ``R`` is
3–5× too large and would blunt them). Both are Page's CUSUM for a shift of ``±δ``
(log-likelihood-ratio increments, Page 1954; Basseville & Nikiforov 1993, §2.2)::

    g⁺ ← min(g_max, max(0, g⁺ + (δ e − δ²/2) / v)),   g⁻ likewise with −e

**Difference test** (slow, blind to motion). At each tick, the new depths of both cameras
give ``e = z̄_a − z̄_b`` with ``v = R̂_a/n_a + R̂_b/n_b``: a motion moves both and cancels. It
flags at ``max(g⁺, g⁻) ≥ h``, but it cannot tell which camera is wrong, and each sample
carries only ``I = δ²/(2v)`` ≈ 0.53 nats per 0.048 s tick here (22.7 / 11.5 mm², 30 Hz).

**Cross test** (fast, names the camera). Each camera's depth against the *other* camera's
quiet track — a constant-velocity filter with a small process noise ``q_ref`` on that
camera's depths alone, so a bias in one camera does not leak into the reference it is tested
against::

    e_i = z_i − d̂_j(t_i),   v_i = R̂_i + P_j,dd(t_i)

Each ``z_i`` carries ``δ²/(2 R̂_i)`` nats (0.55 Xbox, 1.09 v2 per sample, against 0.37 per
pair for the difference), because the reference averages the other camera's noise down. That
gain rests on the head being still: a reference lags a head that moves, and the noisier
camera's reference lags more, so during a slow controlled approach the *other* camera's cross
test drifts as if it were biased. Four conditions together tell a bias in camera ``i`` (sign
``s``) from a motion:

1. ``g_i(s) ≥ h_fast`` — ``i`` disagrees with the other camera's reference;
2. ``i``'s depths jumped against its *own* reference within ``jump_window_s`` — each
   reference runs a CUSUM of its own camera's depths against itself, and at ``h_restart``
   (its camera moved: the head, or a bias) records the jump and restarts at the newest depth
   (the other camera's cross test restarts with it). A reference that lags a slow approach
   by a millimetre or two never gets there; a 5 mm bias does in ~0.4 s;
3. the other camera did not jump the same way in that window, and its cross statistic of
   sign ``s`` is below ``guard · h_fast`` (a quick head motion moves both);
4. the difference test agrees: its log-likelihood ratio for sign ``s`` summed since ``g_i(s)``
   last left 0 is at least ``h_confirm`` (the evidence has to come with this episode; the
   CUSUM's own level may be left from any earlier noise).

If both cameras qualify at once (an offset present from the start), none is named. A camera
is named only within ``name_window_s`` (2 s) of the flag going up. Who moved first shows in
the jumps, and they are recent only at the start of an episode. Later, each reference has
re-centred on its own camera's depths and both cross statistics sit at their caps, so the
first camera whose noise makes a jump would be named: a coin toss. Without this limit, 4 of
the 22 runs left unnamed 4 s after the onset of a lasting bias named the wrong camera in the
next 16 s (100 runs per camera, 30 s each, seed 777). With it, the beam stays held with both
cameras in the fusion, and the status says that they disagree without naming either. So too
for a bias that starts while the flag has already been up for more than 2 s: it is not
named. A
reference is used only once its depth variance ``P_dd`` is below ``settle_mm2`` (0.6 mm²:
2.6 s of v2 depths, 5 s of Xbox ones after a start or restart): its error is the same for
every sample tested against it, so a young, uncertain reference acts like a bias.

The flag (``beam_hold``) drops when, for ``release`` ticks in a row, the difference
statistic is below ``h/2`` and no camera is flagged by the cross test; the cap ``g_max = 2h``
bounds how long a bias that went away keeps the beam held.

What is possible: even a test that knows the true head depth, on the Xbox's depths
(22.7 mm²) for a 5 mm shift, flags in a median 0.43 s at 0.25 false alarms a minute and in
0.57 s at 0.017 a minute (CUSUM, h = 8 / 10), or 0.47 s at 0.017 a minute (a 0.5 s window
mean at the bias level; ``fusion-svc bench fusion`` computes these bounds,
:func:`fusion_svc.bench.disagreement.oracle_bound`). A 5 mm Xbox bias flagged within 0.5 s in
most runs therefore costs a false beam hold every few minutes whatever the test; the v2
(11.5 mm²) is about twice as easy (CUSUM h = 10: 0.27 s). With the settings here
(``h`` = 10, ``h_fast`` = 10, ``h_confirm`` = 4, ``h_restart`` = 6, 2 s jump window) the
bench measures a median delay of 0.66 s for a 5 mm Xbox bias (p90 1.33 s) and 0.49 s for the
v2 (p90 0.66 s), 20 runs each; the camera named at the first flag in 32 of 40 runs, rightly
every time. The other 8 were flagged first by the difference test, naming nobody. In one of
those 8 (Xbox run k = 4), the cross test named the unbiased v2 0.19 s later, inside the
naming window: a race that leaves the fusion with the biased camera alone (once in the 716
bias runs of ``docs/decisions.md`` §1d). Over 30 s of a lasting
bias (bench ``bias_outcome``, 20 runs per camera of their own), the fusion was left with the
other camera in 38 of 40 runs and with both in 2 (none named; the beam stays held); in none
with the biased camera alone, and in none was the beam on again (100 runs per camera of other
seeds, 199 scored: 183 right, 16 unnamed, none wrong). 1 false alarm in 40 min
of a static head, and flags in 13 of 168 30-s runs of raises, drifts, dropouts and controlled
approaches (the difference test alone: 3; about half of the 13 at rest, the rest within a few
seconds of a move's onset). The difference
test alone at the same false-alarm rate (``h`` = 9): 0.82 / 0.75 s. The cross test's price
is its four conditions: without the jump and confirmation conditions it was 0.58 / 0.49 s
but flagged (and named the wrong camera) in a third of slow approaches.

All of this is on the simulator's white noise. On the real cameras' recorded static-target
errors, which stay off for seconds (:mod:`fusion_svc.sysid.camera_noise`), the same test holds
the beam 2–3 times a minute with the head at rest (``recorded_noise`` in the bench JSON: 4 and
6 flags in 2 min, against none in 12 min of white noise), and the information limit moves by
an order of magnitude for the Xbox: under its fitted error model (a slow part of 6.09 mm²,
τ 1.0 s), a test that knows the true depth reaches one false alarm an hour only with a 10 s
window, at a median delay of 8 s for a 5 mm bias (its CUSUM at h = 10: 13 false alarms a
minute). The v2's slow part is small (0.77 mm², τ 2.3 s): there, the oracle's CUSUM at h = 30
still flags in 0.73 s at 0.03 false alarms a minute. A test for the real cameras has to model
their slow errors, and cannot be fast for a 5 mm shift of the Xbox: the window test of
:mod:`.disagreement_window` (``config/testbed.toml``) is one, at a median delay of ~8 s.

Samples of one camera with no new sample of the other wait at most ``max_age_s`` for the
difference test. The time offset between the cameras' samples (≤ ~17 ms) turns a head speed
``ḋ`` into a spurious difference ``ḋ·Δt`` (0.13 mm at the 10 mm raise's peak 7.5 mm/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config import SENSORS
from ..wire import TrackFrame
from .noise import NoiseEstimator, accepted_measurement

__all__ = ["Disagreement", "QuietTrack", "CusumDisagreement"]

#: the rate variance a reference starts with, (mm/s)²: a head at rest moves ≪ 10 mm/s
_V0 = 100.0


@dataclass(frozen=True, slots=True)
class Disagreement:
    """One tick of the tests.

    statistic : float, the difference test's ``max(g⁺, g⁻)`` (log-likelihood ratio, nats)
    threshold : float, its ``h``
    flagged : bool, the flag (raised by either test, released as in the module docstring)
    diff_mm : float, mm, a smoothed difference ``z_a − z_b`` for messages (nan before any)
    fast_statistic : float, the largest cross-test statistic (nats; 0 when it is off)
    suspect : the camera the cross test named while the flag is up, else None
    """

    statistic: float
    threshold: float
    flagged: bool
    diff_mm: float
    fast_statistic: float = 0.0
    suspect: str | None = None


class QuietTrack:
    """A quiet-head filter on one camera's depths: constant velocity, continuous white-noise
    acceleration of density ``q`` (mm²/s³), state ``[d mm, ḋ mm/s]``. Plain floats (one
    update per camera frame; the bench runs hours of them)::

        x⁻ = F x,  P⁻ = F P Fᵀ + q [[Δt³/3, Δt²/2], [Δt²/2, Δt]],  F = [[1, Δt], [0, 1]]
        K = P⁻ Hᵀ / (P⁻_dd + R),  x = x⁻ + K (z − d⁻),  P = (I − K H) P⁻
    """

    __slots__ = ("t", "d", "v", "pdd", "pdv", "pvv")

    def __init__(self, t: float, z: float, R: float) -> None:
        self.t = float(t)
        self.d, self.v = float(z), 0.0
        self.pdd, self.pdv, self.pvv = float(R), 0.0, _V0

    def predict(self, t: float, q: float) -> tuple[float, float, float, float, float]:
        """``(d, ḋ, P_dd, P_dḋ, P_ḋḋ)`` at ``t`` (no earlier than the last update)."""
        dt = max(0.0, t - self.t)
        dt2 = dt * dt
        return (self.d + dt * self.v, self.v,
                self.pdd + 2.0 * dt * self.pdv + dt2 * self.pvv + q * dt2 * dt / 3.0,
                self.pdv + dt * self.pvv + q * dt2 / 2.0,
                self.pvv + q * dt)

    def update(self, t: float, z: float, R: float, q: float) -> None:
        """Fold in depth ``z`` (mm, variance ``R`` mm²) captured at ``t``."""
        d, v, a, b, c = self.predict(t, q)
        S = a + R
        kd, kv = a / S, b / S
        nu = z - d
        self.d, self.v = d + kd * nu, v + kv * nu
        self.pdd, self.pdv, self.pvv = a - kd * a, b - kd * b, c - kv * b
        self.t = max(self.t, t)


class CusumDisagreement:
    """The difference and cross CUSUM tests of two cameras; see the module docstring.

    Parameters
    ----------
    sensors : the two sensors, difference ``a − b`` in sorted order
    bias_mm : float, mm, the shift ``δ`` the tests are tuned for (> 0)
    h : float, nats, the difference test's threshold (> 0)
    h_fast : float, nats, the cross test's threshold (0: no cross test)
    h_confirm : float, nats, what the difference test must show for a cross-test flag
    q_ref : float, mm²/s³, process noise density of the references
    settle_mm2 : float, mm², a reference is tested against (and tests its own camera) once
        its depth variance is below this
    guard : float, the other camera's same-sign cross statistic must stay below
        ``guard · h_fast`` (a common motion moves both)
    h_restart : float, nats, a reference whose own camera's depths have shifted this much
        (its own CUSUM) records a jump and restarts (> 0: the cross test needs the jumps)
    jump_window_s : float, s, how recent a jump must be to count (> 0)
    name_window_s : float, s, a camera is named only this soon after the flag went up
        (≥ 0; see the module docstring)
    release : int, ticks below ``h/2`` before the flag drops (≥ 1)
    max_age_s : float, s, how long an unpaired sample waits for the other sensor
    noise_q, noise_window_s : the :class:`NoiseEstimator` settings
    """

    #: what central's beam-hold reason calls the statistic, and the status file the test
    label = "CUSUM"
    name = "cusum"

    def __init__(self, sensors: tuple[str, str] = SENSORS, *, bias_mm: float = 5.0,
                 h: float = 10.0, h_fast: float = 10.0, h_confirm: float = 4.0,
                 q_ref: float = 0.005, settle_mm2: float = 0.6, guard: float = 0.5,
                 h_restart: float = 6.0, jump_window_s: float = 2.0,
                 name_window_s: float = 2.0, release: int = 10,
                 max_age_s: float = 0.1, noise_q: float = 0.05,
                 noise_window_s: float = 30.0) -> None:
        if not (bias_mm > 0 and h > 0 and release >= 1 and max_age_s > 0):
            raise ValueError(f"CUSUM: expected bias_mm > 0, h > 0, release >= 1, max_age_s > 0;"
                             f" found {bias_mm!r}, {h!r}, {release!r}, {max_age_s!r}")
        if not (h_fast >= 0 and h_confirm >= 0 and q_ref > 0 and settle_mm2 > 0
                and 0 <= guard <= 1 and h_restart > 0 and jump_window_s > 0
                and name_window_s >= 0):
            raise ValueError(f"CUSUM cross test: expected h_fast >= 0, h_confirm >= 0, "
                             f"q_ref > 0, settle_mm2 > 0, 0 <= guard <= 1, h_restart > 0, "
                             f"jump_window_s > 0, name_window_s >= 0; found {h_fast!r}, "
                             f"{h_confirm!r}, {q_ref!r}, {settle_mm2!r}, {guard!r}, "
                             f"{h_restart!r}, {jump_window_s!r}, {name_window_s!r}")
        self.a, self.b = sorted(sensors)
        self.delta, self.threshold = float(bias_mm), float(h)
        self.h_fast, self.h_confirm = float(h_fast), float(h_confirm)
        self.q_ref, self.settle_mm2, self.guard = float(q_ref), float(settle_mm2), float(guard)
        self.h_restart, self.jump_window_s = float(h_restart), float(jump_window_s)
        self.g_own: dict[str, list[float]] = {self.a: [0.0, 0.0], self.b: [0.0, 0.0]}
        #: when each camera's depths last jumped against its own reference, per sign
        self.jumped: dict[str, list[float]] = {self.a: [-math.inf, -math.inf],
                                               self.b: [-math.inf, -math.inf]}
        self.t_last = -math.inf
        self.name_window_s = float(name_window_s)
        self.release, self.max_age_s = int(release), float(max_age_s)
        #: when the flag now up went up (None while it is down)
        self.t_up: float | None = None
        self.noise = NoiseEstimator(q=noise_q, window_s=noise_window_s)
        self.flagged = False
        self.suspect: str | None = None
        self.g_pos = self.g_neg = 0.0
        self.diff_mm = math.nan
        self._below = 0
        self._new: dict[str, list[tuple[float, float]]] = {self.a: [], self.b: []}
        self._t_newest: dict[str, float] = {}
        self._cross_new: list[tuple[float, str, float]] = []
        self.refs: dict[str, QuietTrack] = {}
        self.g_cross: dict[str, list[float]] = {self.a: [0.0, 0.0], self.b: [0.0, 0.0]}
        #: the difference test's LLR since each cross statistic last left 0 (same sign)
        self.a_diff: dict[str, list[float]] = {self.a: [0.0, 0.0], self.b: [0.0, 0.0]}

    @property
    def statistic(self) -> float:
        """The difference test's ``max(g⁺, g⁻)``."""
        return max(self.g_pos, self.g_neg)

    @property
    def fast_statistic(self) -> float:
        """The largest cross-test statistic."""
        return max(max(g) for g in self.g_cross.values())

    def add(self, frame: TrackFrame) -> None:
        """Take one track frame (arrival order); late ones are ignored."""
        s = frame.sensor
        if s not in self._new or frame.t_capture <= self._t_newest.get(s, -math.inf):
            return
        self._t_newest[s] = frame.t_capture
        self.noise.add(frame)
        z = accepted_measurement(frame)
        if z is not None and math.isfinite(z):   # the wire rejects NaN; a direct caller may not
            self._new[s].append((frame.t_capture, z))
            if self.h_fast > 0:
                self._cross_new.append((frame.t_capture, s, z))

    def reset(self) -> None:
        """Forget the sums, the references, the pending samples and the flag (a sensor left
        the fusion)."""
        self.g_pos = self.g_neg = 0.0
        self.flagged, self.suspect, self._below, self.t_up = False, None, 0, None
        for q in self._new.values():
            q.clear()
        self._cross_new.clear()
        self.refs.clear()
        self.g_cross = {self.a: [0.0, 0.0], self.b: [0.0, 0.0]}
        self.a_diff = {self.a: [0.0, 0.0], self.b: [0.0, 0.0]}
        self.g_own = {self.a: [0.0, 0.0], self.b: [0.0, 0.0]}
        self.jumped = {self.a: [-math.inf, -math.inf], self.b: [-math.inf, -math.inf]}

    def _other(self, s: str) -> str:
        return self.b if s == self.a else self.a

    def _page(self, g: list[float], ref: QuietTrack, t: float, z: float, R: float,
              cap: float) -> None:
        """One depth ``z`` (variance ``R``) into the two-sided sums ``g`` of a test against
        ``ref``: ``e = z − d̂(t)``, ``v = P_dd(t) + R`` (module docstring)."""
        d, _, pdd, _, _ = ref.predict(t, self.q_ref)
        e, v = z - d, pdd + R
        half = 0.5 * self.delta * self.delta
        g[0] = min(cap, max(0.0, g[0] + (self.delta * e - half) / v))
        g[1] = min(cap, max(0.0, g[1] + (-self.delta * e - half) / v))

    def _cross(self) -> None:
        """Each new depth against the other camera's reference, then into its own."""
        for t, s, z in sorted(self._cross_new):
            R = self.noise.R(s)
            ref = self.refs.get(self._other(s))
            if ref is not None and ref.pdd <= self.settle_mm2:
                self._page(self.g_cross[s], ref, t, z, R, 2.0 * self.h_fast)
            own = self.refs.get(s)
            if own is None:
                self.refs[s] = QuietTrack(t, z, R)
                continue
            if own.pdd <= self.settle_mm2:
                g = self.g_own[s]
                self._page(g, own, t, z, R, math.inf)
                if max(g) >= self.h_restart:
                    self.jumped[s][0 if g[0] >= g[1] else 1] = t
                    self.refs[s] = QuietTrack(t, z, R)
                    self.g_own[s] = [0.0, 0.0]
                    self.g_cross[self._other(s)] = [0.0, 0.0]
                    continue
            own.update(t, z, R, self.q_ref)
        self._cross_new.clear()

    def _cross_suspect(self) -> tuple[bool, str | None]:
        """(a camera is flagged by the cross test, the camera named or None if both)."""
        if self.h_fast <= 0:
            return False, None
        named = set()
        for s, o in ((self.a, self.b), (self.b, self.a)):
            for k, sign in ((0, 1.0), (1, -1.0)):
                # the difference a − b moves with a's shift, against b's
                if (self.g_cross[s][k] >= self.h_fast
                        and self.t_last - self.jumped[s][k] <= self.jump_window_s
                        and self.t_last - self.jumped[o][k] > self.jump_window_s
                        and self.g_cross[o][k] < self.guard * self.h_fast
                        and self.a_diff[s][k] >= self.h_confirm):
                    named.add(s)
        if not named:
            return False, None
        return True, named.pop() if len(named) == 1 else None

    def _difference(self, t: float) -> tuple[float, float] | None:
        for q in self._new.values():
            while q and t - q[0][0] > self.max_age_s:
                q.pop(0)
        na, nb = self._new[self.a], self._new[self.b]
        if not (na and nb):
            return None
        za = sum(z for _, z in na) / len(na)
        zb = sum(z for _, z in nb) / len(nb)
        v = self.noise.R(self.a) / len(na) + self.noise.R(self.b) / len(nb)
        d = za - zb
        na.clear()
        nb.clear()
        cap = 2.0 * self.threshold
        half = 0.5 * self.delta * self.delta
        up, down = (self.delta * d - half) / v, (-self.delta * d - half) / v
        self.g_pos = min(cap, max(0.0, self.g_pos + up))
        self.g_neg = min(cap, max(0.0, self.g_neg + down))
        self.diff_mm = d if math.isnan(self.diff_mm) else self.diff_mm + 0.1 * (
            d - self.diff_mm)
        return up, down

    def _confirm(self, inc: tuple[float, float] | None) -> None:
        """Add the difference test's increments to each running cross statistic's sum (a
        shift of ``a`` moves ``a − b`` its way, a shift of ``b`` the other way); a cross
        statistic back at 0 starts its sum again."""
        for s in (self.a, self.b):
            for k in (0, 1):
                if self.g_cross[s][k] <= 0.0:
                    self.a_diff[s][k] = 0.0
                elif inc is not None:
                    self.a_diff[s][k] += inc[k if s == self.a else 1 - k]

    def update(self, t: float) -> Disagreement:
        """One control tick at ``t`` (s): fold in the new samples, test."""
        self.t_last = t
        if self.h_fast > 0:
            self._cross()
        inc = self._difference(t)
        if self.h_fast > 0:
            self._confirm(inc)
        fast, named = self._cross_suspect()
        stat = self.statistic
        if fast or stat >= self.threshold:
            if not self.flagged:
                self.t_up = t
            # latched: the first camera named keeps the blame; and only early in the episode
            # (module docstring: later, who moved first can no longer be told)
            if fast and self.suspect is None and t - self.t_up <= self.name_window_s:
                self.suspect = named
            self.flagged, self._below = True, 0
        elif self.flagged:
            self._below = self._below + 1 if stat < 0.5 * self.threshold else 0
            if self._below >= self.release:
                self.flagged, self.suspect, self.t_up = False, None, None
        return Disagreement(stat, self.threshold, self.flagged, self.diff_mm,
                            self.fast_statistic, self.suspect if self.flagged else None)
