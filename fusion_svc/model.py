"""The plant's linear model: x(k+1) = A x + B u + K e, y = C x + D u + e.

Shared by the simulated testbed (:mod:`fusion_svc.sim.plant`), the controller
(:mod:`fusion_svc.central`) and the identification toolkit (:mod:`fusion_svc.sysid`), which
writes the ``model.toml`` files this module reads (:func:`load_model`, :func:`save_model`).
Units: y in metres, u in mA, Ts in seconds. A model identified from data is a model of the
*deviations* from an operating point: ``u = u_mA − u_offset_mA``, ``y = y_m − y_offset_m``.

An optional static input nonlinearity (a Hammerstein model) sits in front of the linear part::

    v(k) = f(u(k)),   x(k+1) = A x(k) + B v(k) + K e(k),   y(k) = C x(k) + D v(k) + e(k)

with ``f`` a :class:`DeadBandSaturation`; its :meth:`~DeadBandSaturation.inverse` is what an
actuator uses to linearise the valve.

``model.toml`` layout (all keys but ``A``, ``B``, ``C``, ``ts`` optional)::

    format = "fusion-svc model 1"
    ts = 0.048                      # s
    A = [[...], ...]   B = [[...], ...]   C = [[...]]   D = 0.0   K = [[...], ...]
    noise_var = 1.2e-6              # variance of e, y-unit squared
    u_offset_mA = 81.3   y_offset = 0.692
    source = "fgwn_input_mA.csv + fgwn_output_fused_mm.csv, rows 0..11781"
    [units]  y = "m"  u = "mA"      # y = "mm" is converted to metres on load
    [input_nonlinearity]  kind = "dead_band_saturation"  dead_band_mA = 60.0 ...
"""

from __future__ import annotations

import hashlib
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError

__all__ = [
    "travel_range_mm",
    "LinearModel",
    "DeadBandSaturation",
    "PUBLISHED",
    "load_model",
    "save_model",
    "MODEL_FORMAT",
    "to_continuous",
    "to_discrete",
    "slowed",
    "output_mm",
]

#: the ``format`` key of a model file this module writes
MODEL_FORMAT = "fusion-svc model 1"


@dataclass(frozen=True, slots=True)
class DeadBandSaturation:
    """Static inlet-valve map ``v = f(u)``, mA → flow-equivalent mA.

    .. math::

        f(u) = \\begin{cases} 0 & u < u_d \\\\
                              \\min(u, u_s) - j\\,u_d & u \\ge u_d \\end{cases}

    ``u_d`` is the dead band, ``u_s`` the saturation and ``j ∈ [0, 1]`` the jump fraction:
    ``j = 1`` is the continuous dead zone ``max(0, u − u_d)``; ``j = 0`` is a valve that opens
    at ``u_d`` straight to flow ``u_d`` (the simulated valve, :class:`fusion_svc.sim.plant.Valve`).
    Negative currents (the outlet) pass through, clipped at ``−u_s``.
    """

    dead_band_mA: float
    saturation_mA: float
    jump: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dead_band_mA) and self.dead_band_mA >= 0.0):
            raise ConfigError(
                f"dead_band_mA: expected a finite number >= 0, found {self.dead_band_mA!r}"
            )
        if not (math.isfinite(self.saturation_mA) and self.saturation_mA > self.dead_band_mA):
            raise ConfigError(
                f"saturation_mA: expected a number > dead_band_mA "
                f"({self.dead_band_mA}), found {self.saturation_mA!r}"
            )
        if not 0.0 <= self.jump <= 1.0:
            raise ConfigError(f"jump: expected a number in [0, 1], found {self.jump!r}")

    def apply(self, u: np.ndarray | float) -> np.ndarray:
        """``v = f(u)`` elementwise, mA."""
        u = np.asarray(u, dtype=float)
        inlet = np.where(
            u < self.dead_band_mA,
            0.0,
            np.minimum(u, self.saturation_mA) - self.jump * self.dead_band_mA,
        )
        return np.where(u >= 0.0, inlet, np.maximum(u, -self.saturation_mA))

    def inverse(self, v: np.ndarray | float) -> np.ndarray:
        """The smallest current giving flow-equivalent ``v`` (mA), clipped to the reachable range.

        ``v ≤ 0`` maps to ``v`` itself (0 or the outlet, clipped at ``−u_s``); a ``v`` inside the
        jump ``(0, (1 − j) u_d)`` cannot be produced exactly and maps to ``u_d``, the current at
        which the valve opens; ``v`` past saturation maps to ``u_s``.
        """
        v = np.asarray(v, dtype=float)
        inlet = np.clip(v + self.jump * self.dead_band_mA, self.dead_band_mA, self.saturation_mA)
        return np.where(v > 0.0, inlet, np.maximum(v, -self.saturation_mA))

    def inverse_breakpoints(self) -> tuple[list[float], list[float]]:
        """The inlet inverse as ``(v_pts, u_pts)`` for linear interpolation (v > 0 side)."""
        v_open = (1.0 - self.jump) * self.dead_band_mA
        v_sat = self.saturation_mA - self.jump * self.dead_band_mA
        return [0.0, v_open, v_sat], [self.dead_band_mA, self.dead_band_mA, self.saturation_mA]


@dataclass(frozen=True, slots=True)
class LinearModel:
    """x(k+1) = A x + B u + K e, y = C x + D u + e; y in metres, u in mA.

    Attributes
    ----------
    A, B, C : (n, n), (n, 1), (1, n) arrays
    ts : float, s, sample period
    K : (n, 1) innovations gain, or None
    D : float, m/mA, direct feed-through
    noise_var : float or None, m², variance of the innovation ``e``
    u_offset_mA, y_offset_m : the operating point the deviations ``u``, ``y`` are taken from
        (with an ``input_nonlinearity``, ``u_offset_mA`` is the offset of ``v = f(u_mA)``)
    source : str, the data the model came from (free text)
    input_nonlinearity : the Hammerstein input map, or None (linear model)
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    ts: float
    K: np.ndarray | None = None
    D: float = 0.0
    noise_var: float | None = None
    u_offset_mA: float = 0.0
    y_offset_m: float = 0.0
    source: str = ""
    input_nonlinearity: DeadBandSaturation | None = field(default=None)

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    @property
    def dc_gain_m_per_mA(self) -> float:
        """Steady-state ``y/u``: C (I − A)⁻¹ B + D, metres per mA."""
        n = self.A.shape[0]
        return float((self.C @ np.linalg.solve(np.eye(n) - self.A, self.B)).item() + self.D)

    def steady_state(self, u: float) -> np.ndarray:
        """State x with x = A x + B u."""
        n = self.A.shape[0]
        return np.linalg.solve(np.eye(n) - self.A, self.B[:, 0] * u)

    def poles(self) -> np.ndarray:
        """Eigenvalues of A (discrete-time poles)."""
        return np.linalg.eigvals(self.A)

    def fingerprint(self) -> str:
        """A short digest of the dynamics (A, B, C, D, ts, the operating point, the input
        map): what a figure fitted against this model (e.g. a refitted gain) is only valid
        for."""
        h = hashlib.sha256()
        for m in (self.A, self.B, self.C):
            h.update(np.ascontiguousarray(m, dtype=np.float64).tobytes())
        h.update(np.array([self.D, self.ts, self.u_offset_mA, self.y_offset_m]).tobytes())
        f = self.input_nonlinearity  # the actuator inverts it: the valve central sees
        if f is not None:
            h.update(np.array([f.dead_band_mA, f.saturation_mA, f.jump]).tobytes())
        return h.hexdigest()[:16]


#: the testbed's published identified model
PUBLISHED = LinearModel(
    A=np.array([[0.0, 1.0], [-0.9883, 1.988]]),
    B=np.array([[-3.03e-7], [-4.254e-7]]),
    C=np.array([[1.0, 0.0]]),
    ts=0.048,
    K=np.array([[0.9253], [0.9604]]),
    source="published model of the 2015 testbed identification",
)

_Y_SCALE = {"m": 1.0, "mm": 1e-3}


def travel_range_mm(
    *, rest_mm: float, rest_flow_mA: float, dc_gain_mm_per_mA: float, travel_mm: float
) -> tuple[float, float]:
    """The bladder's travel, mm, as the plant model defines it: ``(d₀ − travel, d₀)`` for a
    negative DC gain, ``(d₀, d₀ + travel)`` for a positive one.

    The zero-flow depth ``d₀`` is the depth the head would settle at with no flow; the
    operating point holds it at ``rest_mm`` with ``rest_flow_mA`` flowing, so with the model's
    DC gain ``g`` (mm/mA; negative, the published model: inflating brings the head closer to
    the camera; positive, the model fitted to the real runs, ``docs/testbed-model.md``: it
    takes the head away)::

        d₀ = rest_mm − g · rest_flow_mA

    Inflating moves the head from ``d₀`` in the direction of ``g``'s sign, by at most
    ``travel_mm``.

    Parameters
    ----------
    rest_mm : float, mm, the depth at the operating point
    rest_flow_mA : float, mA, the flow-equivalent current that holds it there
    dc_gain_mm_per_mA : float, mm/mA, the model's steady-state gain
    travel_mm : float, mm (> 0), the bladder's travel below ``d₀``
    """
    d0 = rest_mm - dc_gain_mm_per_mA * rest_flow_mA
    if dc_gain_mm_per_mA > 0.0:
        return d0, d0 + travel_mm
    return d0 - travel_mm, d0


def _matrix(data: dict, key: str, shape: tuple[int | None, int | None], path: Path) -> np.ndarray:
    if key not in data:
        raise ConfigError(f"{path}: missing key {key!r} (expected a {shape} matrix)")
    try:
        m = np.array(data[key], dtype=float, ndmin=2)
    except (TypeError, ValueError):
        raise ConfigError(
            f"{path}: {key}: expected a matrix of numbers, found {data[key]!r}"
        ) from None
    if m.ndim != 2 or any(s is not None and s != f for s, f in zip(shape, m.shape, strict=True)):
        raise ConfigError(f"{path}: {key}: expected shape {shape}, found {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ConfigError(f"{path}: {key}: expected finite numbers, found {m.tolist()}")
    return m


def _number(data: dict, key: str, default: float | None, path: Path) -> float | None:
    value = data.get(key, default)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{path}: {key}: expected a finite number, found {value!r}")
    return float(value)


def load_model(path: str | os.PathLike) -> LinearModel:
    """Read a ``model.toml`` written by :func:`save_model` (or by hand).

    ``units.y = "mm"`` is converted to metres (C, D scaled by 1e-3, K by 1e3, noise_var by
    1e-6). Raises :class:`~fusion_svc.errors.ConfigError` naming the file and the bad key.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: model file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    units = data.get("units", {})
    y_unit, u_unit = units.get("y", "m"), units.get("u", "mA")
    if y_unit not in _Y_SCALE:
        raise ConfigError(f"{p}: units.y: expected one of {sorted(_Y_SCALE)}, found {y_unit!r}")
    if u_unit != "mA":
        raise ConfigError(f"{p}: units.u: expected 'mA', found {u_unit!r}")
    s = _Y_SCALE[y_unit]
    A = _matrix(data, "A", (None, None), p)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ConfigError(f"{p}: A: expected a square matrix, found shape {A.shape}")
    B = _matrix(data, "B", (n, 1), p)
    C = _matrix(data, "C", (1, n), p) * s
    K = _matrix(data, "K", (n, 1), p) / s if "K" in data else None
    ts = _number(data, "ts", None, p)
    if ts is None or ts <= 0.0:
        raise ConfigError(f"{p}: ts: expected a sample period > 0 s, found {data.get('ts')!r}")
    noise_var = _number(data, "noise_var", None, p)
    nl = data.get("input_nonlinearity")
    nonlinearity = None
    if nl is not None:
        if nl.get("kind") != "dead_band_saturation":
            raise ConfigError(
                f"{p}: input_nonlinearity.kind: expected 'dead_band_saturation', "
                f"found {nl.get('kind')!r}"
            )
        try:
            nonlinearity = DeadBandSaturation(
                dead_band_mA=_number(nl, "dead_band_mA", None, p),
                saturation_mA=_number(nl, "saturation_mA", None, p),
                jump=_number(nl, "jump", 0.0, p),
            )
        except (ConfigError, TypeError) as exc:
            raise ConfigError(f"{p}: input_nonlinearity: {exc}") from None
    return LinearModel(
        A=A,
        B=B,
        C=C,
        ts=ts,
        K=K,
        D=_number(data, "D", 0.0, p) * s,
        noise_var=None if noise_var is None else noise_var * s * s,
        u_offset_mA=_number(data, "u_offset_mA", 0.0, p),
        y_offset_m=_number(data, "y_offset", 0.0, p) * s,
        source=str(data.get("source", "")),
        input_nonlinearity=nonlinearity,
    )


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def save_model(
    path: str | os.PathLike, model: LinearModel, *, extra: dict[str, Any] | None = None
) -> Path:
    """Write ``model`` to ``path`` as TOML (units: y in metres, u in mA); returns the path.

    ``extra`` adds top-level scalar keys (e.g. ``structure``, ``order``, ``fit_sim_test``).
    Round trip: ``load_model(save_model(p, m))`` equals ``m`` to the last bit (floats are
    written with :func:`repr`).
    """
    p = Path(path)
    lines = [f"format = {_toml_value(MODEL_FORMAT)}", f"source = {_toml_value(model.source)}"]
    for key, value in (extra or {}).items():
        lines.append(f"{key} = {_toml_value(value) if not isinstance(value, int) else value}")
    lines += [
        f"ts = {_toml_value(model.ts)}",
        f"A = {_toml_value(model.A.tolist())}",
        f"B = {_toml_value(model.B.tolist())}",
        f"C = {_toml_value(model.C.tolist())}",
        f"D = {_toml_value(model.D)}",
    ]
    if model.K is not None:
        lines.append(f"K = {_toml_value(model.K.tolist())}")
    if model.noise_var is not None:
        lines.append(f"noise_var = {_toml_value(model.noise_var)}  # m^2")
    lines += [
        f"u_offset_mA = {_toml_value(model.u_offset_mA)}",
        f"y_offset = {_toml_value(model.y_offset_m)}  # m",
        "",
        "[units]",
        'y = "m"',
        'u = "mA"',
        'ts = "s"',
    ]
    nl = model.input_nonlinearity
    if nl is not None:
        v_pts, u_pts = nl.inverse_breakpoints()
        lines += [
            "",
            "# v = f(u): 0 below dead_band_mA, else min(u, saturation_mA) - jump*dead_band_mA",
            "[input_nonlinearity]",
            'kind = "dead_band_saturation"',
            f"dead_band_mA = {_toml_value(nl.dead_band_mA)}",
            f"saturation_mA = {_toml_value(nl.saturation_mA)}",
            f"jump = {_toml_value(nl.jump)}",
            "",
            "# u = f^-1(v) for v > 0: interpolate linearly; v <= 0 gives u = v",
            "[input_nonlinearity.inverse]",
            f"v_mA = {_toml_value(v_pts)}",
            f"u_mA = {_toml_value(u_pts)}",
        ]
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


# ---------------------------------------------------------------- simulating and sampling


def output_mm(model: LinearModel, u_mA: np.ndarray) -> np.ndarray:
    """The model's output (mm, ``1000·C x``) from the zero state under the inputs ``u_mA``
    (mA, one a period; the output at ``k`` is before input ``k`` acts; ``D`` left out)."""
    x = np.zeros(model.A.shape[0])
    b = model.B[:, 0]
    u = np.asarray(u_mA, dtype=float)
    out = np.empty(u.size)
    for k, uk in enumerate(u):
        out[k] = 1000.0 * float((model.C @ x).item())
        x = model.A @ x + b * float(uk)
    return out


def to_continuous(model: LinearModel) -> tuple[np.ndarray, np.ndarray]:
    """``(A_c, B_c)``, s⁻¹ and m/(mA·s): the continuous-time system whose zero-order-hold
    sampling at ``model.ts`` is ``(A, B)``.

    .. math::

        \\exp\\left(\\begin{bmatrix} A_c & B_c \\\\ 0 & 0 \\end{bmatrix} T_s\\right)
        = \\begin{bmatrix} A & B \\\\ 0 & 1 \\end{bmatrix}

    (the principal matrix logarithm). Raises ValueError when it is not real (a pole of ``A``
    on the negative real axis, or at 0: no continuous system samples to it)."""
    from scipy.linalg import logm

    n, m = model.A.shape[0], model.B.shape[1]
    big = np.block([[model.A, model.B], [np.zeros((m, n)), np.eye(m)]])
    log = np.asarray(logm(big)) / model.ts
    if np.max(np.abs(np.imag(log))) > 1e-9 * max(1.0, np.max(np.abs(log))):
        raise ValueError(
            f"model: expected a discrete model with a real logarithm, found poles "
            f"{np.linalg.eigvals(model.A).tolist()}"
        )
    log = np.real(log)
    return log[:n, :n], log[:n, n:]


def to_discrete(A_c: np.ndarray, B_c: np.ndarray, like: LinearModel) -> LinearModel:
    """``(A_c, B_c)`` sampled under a zero-order hold at ``like.ts``, with ``like``'s ``C``,
    ``D`` and operating point (no noise model)."""
    from scipy.signal import cont2discrete

    A, B, _, _, _ = cont2discrete((A_c, B_c, like.C, np.array([[like.D]])), like.ts, method="zoh")
    return LinearModel(
        A=np.asarray(A, dtype=float),
        B=np.asarray(B, dtype=float),
        C=like.C,
        ts=like.ts,
        D=like.D,
        u_offset_mA=like.u_offset_mA,
        y_offset_m=like.y_offset_m,
        source=f"resampled from: {like.source}",
    )


def slowed(model: LinearModel, factor: float) -> LinearModel:
    """``model`` with every time constant ``factor`` times longer and the same DC gain: its
    continuous-time ``A_c``, ``B_c`` divided by ``factor``, sampled again at ``model.ts``."""
    if not (math.isfinite(factor) and factor > 0):
        raise ValueError(f"factor: expected a finite number > 0, found {factor!r}")
    A_c, B_c = to_continuous(model)
    return to_discrete(A_c / factor, B_c / factor, model)
