"""Camera disagreement for slow camera errors: the difference of the cameras' window means.

The CUSUM tests of :mod:`.cusum` take each camera's depth errors for white noise. The real
cameras' are not: a static target reads off by a millimetre or two for seconds
(:mod:`fusion_svc.sysid.camera_noise`), and on those errors the CUSUM tests hold the beam
often with the head at rest. Against an error that stays for seconds, only a long average
helps: this test compares the two cameras' mean depths over the last ``window_s``,

.. math::

    D(t) = \\bar z_a − \\bar z_b,\\qquad \\bar z_i = \\text{time-weighted mean of camera }
    i\\text{'s accepted depths captured in } (t − W, t],

and flags while ``|D| ≥ level_mm`` (it drops below ``release · level_mm``). Each sample
weighs the time since its camera's previous one (capped at ``max_weight_s``), so a camera
whose frame rate changes during a move does not tilt its mean toward either part. A head
motion moves both means alike and cancels. It does not say which camera shifted (the
difference is symmetric): the beam is held, no camera is left out.

Until both cameras' samples span ``fill`` of the window (after a start, or an outage longer
than the window) the cameras have not been compared, and the beam is held. A camera leaving
the fusion for a moment (``reset``) forgets nothing: the window ages its samples out by itself,
and a flag stays up until a full window reads below the release level, so a short outage does
not free the beam over a bias that is still there. Central's status file reports ``|D|`` as
``disagreement_cusum`` (None while the window fills) with ``disagreement_test`` "window".

The level is a multiple of ``σ_D``, the standard deviation of ``D`` under the cameras' fitted
error models (:meth:`~fusion_svc.sysid.camera_noise.WhiteGM.mean_var` of both cameras); its
false holds, delays and the settings compared are ``fusion-svc bench fusion``'s
(``docs/results/fusion.md``, the recorded-noise section; the choice for the testbed in
``config/testbed.toml`` and ``docs/decisions.md``).
"""

from __future__ import annotations

import math
from collections import deque

from ...config import SENSORS
from ...wire import TrackFrame
from ..fusion.base import NewestFrames
from ..fusion.noise import accepted_measurement
from .base import Disagreement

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

    #: what central's beam-hold reason calls the statistic, and the status file the test
    label = "window mean difference, mm:"
    name = "window"
    #: the longest interval one sample stands for in the time-weighted mean, s
    max_weight_s = 0.2

    def __init__(
        self,
        sensors: tuple[str, str] = SENSORS,
        *,
        window_s: float = 10.0,
        level_mm: float = 4.0,
        release: float = 0.5,
        fill: float = 0.8,
    ) -> None:
        if not (window_s > 0 and level_mm > 0 and 0 < release <= 1 and 0 < fill <= 1):
            raise ValueError(
                f"window test: expected window_s > 0, level_mm > 0, "
                f"0 < release <= 1, 0 < fill <= 1; found {window_s!r}, "
                f"{level_mm!r}, {release!r}, {fill!r}"
            )
        self.a, self.b = sorted(sensors)
        self.window_s, self.level, self.release, self.fill = (
            float(window_s),
            float(level_mm),
            float(release),
            float(fill),
        )
        self.threshold = self.level
        #: per camera: (t, z, weight) of the samples in the window, and their Σw, Σw·z
        self._z: dict[str, deque[tuple[float, float, float]]] = {self.a: deque(), self.b: deque()}
        self._sw = {self.a: 0.0, self.b: 0.0}
        self._swz = {self.a: 0.0, self.b: 0.0}
        self._frames = NewestFrames()
        #: capture time of each camera's last sample in the window sums
        self._last_z = {self.a: -math.inf, self.b: -math.inf}
        self.flagged = False
        self.diff_mm = math.nan

    @property
    def full(self) -> bool:
        """Whether the last :meth:`update` had both cameras' samples spanning the window."""
        return not math.isnan(self.diff_mm)

    @property
    def statistic(self) -> float:
        """``|D|`` (mm; nan while the window is not full)."""
        return abs(self.diff_mm)

    def add(self, frame: TrackFrame) -> None:
        """Take one track frame (arrival order); late ones and rejected depths are ignored."""
        s = frame.sensor
        if s not in self._z or not self._frames.add(frame):
            return
        z = accepted_measurement(frame)
        if z is None or not math.isfinite(z):
            return
        # each sample stands for the time since the camera's previous one (capped): a camera
        # whose rate changes during a move does not tilt its mean toward either part
        w = min(frame.t_capture - self._last_z[s], self.max_weight_s)
        self._last_z[s] = frame.t_capture
        self._z[s].append((frame.t_capture, z, w))
        self._sw[s] += w
        self._swz[s] += w * z

    def reset(self) -> None:
        """A camera left the fusion: nothing is forgotten. The window ages its samples out by
        itself, and a flag stays up until a full window reads below the release level (a
        short outage must not free the beam over a bias that is still there)."""

    def update(self, t: float) -> Disagreement:
        """The test at time ``t`` (s). While the window is not full (after a start, or an
        outage longer than it) the cameras have not been compared, and the beam is held."""
        full = True
        for s, q in self._z.items():
            while q and q[0][0] <= t - self.window_s:
                _, z, w = q.popleft()
                self._sw[s] -= w
                self._swz[s] -= w * z
            if not q:
                self._sw[s] = self._swz[s] = 0.0  # no rounding left over from old sums
            if len(q) < 2 or t - q[0][0] < self.fill * self.window_s:
                full = False
        if full:
            self.diff_mm = (
                self._swz[self.a] / self._sw[self.a] - self._swz[self.b] / self._sw[self.b]
            )
            d = abs(self.diff_mm)
            self.flagged = d >= self.level or (self.flagged and d >= self.release * self.level)
        else:
            self.diff_mm, self.flagged = math.nan, True
        return Disagreement(
            statistic=self.statistic,
            threshold=self.level,
            flagged=self.flagged,
            diff_mm=self.diff_mm,
        )
