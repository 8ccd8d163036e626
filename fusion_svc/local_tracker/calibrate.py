"""``fusion-svc calibrate``: map the Xbox depth into the v2 frame, ``d_v2 = a·d_xbox + b``.

Input: simultaneous tracks of both trackers (static and moving head), from a recording
(``run.msgpack`` of :mod:`fusion_svc.record`) or from the two CSV files that
``fusion-svc export`` writes (``track.xbox360.csv``, ``track.kinect_v2.csv``). Output: ``a``
and ``b`` written as ``depth_scale`` / ``depth_offset_mm`` of ``[tracker.sensors.xbox360]`` in
a config TOML, and a report (one JSON object on stdout).

Method (pure functions, :func:`pair_tracks` and :func:`fit_calibration`):

1. **Pairs.** Frames in state ``tracking`` only. For each frame of the sparser track, the other
   track's depth is linearly interpolated at its ``t_capture`` (one monotonic clock on one
   host) when both neighbours lie within ``max_gap_s``. By default the filtered depths ``x[0]``
   are paired, with their variances ``P[0][0]``; ``signal="raw"`` pairs the measurements
   ``z`` with their ``R``.
2. **Fit.** Both depths are noisy, so ordinary least squares would shrink ``a`` by
   ``var(d)/(var(d) + σ_x²)``. Deming regression (errors in both variables, variance ratio
   ``δ = σ_y²/σ_x²`` from the mean variances of step 1) gives, with centred sums
   ``s_xx, s_yy, s_xy``:

   .. math::

       a = \\frac{s_{yy} - δ s_{xx} + \\sqrt{(s_{yy} - δ s_{xx})^2 + 4 δ s_{xy}^2}}{2 s_{xy}},
       \\qquad b = \\bar y - a \\bar x

3. **Outliers.** Starting from ``a = 1, b = median(y − x)``, pairs whose residual
   ``r = y − a x − b`` exceeds ``k·1.4826·MAD(r)`` (``k = 3``) are dropped and the fit is
   repeated until the inlier set no longer changes.
4. **Static data.** When the Xbox depths span less than ``min_span_mm`` (5–95 % range), the
   scale is not identifiable: ``a`` is kept at 1 and only ``b`` is fitted (the report says so).

The recorded Xbox track already carries the calibration in force while recording,
``d_rec = a₀ d + b₀`` (from ``--config``, default: the ``--out`` file if it exists); the fit
``d_v2 = a₁ d_rec + b₁`` is composed to ``a = a₁ a₀``, ``b = a₁ b₀ + b₁``.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import re
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..config import load_config
from ..errors import ConfigError

__all__ = [
    "Track",
    "Calibration",
    "track_from_frames",
    "tracks_from_recording",
    "track_from_csv",
    "pair_tracks",
    "fit_calibration",
    "compose",
    "write_calibration",
    "add_arguments",
    "run",
]

log = logging.getLogger(__name__)

_SENSOR_TABLE = "tracker.sensors.xbox360"


@dataclass(frozen=True, slots=True)
class Track:
    """One sensor's track: ``t`` (s, monotonic), ``d`` (mm), ``var`` (mm²), sorted by ``t``."""

    t: np.ndarray
    d: np.ndarray
    var: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, slots=True)
class Calibration:
    """Result of :func:`fit_calibration`.

    a, b : ``d_v2 = a·d_xbox + b`` (b in mm)
    residual_std_mm : standard deviation of the inlier residuals ``y − a x − b``, mm
    pairs, inliers : time-aligned pairs used / kept after outlier rejection
    span_mm : 5–95 % range of the Xbox depths, mm
    scale_fitted : False when the span was too small and ``a`` was held at 1
    variance_ratio : δ = σ_v2² / σ_xbox² used by the Deming fit
    """

    a: float
    b: float
    residual_std_mm: float
    pairs: int
    inliers: int
    span_mm: float
    scale_fitted: bool
    variance_ratio: float


# ---------------------------------------------------------------- tracks


def track_from_frames(frames: Iterable[dict[str, Any]], *, signal: str = "filtered") -> Track:
    """A :class:`Track` from track-frame maps (``tracking`` frames only).

    ``signal`` ``filtered``: ``x[0]`` with ``P[0][0]``; ``raw``: ``z`` with ``R`` (frames
    without ``z`` are skipped). Frames missing the keys or with non-finite values are skipped.
    """
    if signal not in ("filtered", "raw"):
        raise ConfigError(f"calibrate: signal expected 'filtered' or 'raw', found {signal!r}")
    rows: list[tuple[float, float, float]] = []
    for f in frames:
        if f.get("state", "tracking") != "tracking":
            continue
        try:
            t = float(f["t_capture"])
            if signal == "filtered":
                d, v = float(f["x"][0]), float(f["P"][0][0])
            else:
                if f.get("z") is None:
                    continue
                d, v = float(f["z"]), float(f["R"])
        except (KeyError, TypeError, ValueError, IndexError):
            continue
        if math.isfinite(t) and math.isfinite(d) and math.isfinite(v) and v > 0:
            rows.append((t, d, v))
    rows.sort()
    a = np.array(rows, dtype=np.float64).reshape(-1, 3)
    return Track(a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy())


def tracks_from_recording(
    path: str | os.PathLike, *, signal: str = "filtered"
) -> tuple[Track, Track]:
    """``(xbox360, kinect_v2)`` tracks of a recording (records ``{"pipe", "t_rx", "frame"}``)."""
    from ..recording import read_recording

    records, dec = read_recording(path)
    if dec.garbage_bytes:
        log.warning("calibrate: skipped %d garbage byte(s) in %s", dec.garbage_bytes, path)
    by_sensor: dict[str, list[dict[str, Any]]] = {"xbox360": [], "kinect_v2": []}
    for r in records:
        f = r.get("frame")
        if isinstance(f, dict) and f.get("type") == "track" and f.get("sensor") in by_sensor:
            by_sensor[f["sensor"]].append(f)
    return (
        track_from_frames(by_sensor["xbox360"], signal=signal),
        track_from_frames(by_sensor["kinect_v2"], signal=signal),
    )


def _nested(row: dict[str, str]) -> dict[str, Any]:
    """A flattened export row (``x[0]``, ``P[0][0]``) back into a frame-like map."""

    def num(key: str) -> float | None:
        v = row.get(key)
        return None if v in (None, "") else float(v)

    return {
        "t_capture": num("t_capture"),
        "x": [num("x[0]"), num("x[1]")],
        "P": [[num("P[0][0]"), None], [None, None]],
        "z": num("z"),
        "R": num("R"),
        "state": row.get("state") or "tracking",
    }


def track_from_csv(path: str | os.PathLike, *, signal: str = "filtered") -> Track:
    """A :class:`Track` from a CSV written by ``fusion-svc export`` (columns ``t_capture``,
    ``x[0]``, ``P[0][0]``, ``z``, ``R``, ``state``).

    Raises
    ------
    ConfigError
        The file cannot be read, lacks the needed columns, or has a malformed number.
    """
    p = Path(path)
    need = {"t_capture"} | ({"x[0]", "P[0][0]"} if signal == "filtered" else {"z", "R"})
    try:
        with p.open(newline="") as fh:
            reader = csv.DictReader(fh)
            missing = need - set(reader.fieldnames or ())
            if missing:
                raise ConfigError(
                    f"calibrate: {p}: expected columns {sorted(need)}, missing {sorted(missing)}"
                )
            frames = []
            for n, row in enumerate(reader, start=2):
                try:
                    frames.append(_nested(row))
                except ValueError:
                    raise ConfigError(
                        f"calibrate: {p}: line {n}: malformed number in "
                        f"{ {k: row.get(k) for k in sorted(need)} }"
                    ) from None
    except OSError as exc:
        raise ConfigError(f"calibrate: cannot read {p}: {exc.strerror}") from None
    return track_from_frames(frames, signal=signal)


# ---------------------------------------------------------------- pure fit


def pair_tracks(
    xbox: Track, v2: Track, *, max_gap_s: float = 0.1
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Time-aligned pairs ``(x_xbox, y_v2, mean var_xbox, mean var_v2)`` (see module notes)."""
    if len(xbox) < 2 or len(v2) < 2:
        return np.empty(0), np.empty(0), math.nan, math.nan
    base, other = (xbox, v2) if len(xbox) <= len(v2) else (v2, xbox)
    left = np.searchsorted(other.t, base.t, side="right") - 1  # last sample at or before t
    right = np.searchsorted(other.t, base.t, side="left")  # first sample at or after t
    ok = (left >= 0) & (right < len(other))
    left, right = np.clip(left, 0, len(other) - 1), np.clip(right, 0, len(other) - 1)
    ok &= (base.t - other.t[left] <= max_gap_s) & (other.t[right] - base.t <= max_gap_s)
    if not ok.any():
        return np.empty(0), np.empty(0), math.nan, math.nan
    d_other = np.interp(base.t[ok], other.t, other.d)
    v_other = np.interp(base.t[ok], other.t, other.var)
    d_base, v_base = base.d[ok], base.var[ok]
    if base is xbox:
        return d_base, d_other, float(np.mean(v_base)), float(np.mean(v_other))
    return d_other, d_base, float(np.mean(v_other)), float(np.mean(v_base))


def _deming(x: np.ndarray, y: np.ndarray, delta: float) -> tuple[float, float]:
    mx, my = float(np.mean(x)), float(np.mean(y))
    sxx = float(np.mean((x - mx) ** 2))
    syy = float(np.mean((y - my) ** 2))
    sxy = float(np.mean((x - mx) * (y - my)))
    if abs(sxy) < 1e-12:
        raise ConfigError(
            "calibrate: the two depths do not co-vary (no common motion); record a moving head"
        )
    u = syy - delta * sxx
    a = (u + math.sqrt(u * u + 4.0 * delta * sxy * sxy)) / (2.0 * sxy)
    return a, my - a * mx


def fit_calibration(
    x: np.ndarray,
    y: np.ndarray,
    *,
    variance_ratio: float = 1.0,
    k: float = 3.0,
    min_span_mm: float = 5.0,
    min_pairs: int = 30,
    max_iter: int = 20,
) -> Calibration:
    """Robust Deming fit of ``y = a x + b`` (see the module notes).

    Parameters
    ----------
    x, y : paired depths, mm (Xbox, v2)
    variance_ratio : δ = σ_y² / σ_x² (> 0)
    k : outlier threshold in robust standard deviations
    min_span_mm : below this 5–95 % span of ``x`` only ``b`` is fitted (``a = 1``)
    min_pairs : fewer pairs (or inliers) than this is an error

    Raises
    ------
    ConfigError
        Too few pairs, or data that cannot determine the fit.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x, y: expected two 1-D arrays of one length, found {x.shape}, {y.shape}")
    if x.size < min_pairs:
        raise ConfigError(
            f"calibrate: expected at least {min_pairs} time-aligned pairs of "
            f"tracking frames, found {x.size}"
        )
    if not (math.isfinite(variance_ratio) and variance_ratio > 0):
        variance_ratio = 1.0
    lo, hi = np.percentile(x, [5.0, 95.0])
    span = float(hi - lo)
    fit_scale = span >= min_span_mm
    a, b = 1.0, float(np.median(y - x))
    keep = np.ones(x.size, dtype=bool)
    for _ in range(max_iter):
        r = y - (a * x + b)
        sigma = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        new = np.abs(r - np.median(r)) <= k * max(sigma, 1e-6)
        if new.sum() < min_pairs:
            raise ConfigError(
                f"calibrate: only {int(new.sum())} pairs survive outlier "
                f"rejection (need {min_pairs})"
            )
        if fit_scale:
            a, b = _deming(x[new], y[new], variance_ratio)
        else:
            a, b = 1.0, float(np.mean(y[new] - x[new]))
        if np.array_equal(new, keep):
            break
        keep = new
    res = y[keep] - (a * x[keep] + b)
    dof = max(int(keep.sum()) - (2 if fit_scale else 1), 1)
    return Calibration(
        float(a),
        float(b),
        float(math.sqrt(float(np.sum(res**2)) / dof)),
        int(x.size),
        int(keep.sum()),
        span,
        fit_scale,
        float(variance_ratio),
    )


def compose(fit: Calibration, a0: float, b0: float) -> tuple[float, float]:
    """The calibration of the raw Xbox depth, given the fit on tracks recorded with
    ``(a0, b0)`` in force: ``a = a₁ a₀``, ``b = a₁ b₀ + b₁``."""
    return fit.a * a0, fit.a * b0 + fit.b


# ---------------------------------------------------------------- config file

_HEADER = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")


def _set_keys(text: str, table: str, values: dict[str, float]) -> str:
    """``text`` (TOML) with ``key = value`` set in ``[table]`` (added if absent)."""
    lines = text.splitlines()
    start = next(
        (
            i
            for i, ln in enumerate(lines)
            if (m := _HEADER.match(ln)) and re.sub(r"\s+", "", m.group(1)) == table
        ),
        None,
    )
    rendered = {k: f"{k} = {v!r}" for k, v in values.items()}
    if start is None:
        block = (
            ([""] if lines and lines[-1].strip() else []) + [f"[{table}]"] + list(rendered.values())
        )
        return "\n".join(lines + block) + "\n"
    end = next(
        (i for i in range(start + 1, len(lines)) if lines[i].lstrip().startswith("[")), len(lines)
    )
    done = set()
    for i in range(start + 1, end):
        m = re.match(r"^\s*([A-Za-z0-9_]+)\s*=", lines[i])
        if m and m.group(1) in rendered:
            lines[i] = rendered[m.group(1)]
            done.add(m.group(1))
    missing = [rendered[k] for k in rendered if k not in done]
    insert_at = end
    while insert_at > start + 1 and not lines[insert_at - 1].strip():
        insert_at -= 1
    lines[insert_at:insert_at] = missing
    return "\n".join(lines) + "\n"


def write_calibration(path: str | os.PathLike, a: float, b: float) -> None:
    """Set ``depth_scale = a`` and ``depth_offset_mm = b`` of ``[tracker.sensors.xbox360]``
    in the TOML file ``path`` (created if absent), keeping the rest of the file.

    The result is re-read with :func:`~fusion_svc.config.load_config` before it replaces the
    file (atomically), so a file the edit cannot handle (the keys set elsewhere, e.g. as an
    inline table) is refused, not corrupted.

    Raises
    ------
    ConfigError
        The file is not valid config before or after the edit, or the values did not land.
    """
    p = Path(path)
    text = p.read_text() if p.exists() else ""
    if text:
        load_config(p)  # refuse to edit a file that is already broken
    new = _set_keys(text, _SENSOR_TABLE, {"depth_scale": float(a), "depth_offset_mm": float(b)})
    tmp = p.with_name(p.name + ".calibrate-tmp")
    tmp.write_text(new)
    try:
        cfg = load_config(tmp)
        got = cfg.tracker.sensors["xbox360"]
        if not (math.isclose(got.depth_scale, a) and math.isclose(got.depth_offset_mm, b)):
            raise ConfigError(
                f"calibrate: could not set [{_SENSOR_TABLE}] in {p} (the keys "
                "are defined another way there); set depth_scale = "
                f"{a!r} and depth_offset_mm = {b!r} by hand"
            )
        os.replace(tmp, p)
    except ConfigError as exc:
        tmp.unlink(missing_ok=True)
        raise ConfigError(
            f"calibrate: editing {p} would break it ({exc}); set "
            f"[{_SENSOR_TABLE}] depth_scale = {a!r}, depth_offset_mm = {b!r} "
            "by hand"
        ) from None


# ---------------------------------------------------------------- command


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``fusion-svc calibrate``."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--recording", metavar="FILE", help="run.msgpack with both trackers")
    src.add_argument(
        "--csv",
        nargs=2,
        metavar=("XBOX_CSV", "V2_CSV"),
        help="track.xbox360.csv and track.kinect_v2.csv from `fusion-svc export`",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="CONFIG.toml",
        help="config file to write depth_scale/depth_offset_mm into",
    )
    p.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="config the trackers ran with while recording (default: --out if it exists)",
    )
    p.add_argument(
        "--signal",
        choices=("filtered", "raw"),
        default="filtered",
        help="pair the filtered depths x[0] (default) or the measurements z",
    )
    p.add_argument(
        "--max-gap-s",
        type=float,
        default=0.1,
        help="longest gap bridged when aligning the tracks in time, s",
    )
    p.add_argument("--dry-run", action="store_true", help="report only, write nothing")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def run(args: argparse.Namespace) -> int:
    """Fit, report (JSON on stdout) and write the calibration."""
    if not (0 < args.max_gap_s <= 10):
        raise ConfigError(f"--max-gap-s: expected 0 < s <= 10, found {args.max_gap_s!r}")
    if args.recording:
        xbox, v2 = tracks_from_recording(args.recording, signal=args.signal)
    else:
        xbox = track_from_csv(args.csv[0], signal=args.signal)
        v2 = track_from_csv(args.csv[1], signal=args.signal)
    base_path = args.config or (args.out if Path(args.out).exists() else None)
    base = load_config(base_path).tracker.sensors["xbox360"]
    x, y, vx, vy = pair_tracks(xbox, v2, max_gap_s=args.max_gap_s)
    fit = fit_calibration(x, y, variance_ratio=vy / vx if vx > 0 else 1.0)
    a, b = compose(fit, base.depth_scale, base.depth_offset_mm)
    report = {
        "depth_scale": a,
        "depth_offset_mm": b,
        "fit": asdict(fit),
        "recorded_with": {"depth_scale": base.depth_scale, "depth_offset_mm": base.depth_offset_mm},
        "frames": {"xbox360": len(xbox), "kinect_v2": len(v2)},
        "signal": args.signal,
        "out": None if args.dry_run else str(args.out),
    }
    if not fit.scale_fitted:
        log.warning(
            "calibrate: the Xbox depth spans only %.1f mm: scale not identifiable, "
            "only the offset was fitted (record a moving head for the scale)",
            fit.span_mm,
        )
    if not args.dry_run:
        write_calibration(args.out, a, b)
    log.info(
        "calibrate: d_v2 = %.5f·d_xbox %+.2f mm (residual std %.2f mm, %d/%d pairs)%s",
        a,
        b,
        fit.residual_std_mm,
        fit.inliers,
        fit.pairs,
        "" if args.dry_run else f"; written to {args.out}",
    )
    json.dump(report, sys.stdout)
    sys.stdout.write("\n")
    return 0
