"""A camera disagreement test for slow camera errors: the difference of window means.

The CUSUM tests of :mod:`.disagreement` take each camera's depth errors for white noise. The
real cameras' are not: a static target reads off by a millimetre or two for seconds
(:mod:`fusion_svc.sysid.camera_noise`; the Xbox's slow part is ≈ 6 mm², τ ≈ 1 s), and on
those errors the CUSUM tests hold the beam 2–3 times a minute with the head at rest. Against
an error that stays for seconds, only a long average helps: this test compares the two
cameras' mean depths over the last ``window_s``,

.. math::

    D(t) = \\bar z_a − \\bar z_b,\\qquad \\bar z_i = \\text{mean of camera } i\\text{'s accepted
    depths captured in } (t − W, t],

and flags while ``|D| ≥ level_mm`` (it drops below ``release · level_mm``). A head motion
moves both means alike and cancels. Under the fitted error models a 10 s window has
``σ_D ≈ 0.8 mm`` (:meth:`~fusion_svc.sysid.camera_noise.WhiteGM.mean_var` of both cameras), so
a 4 mm level is ~5σ; the best a test that knew the true depth could do on the Xbox's errors
at one false alarm an hour is this window, at a median of ~8 s for a 5 mm bias
(``bench fusion``, ``recorded_noise``, ``oracle``). It does not say which camera shifted (the
difference is symmetric): the beam is held, no camera is left out. Not full until both
cameras have covered ``fill`` of the window. Central reports ``|D|`` where the CUSUM tests
report their statistic (the status file's ``disagreement_cusum``).

Measured on both cameras' errors drawn from their fitted models (``bench fusion``,
``recorded_noise.disagreement_fitted``: 20 min at rest, 20 runs of a 5 mm bias per camera,
8 runs of the commanded raise and the 2 s step), against central's CUSUM tests::

                          false holds at rest   held   in motion runs   5 mm bias: median / p90
    CUSUM + cross test       7.1 a minute       34 %        29          0.78 / 2.7 s (Xbox)
    window 10 s, 4 mm        1 in 20 min        0.8 %        0          8.4 / 13 s (Xbox),
                                                                        8.7 / 15 s (v2)
    window 5 s, 4 mm         0.35 a minute      2.6 %        2          4.4 / 7.8 s

(The CUSUM's delays count only the runs without a false hold already up at the bias onset:
9 of 20 Xbox runs had one.)
"""

from __future__ import annotations

import math
from collections import deque

from ..config import SENSORS
from ..wire import TrackFrame
from .disagreement import Disagreement
from .noise import accepted_measurement

__all__ = ["WindowDisagreement"]


class WindowDisagreement:
    """The window-mean difference test; see the module docstring.

    Parameters
    ----------
    sensors : the two sensors, difference ``a − b`` in sorted order
    window_s : float, s, the averaging window ``W`` (> 0)
    level_mm : float, mm, the flag level (> 0)
    release : float, the flag drops when ``|D| < release · level_mm`` (0 < release ≤ 1)
    fill : float, the fraction of the window both cameras' samples must span (0 < fill ≤ 1)
    """

    #: what central's beam-hold reason calls the statistic
    label = "window mean difference, mm:"

    def __init__(self, sensors: tuple[str, str] = SENSORS, *, window_s: float = 10.0,
                 level_mm: float = 4.0, release: float = 0.5, fill: float = 0.8) -> None:
        if not (window_s > 0 and level_mm > 0 and 0 < release <= 1 and 0 < fill <= 1):
            raise ValueError(f"window test: expected window_s > 0, level_mm > 0, "
                             f"0 < release <= 1, 0 < fill <= 1; found {window_s!r}, "
                             f"{level_mm!r}, {release!r}, {fill!r}")
        self.a, self.b = sorted(sensors)
        self.window_s, self.level, self.release, self.fill = (float(window_s), float(level_mm),
                                                              float(release), float(fill))
        self.threshold = self.level
        self._z: dict[str, deque[tuple[float, float]]] = {self.a: deque(), self.b: deque()}
        self._sum = {self.a: 0.0, self.b: 0.0}
        self._newest = {self.a: -math.inf, self.b: -math.inf}
        self.flagged = False
        self.diff_mm = math.nan

    @property
    def statistic(self) -> float:
        """``|D|`` (mm; 0 before the window is full)."""
        return 0.0 if math.isnan(self.diff_mm) else abs(self.diff_mm)

    def add(self, frame: TrackFrame) -> None:
        """Take one track frame (arrival order); late ones and rejected depths are ignored."""
        s = frame.sensor
        if s not in self._z or frame.t_capture <= self._newest[s]:
            return
        z = accepted_measurement(frame)
        if z is None or not math.isfinite(z):
            return
        self._newest[s] = frame.t_capture
        self._z[s].append((frame.t_capture, z))
        self._sum[s] += z

    def reset(self) -> None:
        """Forget the samples and the flag (a sensor left the fusion)."""
        for s in self._z:
            self._z[s].clear()
            self._sum[s] = 0.0
        self.flagged, self.diff_mm = False, math.nan

    def update(self, t: float) -> Disagreement:
        """The test at time ``t`` (s)."""
        full = True
        for s, q in self._z.items():
            while q and q[0][0] <= t - self.window_s:
                self._sum[s] -= q.popleft()[1]
            if len(q) < 2 or t - q[0][0] < self.fill * self.window_s:
                full = False
        if full:
            self.diff_mm = self._sum[self.a] / len(self._z[self.a]) \
                - self._sum[self.b] / len(self._z[self.b])
            d = abs(self.diff_mm)
            self.flagged = d >= self.level or (self.flagged and d >= self.release * self.level)
        else:
            self.diff_mm, self.flagged = math.nan, False
        return Disagreement(statistic=self.statistic, threshold=self.level,
                            flagged=self.flagged, diff_mm=self.diff_mm)
