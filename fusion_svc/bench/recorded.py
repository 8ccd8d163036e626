"""Every fusion method on a recorded simulated run (``fusion-svc bench fusion --recording``).

The bench's scenarios (:mod:`fusion_svc.bench.scenarios`) simulate the trackers with Gaussian
noise. A recording of the whole set on the simulated testbed (``fusion-svc demo`` writes
``DIR/run.msgpack``) holds what the real trackers sent: Haar detection on the synthetic
images, depth at the detected eyes, Xbox quantisation, dropouts and the cameras' warm-up
drift, with the head moved by the closed loop. Its ``world`` records hold the true depth.

The recorded track frames are fed to each method in their send order and central's tick is
run as the bench runs it (:func:`fusion_svc.bench.scoring.score_runs`: safety gate,
disagreement test, shifted camera left out; the first 3 s not scored, or more on request:
the filters still see every frame from the start). The true rate is the slope of the true
depth over ±``TS``; the true depth is the world samples joined linearly (the sim cameras see
each plant step held, so the truth leads them by up to one step, ~0.05 mm here). Times are
shifted so that the first capture is 0.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..central.fusion import METHODS
from ..errors import ConfigError, FrameError
from ..recording import read_recording
from ..report import world_samples
from ..wire import TrackFrame, from_map
from .scenarios import TS, Scenario
from .scoring import WARMUP_S, score_runs

__all__ = ["recorded_run", "score_recording"]

log = logging.getLogger(__name__)

#: the least a recording must hold to be scored, after the part not scored, s
_MIN_SCORED_S = 5.0


def recorded_run(path: str | Path) -> tuple[Scenario, list[TrackFrame], int]:
    """A recording as a bench run.

    Parameters
    ----------
    path : the recording (``fusion-svc record`` / ``demo``: ``run.msgpack``)

    Returns
    -------
    scenario : its truth ``(d mm, ḋ mm/s)`` at time ``t`` s since the first capture, and
        ``duration_s`` up to the last frame sent (within the truth's span)
    frames : its track frames in send order, times shifted by the first capture
    bad : track-pipe records that were not valid track frames (skipped)

    Raises :class:`ConfigError` if the file cannot be read, holds fewer than two valid
    ``world`` records (not a simulated run) or no track frames.
    """
    records, _ = read_recording(path)
    world = world_samples(records)
    if len(world) < 2:
        raise ConfigError(
            f"recording {path}: no 'world' records (the true depth): only a run "
            "on the simulated testbed can be scored"
        )
    frames: list[TrackFrame] = []
    bad = 0
    for r in records:
        if not str(r.get("pipe", "")).startswith("track."):
            continue
        try:
            f = from_map(r.get("frame"))
        except FrameError:
            bad += 1
            continue
        if isinstance(f, TrackFrame):
            frames.append(f)
        else:
            bad += 1
    if not frames:
        raise ConfigError(f"recording {path}: no track frames")
    t0 = min(f.t_capture for f in frames)
    frames = sorted(
        (replace(f, t_send=f.t_send - t0, t_capture=f.t_capture - t0) for f in frames),
        key=lambda f: f.t_send,
    )
    wt = np.array([float(w["t"]) for w in world]) - t0
    wd = np.array([float(w["depth_mm"]) for w in world])

    def truth(t: float) -> tuple[float, float]:
        d = float(np.interp(t, wt, wd))
        v = float(np.interp(t + TS, wt, wd) - np.interp(t - TS, wt, wd)) / (2 * TS)
        return d, v

    # truth is held outside the world samples' span: score only inside it
    end = min(frames[-1].t_send, float(wt[-1]) - TS)
    return Scenario(Path(path).name, truth, duration_s=end), frames, bad


def score_recording(
    path: str | Path,
    *,
    methods: tuple[str, ...] = METHODS,
    skip_s: float = 0.0,
    variants: Mapping[str, tuple[str, Any]] | None = None,
) -> dict[str, Any]:
    """Every method of ``methods`` on a recording (see the module docstring).

    Parameters
    ----------
    path : the recording
    methods : fusion method names
    skip_s : float, s since the first capture: score from ``max(3 s, skip_s)`` on (the
        filters are fed every frame from the start)
    variants : name → ``(method, params)``: further settings of a method, scored beside
        ``methods`` under their own names (e.g. ``adaptive+``, the slow-error states)

    Returns
    -------
    A JSON-ready dict: ``path``, ``duration_s``, ``track_frames``, ``bad_frames_skipped``,
    ``scored_from_s`` and ``methods``: per method the metrics of
    :func:`fusion_svc.bench.scoring.score_runs` and, when ``centralized`` is among
    ``methods``, ``rmse_ratio_vs_centralized``. A recording that holds less than 5 s to
    score, or no fused estimate there, is not scored: ``methods`` is then a string saying why.
    """
    sc, frames, bad = recorded_run(path)
    score_from = max(WARMUP_S, skip_s)
    out: dict[str, Any] = {
        "path": str(path),
        "duration_s": round(sc.duration_s, 2),
        "track_frames": len(frames),
        "bad_frames_skipped": bad,
        "scored_from_s": score_from,
        "methods": {},
    }
    if sc.duration_s - score_from < _MIN_SCORED_S:
        out["methods"] = (
            f"not scored: {sc.duration_s:.1f} s recorded, less than "
            f"{score_from + _MIN_SCORED_S:g} s"
        )
        return out
    try:
        res = {m: score_runs(m, [(sc, frames)], score_from=score_from) for m in methods}
        for name, (m, params) in (variants or {}).items():
            res[name] = score_runs(m, [(sc, frames)], params=params, score_from=score_from)
    except ValueError as exc:
        out["methods"] = f"not scored: {exc}"
        return out
    ref = res.get("centralized", {}).get("rmse_mm")
    for m, r in res.items():
        row = {k: round(v, 5) for k, v in r.items()}
        if ref:
            row["rmse_ratio_vs_centralized"] = round(r["rmse_mm"] / ref, 5)
        out["methods"][m] = row
    log.info(
        "bench fusion: recording %s from %g s: %s",
        path,
        score_from,
        "  ".join(
            f"{m} {r['rmse_mm']:.3f} mm NEES {r['nees_mean']:.2f}/{r['nees_in_bounds']:.2f}"
            for m, r in res.items()
        ),
    )
    return out
