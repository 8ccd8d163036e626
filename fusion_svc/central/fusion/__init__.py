"""Track-to-track fusion of the local camera tracks, at the control instant.

One module per method, named as ``central.fusion`` (``--fusion METHOD``) names it; what they
share (the :class:`~.base.Fuser` interface, the fused estimate, the newest-frame store) is in
:mod:`.base`, the cameras' noise estimate in :mod:`.noise`, the tracks' cross-covariance in
:mod:`.crosscov`:

``naive``               :mod:`.naive`, the published variance-weighted rule
``bar-shalom-campo``    :mod:`.bar_shalom_campo`, with the carried cross-covariance
``ci``                  :mod:`.ci`, covariance intersection
``centralized``         :mod:`.centralized`, one Kalman filter on the raw measurements
``adaptive``            :mod:`.adaptive`, an IMM on the raw measurements with estimated noise;
                        with ``central.fusion_slow_*`` set, :mod:`.slow` (each camera's slow
                        depth error as a state)

Any of them may be wrapped in :class:`.blend.BlendedFuser` (``blend_s > 0``; central's
``central.fusion_blend_s``): no step of the fused depth when a camera leaves or rejoins.

The default is ``adaptive``: it is the only method whose claimed covariance is close to
consistent with the cameras' real noise, and it has the smallest error at rest. The figures
behind that choice are ``fusion-svc bench fusion``'s, in ``docs/results/fusion.md``; the
decision and what would reopen it are in ``docs/decisions.md``.

This package's registry imports the method modules; they import :mod:`.base`, never this
package, so there is no cycle.
"""

from __future__ import annotations

import math
from typing import Callable

from ...errors import ConfigError
from .adaptive import AdaptiveFuser, ImmParams
from .bar_shalom_campo import BarShalomCampoFuser
from .base import FusedEstimate, Fuser
from .blend import DEFAULT_MAX_STEP_MM, BlendedFuser
from .centralized import CentralizedFuser
from .ci import CovarianceIntersectionFuser
from .naive import NaiveFuser
from .slow import SlowErrorFuser

__all__ = [
    "METHODS",
    "DEFAULT_METHOD",
    "make_fuser",
    "Fuser",
    "FusedEstimate",
    "ImmParams",
    "BlendedFuser",
]


def _adaptive(sigma_a2: float, params: ImmParams | None) -> Fuser:
    if params is not None and params.slow:  # the cameras' slow errors as states
        return SlowErrorFuser(sigma_a2=sigma_a2, params=params)
    return AdaptiveFuser(sigma_a2=sigma_a2, params=params)


#: method name → factory(sigma_a2, params); ``params``: the
#: :class:`~.adaptive.ImmParams` of ``adaptive`` (None: defaults; the other methods ignore it)
METHODS: dict[str, Callable[[float, ImmParams | None], Fuser]] = {
    "naive": lambda q, _: NaiveFuser(sigma_a2=q),
    "bar-shalom-campo": lambda q, _: BarShalomCampoFuser(sigma_a2=q),
    "ci": lambda q, _: CovarianceIntersectionFuser(sigma_a2=q),
    "centralized": lambda q, _: CentralizedFuser(sigma_a2=q),
    "adaptive": _adaptive,
}

#: the method central uses unless told otherwise (why: the package docstring)
DEFAULT_METHOD = "adaptive"


def make_fuser(
    method: str,
    *,
    sigma_a2: float,
    params: ImmParams | None = None,
    blend_s: float = 0.0,
    blend_max_mm: float = DEFAULT_MAX_STEP_MM,
) -> Fuser:
    """Build the fuser named ``method`` (one of :data:`METHODS`).

    Parameters
    ----------
    method : str, fusion method name
    sigma_a2 : float, mm²/s⁴, acceleration variance of the trackers' motion model (> 0)
    params : :class:`~.adaptive.ImmParams` of ``adaptive``, or None
    blend_s : float, s, > 0: wrapped in :class:`~.blend.BlendedFuser` (a change of the fused
        sensors fades in over ``blend_s``); 0 (the default here; central's default is
        ``central.fusion_blend_s``): the method as it is
    blend_max_mm : float, mm, the largest step blended (``central.fusion_blend_max_mm``)

    Raises
    ------
    ConfigError
        If ``method`` is unknown, ``sigma_a2`` is not positive or the blend's settings are
        out of range.
    """
    if method not in METHODS:
        raise ConfigError(f"fusion method: expected one of {', '.join(METHODS)}, found {method!r}")
    if not (isinstance(sigma_a2, (int, float)) and math.isfinite(sigma_a2) and sigma_a2 > 0):
        raise ConfigError(
            f"fusion sigma_a2: expected a finite number > 0 mm²/s⁴, found {sigma_a2!r}"
        )
    if isinstance(blend_s, bool) or not (
        isinstance(blend_s, (int, float)) and math.isfinite(blend_s) and blend_s >= 0
    ):
        raise ConfigError(f"fusion blend_s: expected a finite number >= 0 s, found {blend_s!r}")
    fuser = METHODS[method](float(sigma_a2), params)
    if blend_s > 0:
        return BlendedFuser(fuser, blend_s=blend_s, max_step_mm=blend_max_mm)
    return fuser
