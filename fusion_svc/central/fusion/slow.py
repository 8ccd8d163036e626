"""``adaptive`` fusion with each camera's slow depth error as a state (Gauss–Markov).

The real cameras' depth errors are not white: a static target's depth stays off by a millimetre or
two for seconds (:mod:`fusion_svc.sysid.camera_noise` fits each camera's slow part, a variance and
a time constant, to the static-target logs). A filter that takes them for white noise averages down
what it cannot, and claims a precision it does not have (``bench fusion``'s ``recorded_noise``
section measures it). The textbook remedy for coloured measurement noise (Bryson & Johansen 1965;
Gelb 1974, §4.5) is to make it a state: with ``ImmParams.slow`` set, each listed camera ``i`` gets
a bias ``b_i``,

.. math::

    b_i(t+Δt) = φ_i b_i(t) + w_i,\\quad φ_i = e^{−Δt/τ_i},\\quad
    \\operatorname{var} w_i = σ_i^2 (1 − φ_i^2),\\qquad z_i = d + b_i + v_i,

the white part ``v_i`` of variance ``R̂_i``, the innovation-based estimate of
:class:`~fusion_svc.central.fusion.noise.NoiseEstimator`. That estimate sees little of a slow
error: the trackers are fast and follow it, so their innovations hold mostly the white part (a
little more of the slow part the faster it is; with a slow part much slower than the trackers, none
of it). ``R̂_i`` is therefore taken for the white part as it is (a little cautious for a fast slow
error); subtracting ``σ_i²`` from it would understate the white part. Both IMM models share the
bias dynamics; state ``[d, ḋ, b_1, …]``, the mixing and mode probabilities exactly as in
:mod:`.adaptive`. The filter starts at the first frame's depth, which holds that camera's bias: its
depth error and bias state start correlated (``P_db = −σ_i²``). The output is the marginal
of ``[d, ḋ]``: the part of the cameras' slow errors that no amount of averaging removes stays
in ``P_dd``. With ``slow`` empty, ``adaptive`` is the two-state filter of :mod:`.adaptive`
(faster, plain floats); this one uses numpy (4×4).
"""

from __future__ import annotations

import math

import numpy as np

from ...wire import TrackFrame
from .adaptive import AdaptiveFuser, ImmParams, ImmState, mode_posterior, switch_probabilities
from .noise import cwna_noise

__all__ = ["SlowErrorFuser"]


class SlowErrorFuser(AdaptiveFuser):
    """:class:`~.adaptive.AdaptiveFuser` with camera bias states; see the module docstring.

    Parameters
    ----------
    sigma_a2 : float, mm²/s⁴, as for :class:`~.adaptive.AdaptiveFuser`
    params : the IMM settings, ``params.slow`` non-empty
    window_s : float, s, how long measurements stay re-orderable
    """

    def __init__(self, *, sigma_a2: float, params: ImmParams, window_s: float = 0.3) -> None:
        if not params.slow:
            raise ValueError("SlowErrorFuser: expected params.slow to list a camera, found none")
        super().__init__(sigma_a2=sigma_a2, params=params, window_s=window_s)
        self._slow = {s: (2 + i, var, tau) for i, (s, var, tau) in enumerate(params.slow)}
        self._dim = 2 + len(self._slow)

    def _initial(self, frame: TrackFrame) -> ImmState:
        n = self._dim
        x, P = np.zeros(n), np.zeros((n, n))
        x[:2] = frame.x
        P[:2, :2] = frame.P
        for i, var, _ in self._slow.values():
            P[i, i] = var
        if frame.sensor in self._slow:  # x[0] = z = d + b + v: its error holds b
            i, var, _ = self._slow[frame.sensor]
            P[0, i] = P[i, 0] = -min(var, 0.99 * P[0, 0])
        return ImmState(frame.t_capture, ((x, P), (x.copy(), P.copy())), (0.5, 0.5))

    def _transition(self, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
        n = self._dim
        F, Q = np.eye(n), np.zeros((n, n))
        F[0, 1] = dt
        Q[:2, :2] = cwna_noise(dt, q)
        for i, var, tau in self._slow.values():
            phi = math.exp(-dt / tau)
            F[i, i], Q[i, i] = phi, var * (1.0 - phi * phi)
        return F, Q

    def _predict(self, s: ImmState, t: float) -> ImmState:
        dt = max(0.0, t - s.t)
        sw = switch_probabilities(dt, self.params)
        out, cs = [], []
        for j, q in enumerate((self.params.q_quiet, self.params.q_move)):
            c = sw[0][j] * s.mu[0] + sw[1][j] * s.mu[1]
            w = (sw[0][j] * s.mu[0] / c, sw[1][j] * s.mu[1] / c)
            x0 = w[0] * s.models[0][0] + w[1] * s.models[1][0]
            P0 = sum(
                wi * (P + np.outer(x - x0, x - x0)) for wi, (x, P) in zip(w, s.models, strict=True)
            )
            F, Q = self._transition(dt, q)
            out.append((F @ x0, F @ P0 @ F.T + Q))
            cs.append(c)
        return ImmState(max(s.t, t), tuple(out), tuple(cs))

    def _step(self, state: ImmState, te: float, sensor: str, z: float, R: float) -> ImmState:
        s = self._predict(state, te)
        H = np.zeros(self._dim)
        H[0] = 1.0
        if sensor in self._slow:
            H[self._slow[sensor][0]] = 1.0
        out, logL = [], []
        for x, P in s.models:
            PH = P @ H
            S = float(H @ PH) + R
            nu = z - float(H @ x)
            logL.append(-0.5 * (nu * nu / S + math.log(2.0 * math.pi * S)))
            K = PH / S
            A = np.eye(self._dim) - np.outer(K, H)
            out.append((x + K * nu, A @ P @ A.T + R * np.outer(K, K)))
        return ImmState(s.t, tuple(out), mode_posterior(s.mu, logL))

    def _output(self, state: ImmState, t: float) -> tuple[np.ndarray, np.ndarray]:
        s = self._predict(state, t)
        x = s.mu[0] * s.models[0][0] + s.mu[1] * s.models[1][0]
        P = sum(
            mu * (Pj + np.outer(xj - x, xj - x))
            for mu, (xj, Pj) in zip(s.mu, s.models, strict=True)
        )
        return x[:2].copy(), P[:2, :2].copy()
