"""``naive``: the published variance-weighted rule, which treats the local tracks as independent.

.. math::

    P_F = \\Big(\\sum_i P_i^{-1}\\Big)^{-1},\\qquad
    x_F = P_F \\sum_i P_i^{-1} x_i

where ``(x_i, P_i)`` is track ``i`` predicted to the control instant (:mod:`.base`). Both local
filters share the motion model and its process noise, so their errors are correlated and this
``P_F`` is over-confident; :mod:`.bar_shalom_campo` and :mod:`.ci` are the track-to-track
methods that account for it.
"""

from __future__ import annotations

from typing import Collection

import numpy as np

from .base import FusedEstimate, TrackFuser

__all__ = ["NaiveFuser"]


class NaiveFuser(TrackFuser):
    """The published information-sum fusion; see the module docstring.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, acceleration variance of the trackers' motion model
    """

    def estimate(self, t: float, sensors: Collection[str]) -> FusedEstimate | None:
        tr = self.tracks(t, sensors)
        if not tr:
            return None
        info = np.zeros((2, 2))
        info_x = np.zeros(2)
        for _, x, P in tr:
            Pinv = np.linalg.inv(P)
            info += Pinv
            info_x += Pinv @ x
        P_F = np.linalg.inv(info)
        return self._result(t, [f for f, _, _ in tr], P_F @ info_x, P_F)
