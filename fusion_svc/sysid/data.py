"""Identification data files: one number a line, no header (the format of the real data).

Blank lines are skipped; anything else that is not a finite number is an error naming the
file and the line. Pure helpers for detrending and splitting live here too.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError

__all__ = ["read_column", "write_column", "Detrended", "detrend", "split_index"]


def read_column(path: str | os.PathLike, *, what: str = "data") -> np.ndarray:
    """Read a one-number-a-line file into a float array.

    Raises
    ------
    ConfigError
        missing file, empty file, or a line that is not a finite number (names file and line).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{what} file {p}: not found") from None
    except (IsADirectoryError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{what} file {p}: cannot read it as text ({exc})") from None
    values: list[float] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if "," in s:
            s = s.split(",")[0].strip()  # tolerate a trailing comma from spreadsheet exports
        try:
            v = float(s)
        except ValueError:
            raise ConfigError(
                f"{what} file {p}, line {lineno}: expected one number, found {line.strip()[:40]!r}"
            ) from None
        if not math.isfinite(v):
            raise ConfigError(
                f"{what} file {p}, line {lineno}: expected a finite number, found {line.strip()!r}"
            )
        values.append(v)
    if not values:
        raise ConfigError(f"{what} file {p}: no numbers in it")
    return np.asarray(values, dtype=float)


def write_column(path: str | os.PathLike, values: np.ndarray, *, fmt: str = "%.6f") -> Path:
    """Write ``values`` one number a line; returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(p, np.asarray(values, dtype=float).ravel(), fmt=fmt)
    return p


@dataclass(frozen=True, slots=True)
class Detrended:
    """Deviations ``u − u_off``, ``y − y_off`` and the removed offsets (in the data's units).

    With ``kind='linear'`` the offsets are the trend lines' values at sample 0 and
    ``u_slope``/``y_slope`` the slopes per sample.
    """

    u: np.ndarray
    y: np.ndarray
    u_offset: float
    y_offset: float
    u_slope: float = 0.0
    y_slope: float = 0.0


def detrend(u: np.ndarray, y: np.ndarray, *, kind: str = "constant") -> Detrended:
    """Remove the means (``kind='constant'``) or least-squares lines (``'linear'``)."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if kind == "constant":
        return Detrended(u - u.mean(), y - y.mean(), float(u.mean()), float(y.mean()))
    if kind == "linear":
        k = np.arange(u.size, dtype=float)
        pu = np.polyfit(k, u, 1)
        py = np.polyfit(k, y, 1)
        return Detrended(
            u - np.polyval(pu, k),
            y - np.polyval(py, k),
            float(pu[1]),
            float(py[1]),
            float(pu[0]),
            float(py[0]),
        )
    raise ConfigError(f"detrend: expected 'constant' or 'linear', found {kind!r}")


def split_index(n: int, split: float) -> int:
    """Number of samples in the estimation part: ``round(split · n)``; both parts non-empty."""
    if not 0.0 < split < 1.0:
        raise ConfigError(f"--split: expected a fraction in (0, 1), found {split!r}")
    k = int(round(split * n))
    if k < 1 or k >= n:
        raise ConfigError(f"--split {split}: leaves an empty part of {n} samples")
    return k
