"""A bumpless transfer when the set of fused cameras changes.

When a camera leaves the fusion (killed, frozen, silent past ``central.sensor_timeout_s``) or
rejoins it, the fused depth steps from one set's estimate to the other's: the two cameras
differ by their slow errors, a millimetre or two, and the mean moves by the departing (or
arriving) camera's weight times that difference, in one control tick. Nothing moved; the
controller and the position gate would see a step of the head. :class:`BlendedFuser` wraps a
fusion method and, at such a change, carries the step as a depth offset that decays linearly
to zero over ``blend_s``::

    o₀ = (x̂⁻_d + x̂⁻_ḋ Δt) − x_d(t_k)      at the tick t_k whose sensors differ from the last's
    x̂_d(t) = x_d(t) + o₀ · max(0, 1 − (t − t_k) / blend_s)

``x̂⁻`` is the previous tick's output (blended) predicted to ``t_k`` with its own rate, so a
change during a blend starts from where the estimate is, not from where it would have been.
Only the step is removed: after ``t_k`` the wrapped method's estimate passes through, so a real
head move shows in full; the offset's own movement is at most ``|o₀| Δt / blend_s`` per tick.

Safety bounds of the blend:

- it never hides more than ``max_step_mm`` (default 3 mm, below the disagreement tests' 4 mm
  window level and 5 mm CUSUM bias): a larger step is not two cameras' slow errors but a
  camera that was wrong, and it passes through unblended (counted in ``unblended``);
- it never hides anything for longer than ``blend_s``;
- it starts only from a recent estimate: after a gap of more than ``blend_s`` without one (the
  loop held with no camera), the first estimate passes as it is;
- the covariance is the wrapped method's, unchanged: the blended depth lies between the two
  sets' estimates, so the blend adds no information and must not shrink P; it is not inflated
  by ``o²`` either, because the position gate holds the beam when ``|e| − z σ > tol`` and a
  larger σ would loosen that hold exactly during the transfer;
- the disagreement tests and the sensor health work on the raw camera frames (central's gate,
  :mod:`fusion_svc.central.gate`), never on this output, so a real camera fault is seen there
  whatever the blend does.

Pure: no I/O, time is passed in.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Collection, Mapping

import numpy as np

from ...config import CentralConfig
from ...errors import ConfigError
from ...wire import TrackFrame
from .base import FusedEstimate, Fuser

__all__ = ["BlendedFuser", "DEFAULT_BLEND_S", "DEFAULT_MAX_STEP_MM"]

_CFG = {f.name: f.default for f in fields(CentralConfig)}
#: s, how long a switch step takes to fade out (``central.fusion_blend_s``)
DEFAULT_BLEND_S: float = _CFG["fusion_blend_s"]
#: mm, the largest step that is blended (``central.fusion_blend_max_mm``)
DEFAULT_MAX_STEP_MM: float = _CFG["fusion_blend_max_mm"]


class BlendedFuser:
    """A :class:`~.base.Fuser` whose depth has no step when its set of sensors changes.

    Parameters
    ----------
    inner : the fusion method wrapped (its frames, its estimate, its covariance)
    blend_s : float, s, the time over which a switch step fades to zero (> 0)
    max_step_mm : float, mm, larger steps pass through unblended (> 0)

    Attributes
    ----------
    offset_mm : float, mm, the offset added to the depth at the last estimate (0: none)
    switches : int, estimates at which the set of sensors changed
    blended : int, switches whose step was carried as an offset
    unblended : int, switches whose step exceeded ``max_step_mm`` and passed through
    """

    def __init__(
        self,
        inner: Fuser,
        *,
        blend_s: float = DEFAULT_BLEND_S,
        max_step_mm: float = DEFAULT_MAX_STEP_MM,
    ) -> None:
        for name, v in (("blend_s", blend_s), ("max_step_mm", max_step_mm)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"fusion blend: {name} expected a finite number, found {v!r}")
            if not v > 0:
                raise ConfigError(f"fusion blend: {name} expected > 0, found {v!r}")
        self.inner = inner
        self.blend_s = float(blend_s)
        self.max_step_mm = float(max_step_mm)
        self.offset_mm = 0.0
        self.switches = 0
        self.blended = 0
        self.unblended = 0
        self._o0 = 0.0  # the offset at the switch, mm
        self._t_switch = -math.inf  # s
        self._last: FusedEstimate | None = None  # the previous output

    @property
    def late(self) -> Mapping[str, int]:
        return self.inner.late

    def add(self, frame: TrackFrame) -> None:
        self.inner.add(frame)

    def estimate(self, t: float, sensors: Collection[str]) -> FusedEstimate | None:
        est = self.inner.estimate(t, sensors)
        if est is None:
            return None
        last = self._last
        if last is None or not 0.0 <= t - last.t <= self.blend_s:
            self._o0, self._t_switch = 0.0, -math.inf  # nothing recent to be continuous with
        elif set(est.sensors) != set(last.sensors):
            self.switches += 1
            step = float(last.x[0] + last.x[1] * (t - last.t) - est.x[0])
            if abs(step) <= self.max_step_mm:
                self._o0, self._t_switch = step, t
                self.blended += 1
            else:  # not slow errors: a camera was wrong; the position gate must see it
                self._o0, self._t_switch = 0.0, -math.inf
                self.unblended += 1
        self.offset_mm = self._o0 * max(0.0, 1.0 - (t - self._t_switch) / self.blend_s)
        if self.offset_mm != 0.0:
            x = np.array(est.x, dtype=float)
            x[0] += self.offset_mm
            est = FusedEstimate(est.t, x, est.P, est.sensors, est.t_capture_oldest)
        self._last = est
        return est

    def diagnostics(self) -> dict[str, object]:
        return self.inner.diagnostics() | {
            "fusion_blend": {
                "offset_mm": round(self.offset_mm, 4),
                "switches": self.switches,
                "blended": self.blended,
                "unblended": self.unblended,
            }
        }
