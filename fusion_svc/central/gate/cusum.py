"""Camera disagreement for white camera noise: sequential (CUSUM) tests that a camera shifted.

A camera that starts reading ``b`` mm long (a bias, a slipped mount, a depth-map glitch) must
raise ``beam_hold`` quickly, and a head motion, which both cameras see, must not. Two tests
run side by side on the raw depths the trackers accepted
(:func:`~fusion_svc.central.fusion.noise.accepted_measurement`), each with the camera's real
noise variance ``R̂`` (:class:`~fusion_svc.central.fusion.noise.NoiseEstimator`; the declared
``R`` is several times too large and would blunt them). Both are Page's CUSUM for a shift of
``±δ`` (log-likelihood-ratio increments, Page 1954; Basseville & Nikiforov 1993, §2.2)::

    g⁺ ← min(g_max, max(0, g⁺ + (δ e − δ²/2) / v)),   g⁻ likewise with −e

**Difference test** (slow, blind to motion). At each tick, the new depths of both cameras
give ``e = z̄_a − z̄_b`` with ``v = R̂_a/n_a + R̂_b/n_b``: a motion moves both and cancels. It
flags at ``max(g⁺, g⁻) ≥ h``, but it cannot tell which camera is wrong, and each pair of
samples carries only ``I = δ²/(2v)`` nats.

**Cross test** (fast, names the camera). Each camera's depth against the *other* camera's
quiet track — a constant-velocity filter with a small process noise ``q_ref`` on that
camera's depths alone, so a bias in one camera does not leak into the reference it is tested
against::

    e_i = z_i − d̂_j(t_i),   v_i = R̂_i + P_j,dd(t_i)

Each ``z_i`` carries ``δ²/(2 R̂_i)`` nats, more than a pair does for the difference, because
the reference averages the other camera's noise down. That gain rests on the head being
still: a reference lags a head that moves, and the noisier camera's reference lags more, so
during a slow controlled approach the *other* camera's cross test drifts as if it were
biased. Four conditions together tell a bias in camera ``i`` (sign ``s``) from a motion:

1. ``g_i(s) ≥ h_fast`` — ``i`` disagrees with the other camera's reference;
2. ``i``'s depths jumped against its *own* reference within ``jump_window_s`` — each
   reference runs a CUSUM of its own camera's depths against itself, and at ``h_restart``
   (its camera moved: the head, or a bias) records the jump and restarts at the newest depth
   (the other camera's cross test restarts with it). A reference that lags a slow approach
   by a millimetre or two never gets there; a bias of ``δ`` does within a fraction of a
   second;
3. the other camera did not jump the same way in that window, and its cross statistic of
   sign ``s`` is below ``guard · h_fast`` (a quick head motion moves both);
4. the difference test agrees: its log-likelihood ratio for sign ``s`` summed since ``g_i(s)``
   last left 0 is at least ``h_confirm`` (the evidence has to come with this episode; the
   CUSUM's own level may be left from any earlier noise).

If both cameras qualify at once (an offset present from the start), none is named. A camera
is named only within ``name_window_s`` of the flag going up. Who moved first shows in the
jumps, and they are recent only at the start of an episode. Later, each reference has
re-centred on its own camera's depths and both cross statistics sit at their caps, so the
first camera whose noise makes a jump would be named: a coin toss that can leave the fusion
with the biased camera alone. With the limit, the beam stays held with both cameras in the
fusion, and the status says that they disagree without naming either; so too for a bias that
starts while the flag has already been up for longer than the window. A reference is used
only once its depth variance ``P_dd`` is below ``settle_mm2``: its error is the same for every
sample tested against it, so a young, uncertain reference acts like a bias.

The flag (``beam_hold``) drops when, for ``release`` ticks in a row, the difference
statistic is below ``h/2`` and no camera is flagged by the cross test; the cap ``g_max = 2h``
bounds how long a bias that went away keeps the beam held.

What is possible, how fast these tests flag, how often they flag nothing, and what they do on
the real cameras' noise (which is not white: there, the window test of :mod:`.window` is the
one to use) are ``fusion-svc bench fusion``'s figures (``docs/results/fusion.md``, the
disagreement and recorded-noise sections; the decisions taken on them in
``docs/decisions.md``).

Samples of one camera with no new sample of the other wait at most ``max_age_s`` for the
difference test. The time offset ``Δt`` between the cameras' samples turns a head speed
``ḋ`` into a spurious difference ``ḋ·Δt``.
"""

from __future__ import annotations

import math

from ...config import SENSORS
from ...wire import TrackFrame
from ..fusion.base import NewestFrames
from ..fusion.noise import NoiseEstimator, accepted_measurement
from .base import Disagreement
from .quiet_track import QuietTrack

__all__ = ["CusumDisagreement"]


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

    def __init__(
        self,
        sensors: tuple[str, str] = SENSORS,
        *,
        bias_mm: float = 5.0,
        h: float = 10.0,
        h_fast: float = 10.0,
        h_confirm: float = 4.0,
        q_ref: float = 0.005,
        settle_mm2: float = 0.6,
        guard: float = 0.5,
        h_restart: float = 6.0,
        jump_window_s: float = 2.0,
        name_window_s: float = 2.0,
        release: int = 10,
        max_age_s: float = 0.1,
        noise_q: float = 0.05,
        noise_window_s: float = 30.0,
    ) -> None:
        if not (bias_mm > 0 and h > 0 and release >= 1 and max_age_s > 0):
            raise ValueError(
                f"CUSUM: expected bias_mm > 0, h > 0, release >= 1, max_age_s > 0;"
                f" found {bias_mm!r}, {h!r}, {release!r}, {max_age_s!r}"
            )
        if not (
            h_fast >= 0
            and h_confirm >= 0
            and q_ref > 0
            and settle_mm2 > 0
            and 0 <= guard <= 1
            and h_restart > 0
            and jump_window_s > 0
            and name_window_s >= 0
        ):
            raise ValueError(
                f"CUSUM cross test: expected h_fast >= 0, h_confirm >= 0, "
                f"q_ref > 0, settle_mm2 > 0, 0 <= guard <= 1, h_restart > 0, "
                f"jump_window_s > 0, name_window_s >= 0; found {h_fast!r}, "
                f"{h_confirm!r}, {q_ref!r}, {settle_mm2!r}, {guard!r}, "
                f"{h_restart!r}, {jump_window_s!r}, {name_window_s!r}"
            )
        self.a, self.b = sorted(sensors)
        self.delta, self.threshold = float(bias_mm), float(h)
        self.h_fast, self.h_confirm = float(h_fast), float(h_confirm)
        self.q_ref, self.settle_mm2, self.guard = float(q_ref), float(settle_mm2), float(guard)
        self.h_restart, self.jump_window_s = float(h_restart), float(jump_window_s)
        self.g_own: dict[str, list[float]] = {self.a: [0.0, 0.0], self.b: [0.0, 0.0]}
        #: when each camera's depths last jumped against its own reference, per sign
        self.jumped: dict[str, list[float]] = {
            self.a: [-math.inf, -math.inf],
            self.b: [-math.inf, -math.inf],
        }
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
        self._frames = NewestFrames()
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
        if s not in self._new or not self._frames.add(frame):
            return
        self.noise.add(frame)
        z = accepted_measurement(frame)
        if z is not None and math.isfinite(z):  # the wire rejects NaN; a direct caller may not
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

    def _page(
        self, g: list[float], ref: QuietTrack, t: float, z: float, R: float, cap: float
    ) -> None:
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
            for k in (0, 1):  # sign + (k = 0) and − (k = 1)
                # the difference a − b moves with a's shift, against b's
                if (
                    self.g_cross[s][k] >= self.h_fast
                    and self.t_last - self.jumped[s][k] <= self.jump_window_s
                    and self.t_last - self.jumped[o][k] > self.jump_window_s
                    and self.g_cross[o][k] < self.guard * self.h_fast
                    and self.a_diff[s][k] >= self.h_confirm
                ):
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
        self.diff_mm = d if math.isnan(self.diff_mm) else self.diff_mm + 0.1 * (d - self.diff_mm)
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
        return Disagreement(
            stat,
            self.threshold,
            self.flagged,
            self.diff_mm,
            self.fast_statistic if self.h_fast > 0 else None,
            self.suspect if self.flagged else None,
        )
