"""Camera disagreement: a sequential (CUSUM) test on the difference of the raw depths.

A camera that starts reading ``b`` mm long (a bias, a slipped mount, a depth-map glitch)
shifts the difference of the two cameras' depths by ``b``; a head motion moves both and
cancels. At each control tick, the measurements the trackers accepted since the last tick
(:func:`~fusion_svc.central.noise.accepted_measurement`) give one difference sample::

    d = z̄_a − z̄_b,    v = R̂_a / n_a + R̂_b / n_b       (mm, mm²)

``z̄_i`` the mean of sensor ``i``'s ``n_i`` new depths and ``R̂_i`` its real noise variance
(:class:`~fusion_svc.central.noise.NoiseEstimator`; the trackers' declared ``R`` is 3–5× too
large and would blunt the test). Under "no bias" ``d ~ 𝒩(0, v)``, independent from tick to
tick (each depth is used once). Page's two-sided CUSUM for a shift of ``±δ`` (log-likelihood
ratio increments, Page 1954; Basseville & Nikiforov 1993, §2.2)::

    g⁺ ← min(g_max, max(0, g⁺ + (δ d − δ²/2) / v))
    g⁻ ← min(g_max, max(0, g⁻ + (−δ d − δ²/2) / v))
    flag when max(g⁺, g⁻) ≥ h;   g_max = 2h

The flag (``beam_hold``) drops when ``max(g⁺, g⁻) < h/2`` for ``release`` ticks in a row; the
cap ``g_max`` bounds how long a bias that went away keeps the beam held. Siegmund's
approximation gives the mean time between false alarms of one side,
``ARL₀ ≈ (e^h − h − 1) / I`` ticks, and the mean delay for a shift ``δ``,
``(h − 1 + e^{−h}) / I`` ticks, with ``I = δ²/(2v)`` per tick. With the cameras' real noise
(22.7 / 11.5 mm², 30 Hz each, 1.44 samples of each per 0.048 s tick: ``v ≈ 24 mm²``,
``I ≈ 0.53``) and a 5 mm bias, a delay of 0.5 s (10 ticks) allows ``h ≈ 6``: a false alarm
every few tens of seconds. Measured on the simulated cameras (``fusion-svc bench fusion``,
and 1 h of static head): ``h = 5`` flags within 0.5 s in 75 % of the runs but raises 2.3
false alarms a minute; ``h = 10`` (``CentralConfig.disagreement_h``) raised 1 false alarm
in 1 h and none in the bench's 10 min, with a median delay of 0.8–1.1 s (90 % within
1.7 s). **0.5 s is below what 0.5 s of these cameras can tell apart from noise**, for any
test on their depths: the CUSUM is the optimal sequential test for a known shift
(Lorden 1971); ``h`` trades false beam holds against delay.

Samples of one sensor with no new sample of the other wait at most ``max_age_s``. The time
offset between the two sensors' samples (≤ ~17 ms) turns a head speed ``ḋ`` into a spurious
difference ``ḋ·Δt`` (0.13 mm at the 10 mm raise's peak 7.5 mm/s): negligible against 5 mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config import SENSORS
from ..wire import TrackFrame
from .noise import NoiseEstimator, accepted_measurement

__all__ = ["Disagreement", "CusumDisagreement"]


@dataclass(frozen=True, slots=True)
class Disagreement:
    """One tick of the test.

    statistic : float, ``max(g⁺, g⁻)`` (log-likelihood ratio, nats)
    threshold : float, ``h``
    flagged : bool, the flag (raised at ``h``, released below ``h/2`` after ``release`` ticks)
    diff_mm : float, mm, a smoothed difference ``z_a − z_b`` for messages (nan before any)
    """

    statistic: float
    threshold: float
    flagged: bool
    diff_mm: float


class CusumDisagreement:
    """Two-sided CUSUM on the raw depth difference of two cameras; see the module docstring.

    Parameters
    ----------
    sensors : the two sensors, difference ``a − b`` in sorted order
    bias_mm : float, mm, the shift ``δ`` the test is tuned for (> 0)
    h : float, nats, the alarm threshold (> 0)
    release : int, ticks below ``h/2`` before the flag drops (≥ 1)
    max_age_s : float, s, how long an unpaired sample waits for the other sensor
    noise_q, noise_window_s : the :class:`NoiseEstimator` settings
    """

    def __init__(self, sensors: tuple[str, str] = SENSORS, *, bias_mm: float = 5.0,
                 h: float = 10.0, release: int = 10, max_age_s: float = 0.1,
                 noise_q: float = 0.05, noise_window_s: float = 30.0) -> None:
        if not (bias_mm > 0 and h > 0 and release >= 1 and max_age_s > 0):
            raise ValueError(f"CUSUM: expected bias_mm > 0, h > 0, release >= 1, max_age_s > 0;"
                             f" found {bias_mm!r}, {h!r}, {release!r}, {max_age_s!r}")
        self.a, self.b = sorted(sensors)
        self.delta, self.threshold = float(bias_mm), float(h)
        self.release, self.max_age_s = int(release), float(max_age_s)
        self.noise = NoiseEstimator(q=noise_q, window_s=noise_window_s)
        self.flagged = False
        self.g_pos = self.g_neg = 0.0
        self.diff_mm = math.nan
        self._below = 0
        self._new: dict[str, list[tuple[float, float]]] = {self.a: [], self.b: []}
        self._t_newest: dict[str, float] = {}

    @property
    def statistic(self) -> float:
        """``max(g⁺, g⁻)``."""
        return max(self.g_pos, self.g_neg)

    def add(self, frame: TrackFrame) -> None:
        """Take one track frame (arrival order); late ones are ignored."""
        s = frame.sensor
        if s not in self._new or frame.t_capture <= self._t_newest.get(s, -math.inf):
            return
        self._t_newest[s] = frame.t_capture
        self.noise.add(frame)
        z = accepted_measurement(frame)
        if z is not None:
            self._new[s].append((frame.t_capture, z))

    def reset(self) -> None:
        """Forget the sums, the pending samples and the flag (a sensor left the fusion)."""
        self.g_pos = self.g_neg = 0.0
        self.flagged, self._below = False, 0
        for q in self._new.values():
            q.clear()

    def update(self, t: float) -> Disagreement:
        """One control tick at ``t`` (s): fold in the new samples, test."""
        for q in self._new.values():
            while q and t - q[0][0] > self.max_age_s:
                q.pop(0)
        na, nb = self._new[self.a], self._new[self.b]
        if na and nb:
            za = sum(z for _, z in na) / len(na)
            zb = sum(z for _, z in nb) / len(nb)
            v = self.noise.R(self.a) / len(na) + self.noise.R(self.b) / len(nb)
            d = za - zb
            na.clear()
            nb.clear()
            cap = 2.0 * self.threshold
            half = 0.5 * self.delta * self.delta
            self.g_pos = min(cap, max(0.0, self.g_pos + (self.delta * d - half) / v))
            self.g_neg = min(cap, max(0.0, self.g_neg + (-self.delta * d - half) / v))
            self.diff_mm = d if math.isnan(self.diff_mm) else self.diff_mm + 0.1 * (
                d - self.diff_mm)
        stat = self.statistic
        if stat >= self.threshold:
            self.flagged, self._below = True, 0
        elif self.flagged:
            self._below = self._below + 1 if stat < 0.5 * self.threshold else 0
            if self._below >= self.release:
                self.flagged = False
        return Disagreement(stat, self.threshold, self.flagged, self.diff_mm)
