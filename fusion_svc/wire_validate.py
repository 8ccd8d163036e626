"""Validation of an untrusted decoded map into a frame: :func:`from_map` and its field checks.

One of the parts of :mod:`fusion_svc.wire`, which re-exports :func:`from_map`; import it from
there. This part is the map → frame direction: the plausibility bounds (a value outside them
is a broken or hostile writer, not a measurement) and one small check per kind of field (a
number in range and finite, an integer that is no bool nor float, a choice, a short text, a
vector, a positive definite 2×2 covariance, an optional, a bool, a free-text reason, a driver
current). The checks are private and have no other user, so they live here beside it. Every
refusal is a :class:`~fusion_svc.errors.FrameError` whose message names the frame type, the
key, the expected and the found value. Pure: no I/O, no bytes.
"""

from __future__ import annotations

import math
from typing import Any

from .errors import FrameError
from .wire_frames import (
    ACTUATOR_STATES,
    DETECTORS,
    MODES,
    SCHEMA_VERSION,
    TRACK_STATES,
    ActuatorFrame,
    BeamFrame,
    CommandFrame,
    Frame,
    SetpointFrame,
    TrackFrame,
)

__all__ = ["from_map"]

# Plausibility bounds. A value outside them is a broken or hostile writer, not a measurement.
_DEPTH_MM = (0.0, 10_000.0)
_RATE_MM_S = (-100_000.0, 100_000.0)
_VAR_MAX = 1e12
#: the smallest variance a covariance may claim (mm², mm²/s²): 0.001 mm of depth standard
#: deviation is far below any camera's; a smaller one is a broken filter, not a good track
_VAR_MIN = 1e-6
_CURRENT_MA = (-1000.0, 1000.0)
_MOVE_MM = (-_DEPTH_MM[1], _DEPTH_MM[1])
_TIME_S = (0.0, 1e12)
#: a valve driver current as applied, mA (both >= 0)
_DRIVER_MA = (0.0, 1000.0)
_REASON_MAX = 240


def _get(m: dict, key: str) -> Any:
    if key not in m:
        raise FrameError(f"{m.get('type', '?')} frame: missing key {key!r}")
    return m[key]


def _num(m: dict, key: str, lo: float, hi: float, value: Any = None) -> float:
    v = _get(m, key) if value is None else value
    # bool first: Python's bool is an int, msgpack's true/false are not numbers
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise FrameError(f"{m.get('type')} frame: {key} expected a number, found {_found(v)}")
    v = float(v)
    if not math.isfinite(v):
        raise FrameError(f"{m.get('type')} frame: {key} expected finite, found {v!r}")
    if not lo <= v <= hi:
        raise FrameError(f"{m.get('type')} frame: {key} expected in [{lo:g}, {hi:g}], found {v:g}")
    return v


def _found(v: Any) -> str:
    """A found value for a message, with its type: ``True (bool)``, ``1.0 (float)``."""
    return f"{v!r:.80} ({type(v).__name__})"


def _int(m: dict, key: str, lo: int, hi: int, value: Any = None) -> int:
    """An integer field: an int, not a bool (an int in Python) nor a float (even ``1.0``)."""
    v = _get(m, key) if value is None else value
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise FrameError(
            f"{m.get('type')} frame: {key} expected an int in [{lo}, {hi}], found {_found(v)}"
        )
    return v


def _ints(m: dict, key: str, n: int, lo: int, hi: int) -> tuple[int, ...]:
    """A list of ``n`` integer fields, each in ``[lo, hi]``."""
    v = _get(m, key)
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise FrameError(
            f"{m.get('type')} frame: {key} expected a list of {n} ints, found {v!r:.80}"
        )
    return tuple(_int(m, f"{key}[{i}]", lo, hi, value=e) for i, e in enumerate(v))


def _choice(m: dict, key: str, choices: tuple[str, ...]) -> str:
    v = _get(m, key)
    if v not in choices:
        raise FrameError(f"{m.get('type')} frame: {key} expected one of {choices}, found {v!r}")
    return v


def _text(m: dict, key: str) -> str:
    v = _get(m, key)
    if not isinstance(v, str) or not 0 < len(v) <= 64:
        raise FrameError(f"{m.get('type')} frame: {key} expected a short string, found {v!r}")
    return v


def _vec(
    m: dict, key: str, n: int, bounds: list[tuple[float, float]], value: Any = None
) -> tuple[float, ...]:
    v = _get(m, key) if value is None else value
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise FrameError(
            f"{m.get('type')} frame: {key} expected a list of {n} numbers, found {v!r}"
        )
    return tuple(_num(m, f"{key}[{i}]", *bounds[i], value=e) for i, e in enumerate(v))


def _cov2(m: dict, key: str) -> tuple[tuple[float, float], tuple[float, float]]:
    v = _get(m, key)
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise FrameError(f"{m.get('type')} frame: {key} expected 2x2, found {v!r}")
    rows = tuple(
        _vec(m, f"{key}[{i}]", 2, [(-_VAR_MAX, _VAR_MAX)] * 2, value=v[i]) for i in range(2)
    )
    (a, b), (c, d) = rows
    # positive definite, each variance at least _VAR_MIN, the correlation short of ±1: a
    # singular P (P = 0 passed before) makes a fusion trust the track infinitely
    if (
        not (a >= _VAR_MIN and d >= _VAR_MIN)
        or abs(b - c) > 1e-6 * max(1.0, abs(b))
        or b * b >= a * d * (1.0 - 1e-9)
    ):
        raise FrameError(
            f"{m.get('type')} frame: {key} expected a symmetric positive definite 2x2 "
            f"(variances >= {_VAR_MIN:g}), found {[list(r) for r in rows]}"
        )
    return rows  # type: ignore[return-value]


def _optional(m: dict, key: str, parse):
    if _get(m, key) is None:
        return None
    return parse()


def _bool(m: dict, key: str) -> bool:
    v = _get(m, key)
    if not isinstance(v, bool):
        raise FrameError(f"{m.get('type')} frame: {key} expected a bool, found {v!r}")
    return v


def _words(m: dict, key: str, *, required: bool = True) -> str:
    """A free-text reason: a string of at most ``_REASON_MAX`` characters ('' allowed)."""
    v = _get(m, key) if required else m.get(key, "")
    if not isinstance(v, str) or len(v) > _REASON_MAX:
        raise FrameError(
            f"{m.get('type')} frame: {key} expected a string of at most {_REASON_MAX} "
            f"characters, found {v!r:.80}"
        )
    return v


def _current(m: dict, key: str, *, required: bool = True) -> float | None:
    """A driver current, mA in [0, 1000], or None (nil: unknown; absent too, if optional)."""
    if not required and key not in m:
        return None
    return _optional(m, key, lambda: _num(m, key, *_DRIVER_MA))


def _common(m: dict) -> dict[str, Any]:
    v = _get(m, "v")
    # by type, not by ==: true == 1 and 1.0 == 1 in Python, and neither is the schema version
    if type(v) is not int or v != SCHEMA_VERSION:
        raise FrameError(
            f"{m.get('type', '?')} frame: v expected the integer {SCHEMA_VERSION}, "
            f"found {_found(v)}"
        )
    return {
        "src": _text(m, "src"),
        "seq": _int(m, "seq", 0, 2**63 - 1),
        "t_send": _num(m, "t_send", *_TIME_S),
    }


def from_map(m: Any) -> Frame:
    """Validate a decoded msgpack map and build its frame.

    Unknown keys are ignored. Raises :class:`FrameError` on a missing or ill-typed key, NaN/inf,
    or a value out of range, with a message naming the key, the expected and the found value.
    """
    if not isinstance(m, dict):
        raise FrameError(f"frame: expected a map, found {type(m).__name__}")
    kind = _get(m, "type")
    if kind == "track":
        return TrackFrame(
            **_common(m),
            sensor=_text(m, "sensor"),
            t_capture=_num(m, "t_capture", *_TIME_S),
            x=_vec(m, "x", 2, [_DEPTH_MM, _RATE_MM_S]),  # type: ignore[arg-type]
            P=_cov2(m, "P"),
            z=_optional(m, "z", lambda: _num(m, "z", *_DEPTH_MM)),
            R=_num(m, "R", 1e-9, _VAR_MAX),
            K=_optional(m, "K", lambda: _vec(m, "K", 2, [(-1e6, 1e6)] * 2)),
            state=_choice(m, "state", TRACK_STATES),
            face=_optional(m, "face", lambda: _ints(m, "face", 4, 0, 100_000)),
            fps=_num(m, "fps", 0.0, 10_000.0),
            detector=_choice(m, "detector", DETECTORS),
        )
    if kind == "command":
        beam_hold = _bool(m, "beam_hold")
        return CommandFrame(
            **_common(m),
            t_capture=_num(m, "t_capture", *_TIME_S),
            u_mA=_num(m, "u_mA", *_CURRENT_MA),
            mode=_choice(m, "mode", MODES),
            beam_hold=beam_hold,
            ref_mm=_num(m, "ref_mm", *_DEPTH_MM),
            est_mm=_num(m, "est_mm", *_DEPTH_MM),
        )
    if kind == "setpoint":
        given = [k for k in ("ref_mm", "by_mm") if k in m]
        if len(given) != 1:
            raise FrameError(
                "setpoint frame: expected exactly one of 'ref_mm' (absolute) or 'by_mm' "
                f"(relative), found {' and '.join(given) if given else 'neither'}"
            )
        if given == ["ref_mm"]:
            return SetpointFrame(**_common(m), ref_mm=_num(m, "ref_mm", *_DEPTH_MM))
        return SetpointFrame(**_common(m), by_mm=_num(m, "by_mm", *_MOVE_MM))
    if kind == "beam":
        return BeamFrame(
            **_common(m),
            permit=_bool(m, "permit"),
            reason=_words(m, "reason"),
            detail=_words(m, "detail", required=False),
        )
    if kind == "actuator":
        return ActuatorFrame(
            **_common(m),
            state=_choice(m, "state", ACTUATOR_STATES),
            inlet_mA=_current(m, "inlet_mA"),
            outlet_mA=_current(m, "outlet_mA"),
            reason=_words(m, "reason"),
            cmd_inlet_mA=_current(m, "cmd_inlet_mA", required=False),
            cmd_outlet_mA=_current(m, "cmd_outlet_mA", required=False),
        )
    raise FrameError(
        f"frame: type expected 'track', 'command', 'setpoint', 'beam' or 'actuator', found {kind!r}"
    )
