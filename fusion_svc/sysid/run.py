"""Play an excitation signal open loop and record input and output at Ts.

Two rigs, one result (``u`` applied in period k, ``y`` measured at the start of period k, so
``y(k)`` depends on ``u`` up to ``k − 1``):

``plant_only`` (pure, no processes)
    Steps :class:`fusion_svc.sim.plant.BladderPlant` directly; ``y`` is the true depth plus
    white Gaussian noise of standard deviation ``noise_std_mm`` (default 2.75 mm, the fused
    noise of the two sim cameras: (1/22.7 + 1/11.5)^−½).
``play_on_testbed`` (I/O: processes and pipes)
    Acts as an open-loop *central*: starts ``python -m fusion_svc up --sim --no-central
    --fifo-dir DIR`` (or without ``--sim`` for the hardware), writes one
    :class:`~fusion_svc.wire.CommandFrame` (src ``sysid``, mode ``track``, ``u_mA`` = the signal,
    ``beam_hold`` False) to ``DIR/command`` every Ts, reads ``track.xbox360`` and
    ``track.kinect_v2`` and records, every Ts, the newest tracks fused by inverse-variance
    weighting (:func:`fusion_svc.central.fusion.make_fuser` ``'naive'``, each track predicted
    to the sample instant). The supervisor is stopped (SIGTERM, grace, SIGKILL) and reaped
    whatever happens.

Every command is sent on one clock grid ``t₀ + j·Ts`` from the very first (start-up) one, and
the set first settles (``DEFAULT_SETTLE_S``) at the signal's mean, so the recording starts from
a steady state, not with the bladder's slow transient. On the sim the rig checks itself: the
world's command in force at each sample (``applied``), watchdog trips, samples at a travel stop,
and the true depth against the plant replayed once per delivered command (:func:`replay_check`);
:func:`predict_travel` tells before a run whether a signal drives the head to a stop.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ConfigError, DeviceError
from ..sim.plant import BladderPlant, Valve
from .data import write_column

__all__ = [
    "Recording",
    "plant_only",
    "play_on_testbed",
    "save_recording",
    "predict_travel",
    "replay_check",
    "FUSED_NOISE_MM",
    "DEFAULT_SETTLE_S",
]

log = logging.getLogger(__name__)

#: standard deviation of the fused sim-camera noise, mm: (1/22.7 + 1/11.5)^(-1/2)
FUSED_NOISE_MM = float((1.0 / 22.7 + 1.0 / 11.5) ** -0.5)
SENSORS = ("xbox360", "kinect_v2")
#: s, default settle time before recording: 5 time constants of the bladder's slowest mode
#: (1/σ = −Ts/ln|p| ≈ 8.2 s for the published poles) and 5 of the sim cameras' warm-up drift
#: (10 s); a shorter settle leaves a start transient that biases the fit
DEFAULT_SETTLE_S = 60.0


@dataclass(frozen=True, slots=True)
class Recording:
    """u : mA commanded each period; y : mm measured; truth : mm true depth (sim) or None;
    meta : what, where and how (JSON-able); applied : mA, the signed valve command the sim
    world had in force at each sample instant (``applied[k]`` should be ``u[k − 1]``), or None."""

    u: np.ndarray
    y: np.ndarray
    truth: np.ndarray | None
    meta: dict
    applied: np.ndarray | None = None


def plant_only(
    u: np.ndarray,
    *,
    plant: BladderPlant | None = None,
    noise_std_mm: float = FUSED_NOISE_MM,
    seed: int = 0,
    settle_s: float = DEFAULT_SETTLE_S,
) -> Recording:
    """Play ``u`` (mA, one value per period) on a :class:`BladderPlant`, as the process rig does.

    From rest (the operating point), the plant first gets the settle commands of
    :func:`play_on_testbed` (``settle_s`` at the signal's mean, then a ramp to ``u[0]``),
    unrecorded; then ``y(k) = depth(x(k)) + n(k)``, ``n ~ N(0, noise_std_mm²)`` from
    PCG64(seed), ``x(k+1) = step(x(k), u(k))``.
    """
    if noise_std_mm < 0.0:
        raise ConfigError(f"--noise-mm: expected >= 0, found {noise_std_mm}")
    if settle_s < 0.0:
        raise ConfigError(f"--settle: expected >= 0 s, found {settle_s}")
    plant = plant or BladderPlant()
    u = np.asarray(u, dtype=float).ravel()
    s = plant.rest_state()
    for c in _settle_ramp(u, ts=plant.model.ts, settle_s=settle_s):
        s = plant.step(s, float(c))
    truth = np.empty(u.size)
    lo, hi = plant.limits_mm
    at_limit = 0
    for k, uk in enumerate(u):
        truth[k] = s.depth_mm
        at_limit += not lo < s.depth_mm < hi
        s = plant.step(s, float(uk))
    rng = np.random.Generator(np.random.PCG64(seed))
    y = truth + noise_std_mm * rng.standard_normal(u.size)
    meta = {
        "rig": "plant-only",
        "ts": plant.model.ts,
        "n": int(u.size),
        "settle_s": settle_s,
        "noise_std_mm": noise_std_mm,
        "seed": seed,
        "samples_at_travel_limit": at_limit,
        "valve": asdict(plant.valve),
        "rest_mm": plant.rest_mm,
        "rest_current_mA": plant.rest_current_mA,
        "travel_mm": plant.travel_mm,
    }
    if at_limit:
        log.warning(
            "%d of %d samples at the bladder's travel limit: those are not linear "
            "data; lower the amplitude",
            at_limit,
            u.size,
        )
    return Recording(u=u, y=y, truth=truth, meta=meta)


def _settle_ramp(u: np.ndarray, *, ts: float, settle_s: float) -> np.ndarray:
    """Commands for the settle phase: hold the signal's mean, then ramp linearly to ``u[0]``
    over the last half, so the recording does not start with a step (which, on a lightly
    damped bladder, could overshoot into the travel limit)."""
    n = max(int(round(settle_s / ts)), 0)
    hold = n // 2
    ramp = np.linspace(float(np.mean(u)), float(u[0]), n - hold) if n - hold else np.empty(0)
    return np.r_[np.full(hold, float(np.mean(u))), ramp]


def _steps(plant: BladderPlant, commands: np.ndarray) -> np.ndarray:
    """Depths (mm) of ``plant`` from its rest state: ``d[j]`` after ``j`` steps, ``j = 0 … m``."""
    s = plant.rest_state()
    d = np.empty(commands.size + 1)
    d[0] = s.depth_mm
    for j, c in enumerate(commands):
        s = plant.step(s, float(c))
        d[j + 1] = s.depth_mm
    return d


def predict_travel(
    u: np.ndarray, *, plant: BladderPlant, ts: float, settle_s: float = DEFAULT_SETTLE_S
) -> dict:
    """Where the sim plant's head would go if the experiment played ``u`` (noise-free).

    The plant starts at its operating point, holds the signal mean while the cameras start
    (taken as ``settle_s`` more), then plays the settle ramp and ``u``. Returns
    ``{"min_mm", "max_mm", "limits_mm", "samples_at_limit"}`` over the recorded part; a signal
    with samples at a travel stop gives data that are not from the linear plant (lower the
    amplitude, or move the mean).
    """
    u = np.asarray(u, dtype=float).ravel()
    pre = np.r_[
        np.full(int(round(settle_s / ts)), float(np.mean(u))),
        _settle_ramp(u, ts=ts, settle_s=settle_s),
    ]
    d = _steps(plant, np.r_[pre, u])[pre.size : pre.size + u.size]
    lo, hi = plant.limits_mm
    return {
        "min_mm": float(d.min()),
        "max_mm": float(d.max()),
        "limits_mm": [lo, hi],
        "samples_at_limit": int(np.sum((d <= lo + 1e-9) | (d >= hi - 1e-9))),
    }


def replay_check(
    delivered: np.ndarray, first: int, truth: np.ndarray, *, plant: BladderPlant
) -> dict:
    """Compare the sim world's true depth with the plant stepped once per delivered command.

    The sim plant starts from rest at the first command the actuator receives and steps once
    per Ts; the experiment sends one command per Ts, so after ``j`` commands it has taken ``j``
    steps and ``truth[k] = d[first + k]`` (``first``: commands delivered before the recording).
    Returns ``{"rms_mm", "best_lag", "rms_best_mm"}`` (lag in steps, ±3 searched): ``rms_mm``
    of a few hundredths of a mm means every command acted exactly one period, in order.
    """
    d = _steps(plant, np.asarray(delivered, dtype=float))
    t = np.asarray(truth, dtype=float)
    ok = np.isfinite(t)
    out = {}
    for lag in range(-3, 4):
        idx = first + np.arange(t.size) + lag
        m = ok & (idx >= 0) & (idx < d.size)
        if m.sum():
            out[lag] = float(np.sqrt(np.mean((t[m] - d[idx[m]]) ** 2)))
    best = min(out, key=out.get) if out else 0
    return {
        "rms_mm": out.get(0, float("nan")),
        "best_lag": int(best),
        "rms_best_mm": out.get(best, float("nan")),
    }


def _stop(proc: subprocess.Popen, grace_s: float = 10.0) -> int | None:
    """SIGTERM the supervisor's process group, wait ``grace_s``, then SIGKILL; reap it."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=5.0)
    return proc.returncode


def play_on_testbed(
    u: np.ndarray,
    *,
    ts: float,
    sim: bool = True,
    settle_s: float = DEFAULT_SETTLE_S,
    fifo_dir: str | None = None,
    startup_timeout_s: float = 60.0,
    extra_args: tuple[str, ...] = (),
    progress: Callable[[str], None] | None = None,
) -> Recording:
    """Play ``u`` open loop through the actuator of a freshly started process set.

    Every command is sent on one clock grid ``t₀ + j·Ts`` (a late turn is not made up by
    sending twice), so the sim plant, which starts at the first command and steps every Ts,
    sees each value for exactly one period. With the sim, the grid is moved once, before the
    settling, to half a period between the plant's steps (read from the world's time stamps),
    so that jitter cannot put a turn on either side of a step by chance.

    Parameters
    ----------
    u : mA, one value per period
    ts : s, sample period
    sim : start the set with ``--sim`` (the simulated testbed)
    settle_s : s, after both cameras track: hold the signal's mean, then ramp to ``u[0]``
        (the set waits at the mean while the cameras start)
    fifo_dir : pipe directory (default: a new temporary directory, removed afterwards)
    startup_timeout_s : s, give up if no camera tracks by then (DeviceError)

    Returns
    -------
    Recording; with ``sim``, ``truth`` is the world's depth and ``applied`` the command in force
    at each sample, and ``meta`` has the rig checks: ``late_commands`` (samples where
    ``applied[k] ≠ u[k − 1]``), ``late_turns`` (turns that started over Ts/2 late),
    ``watchdog_trips``, ``samples_at_travel_limit``, ``replay`` (:func:`replay_check`),
    ``read_after_step_s`` (the least and most time from a plant step to a world read, s;
    ≈ Ts/2 when the grid holds its place) and ``y_minus_truth_std_mm``.
    """
    from .. import wire
    from ..actuator.valves import ValveLimits, map_command
    from ..central.fusion import make_fuser
    from ..config import load_config
    from ..pipes import FifoReader, FifoWriter, pipe_path
    from ..status import read_status

    say = progress or (lambda line: log.info("%s", line))
    u = np.asarray(u, dtype=float).ravel()
    own_dir = fifo_dir is None
    tmp = Path(tempfile.mkdtemp(prefix="fusion-sysid-")) if own_dir else Path(fifo_dir)
    cmd = [
        sys.executable,
        "-m",
        "fusion_svc",
        "up",
        "--no-central",
        "--quiet",
        "--fifo-dir",
        str(tmp),
        "--log-dir",
        str(tmp / "logs"),
        *(("--sim",) if sim else ()),
        *extra_args,
    ]
    readers = {s: FifoReader(pipe_path(tmp, f"track.{s}")) for s in SENSORS}
    writer = FifoWriter(pipe_path(tmp, "command"), tap=False)
    proc = subprocess.Popen(cmd, start_new_session=True, stdin=subprocess.DEVNULL)
    fuser = make_fuser("naive", sigma_a2=2000.0)
    states: dict[str, str] = {}
    world = None
    delivered: list[float] = []
    limits = ValveLimits()
    try:
        if sim:
            from ..sim.world import WorldReader, world_path

            world = WorldReader(world_path(tmp))

        def poll() -> None:
            for r in readers.values():
                for f in r.read():
                    if isinstance(f, wire.TrackFrame):
                        fuser.add(f)
                        states[f.sensor] = f.state

        def send(value: float, est: float) -> None:
            now = time.monotonic()
            if writer.send(
                wire.CommandFrame(
                    src="sysid",
                    seq=writer.next_seq,
                    t_send=now,
                    t_capture=now,
                    u_mA=float(value),
                    mode="track",
                    beam_hold=False,
                    ref_mm=est,
                    est_mm=est,
                )
            ):
                delivered.append(map_command(float(value), "track", limits).signed_mA)

        late_turns = 0
        t_next = time.monotonic()

        def wait_turn() -> None:
            """Sleep to the next grid instant; a turn over Ts/2 late is counted, not doubled."""
            nonlocal t_next, late_turns
            t_next += ts
            lag = t_next - time.monotonic()
            if lag > 0:
                time.sleep(lag)
            elif -lag > 0.5 * ts:
                late_turns += 1

        def align_to_plant() -> None:
            """Move the turns half a period off the sim plant's steps: a turn that reads the
            world and sends as the plant steps would see the step on one side of it or the
            other by chance (the recording one step off, or a command one step late)."""
            nonlocal t_next
            w = world.read() if world is not None else None
            if w is None:
                return
            now = time.monotonic()
            n = math.floor((now - w.t) / ts - 0.5) + 1  # next half-period after now
            t_next = w.t + (n + 0.5) * ts - ts  # wait_turn adds one ts

        t_start = time.monotonic()
        say(f"started {' '.join(cmd)} (pid {proc.pid}); waiting for both cameras to track")
        u_mean = float(np.mean(u))
        while not all(states.get(s) == "tracking" for s in SENSORS):
            if proc.poll() is not None:
                raise DeviceError(
                    f"the process set exited with code {proc.returncode} during "
                    f"start-up; see {tmp / 'logs'}"
                )
            if time.monotonic() - t_start > startup_timeout_s:
                raise DeviceError(
                    f"no tracking from {', '.join(SENSORS)} within "
                    f"{startup_timeout_s:g} s (states: {states}); see "
                    f"{tmp / 'logs'}"
                )
            poll()
            send(u_mean, 0.0)
            wait_turn()
        say(f"cameras tracking after {time.monotonic() - t_start:.1f} s; settling {settle_s:g} s")
        align_to_plant()
        for value in _settle_ramp(u, ts=ts, settle_s=settle_s):
            poll()
            send(value, 0.0)
            wait_turn()
        first = len(delivered)
        late_turns = 0
        y = np.full(u.size, np.nan)
        truth = np.full(u.size, np.nan) if sim else None
        applied = np.full(u.size, np.nan) if sim else None
        stale = 0
        phase: list[float] = []  # s from the plant's last step to each world read
        last_report = time.monotonic()
        for k, value in enumerate(u):
            poll()
            now = time.monotonic()
            est = fuser.estimate(
                now, [s for s in SENSORS if states.get(s) == "tracking"] or list(SENSORS)
            )
            if est is not None:
                y[k] = float(est.x[0])
            elif k:
                y[k], stale = y[k - 1], stale + 1
            if world is not None:
                w = world.read()
                if w is not None:
                    truth[k], applied[k] = w.depth_mm, w.u_cmd_mA
                    phase.append(time.monotonic() - w.t)
            send(value, y[k] if np.isfinite(y[k]) else 0.0)
            if now - last_report > 5.0:
                say(f"sample {k + 1}/{u.size} ({100.0 * (k + 1) / u.size:.0f} %)")
                last_report = now
            if proc.poll() is not None:
                raise DeviceError(
                    f"the process set exited with code {proc.returncode} at "
                    f"sample {k}; see {tmp / 'logs'}"
                )
            wait_turn()
        actuator = read_status(tmp).get("actuator", {})
        if np.isnan(y[0]):
            y[0] = y[np.isfinite(y)][0]
        meta = {
            "rig": "processes" + (" (sim)" if sim else ""),
            "ts": ts,
            "n": int(u.size),
            "command": cmd,
            "settle_s": settle_s,
            "samples_without_track": stale,
            "commands_sent": writer.sent,
            "commands_dropped": writer.dropped,
            "commands_unconnected": writer.unconnected,
            "late_turns": late_turns,
            "watchdog_trips": actuator.get("watchdog_trips"),
            "fusion": "naive inverse-variance (fusion_svc.central.fusion), tracks "
            "predicted to each sample instant",
        }
        if sim:
            cfg = load_config(None).sim
            plant = BladderPlant(
                valve=Valve(cfg.dead_band_mA, cfg.saturation_mA),
                rest_mm=cfg.rest_mm,
                rest_current_mA=cfg.rest_current_mA,
                travel_mm=cfg.travel_mm,
            )
            mapped = np.array([map_command(float(v), "track", limits).signed_mA for v in u])
            want = np.r_[delivered[first - 1] if first else np.nan, mapped[:-1]]
            lo, hi = plant.limits_mm
            meta.update(
                late_commands=int(np.sum(~np.isclose(applied, want, atol=1e-9))),
                samples_at_travel_limit=int(np.sum((truth <= lo + 1e-6) | (truth >= hi - 1e-6))),
                replay=replay_check(np.asarray(delivered), first, truth, plant=plant),
                read_after_step_s=[round(min(phase), 4), round(max(phase), 4)] if phase else None,
                y_minus_truth_std_mm=float(np.nanstd(y - truth)),
            )
        return Recording(u=u, y=y, truth=truth, meta=meta, applied=applied)
    finally:
        code = _stop(proc)
        log.debug("process set stopped (exit code %s)", code)
        writer.close()
        for r in readers.values():
            r.close()
        if world is not None:
            world.close()
        if own_dir:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)


def save_recording(
    out: str | os.PathLike, rec: Recording, *, signal_path: str | None = None
) -> Path:
    """Write ``input.csv``, ``output.csv`` (one number a line), ``meta.json`` and, from the sim,
    ``truth.csv`` (mm) and ``applied.csv`` (mA)."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    write_column(d / "input.csv", rec.u, fmt="%.4f")
    write_column(d / "output.csv", rec.y, fmt="%.4f")
    if rec.truth is not None:
        write_column(d / "truth.csv", rec.truth, fmt="%.6f")
    if rec.applied is not None:
        write_column(d / "applied.csv", rec.applied, fmt="%.4f")
    meta = dict(
        rec.meta,
        signal=signal_path,
        files={"input": "input.csv (mA)", "output": "output.csv (mm, fused depth)"},
    )
    (d / "meta.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return d
