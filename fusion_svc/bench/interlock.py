"""``fusion-svc bench interlock --json OUT``: how fast the safety chain acts, on real processes.

Each figure is measured on real processes over real pipes in a fresh temporary pipe
directory, on the simulated testbed (sim backend); this process plays the two cameras
(steady synthetic track frames) and, for the e-stop, central (a command every 48 ms):

- ``estop_signal_ms``: e-stop flag written + SIGUSR1 to the actuator (what ``fusion-svc
  estop`` does) → the sim world shows both valves closed (the world state's own stamp, written
  by the actuator when it closes them, minus the time just before the flag was written).
- ``estop_flag_only_ms``: the flag alone (a hardware button's script): found by the
  actuator's ``lstat`` at its next loop iteration.
- ``central_killed_ms``: ``kill -9`` of central → the reference consumer (``fusion-svc beam``)
  prints ``HOLD`` (its 100 ms rule: the last permit frame grows old).
- ``actuator_killed_ms``: ``kill -9`` of the actuator → ``fusion-svc beam`` prints ``HOLD``
  (central's next command finds no reader; or, were the pipe held open, the actuator frame's
  age bound).

Each is a list of runs with its median and max, ms. Timings depend on the machine's load:
quote them with the machine and its load, as provisional.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from fusion_svc.estop import clear_flag, write_flag
from fusion_svc.pipes import FifoWriter
from fusion_svc.sim.world import WorldReader, world_path
from fusion_svc.status import read_status
from fusion_svc.wire import CommandFrame, TrackFrame

__all__ = ["add_arguments", "run", "measure"]

log = logging.getLogger(__name__)
_SENSORS = ("xbox360", "kinect_v2")


def _spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "fusion_svc", *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )


def _stop(*procs: subprocess.Popen) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        p.wait(timeout=10)
        if p.stdout is not None:
            p.stdout.close()


def _track(w: FifoWriter, sensor: str, now: float) -> TrackFrame:
    return TrackFrame(
        f"tracker.{sensor}", w.next_seq, now, sensor, now - 0.02, (700.0, 0.0),
        ((6.4, 10.9), (10.9, 38.1)), 700.0, 60.0, (0.1, 0.2), "tracking", (100, 100, 80, 80),
        30.0, "cpu",
    )  # fmt: skip


class _Feeder:
    """The cameras (every 1/30 s) and, optionally, central's commands (every 48 ms)."""

    def __init__(self, d: Path, *, commands: bool) -> None:
        self.cams = {s: FifoWriter(d / f"track.{s}", tap=False) for s in _SENSORS}
        self.cmd = FifoWriter(d / "command", tap=False) if commands else None
        self._cam_at = self._cmd_at = 0.0

    def pump(self) -> None:
        now = time.monotonic()
        if now >= self._cam_at:
            for s, w in self.cams.items():
                w.send(_track(w, s, now))
            self._cam_at = now + 1 / 30
        if self.cmd is not None and now >= self._cmd_at:
            t = time.monotonic()
            seq = self.cmd.next_seq
            self.cmd.send(
                CommandFrame("central", seq, t, t - 0.03, 100.0, "track", False, 700.0, 700.0)
            )
            self._cmd_at = now + 0.048

    def close(self) -> None:
        for w in (*self.cams.values(), self.cmd):
            if w is not None:
                w.close()


def _until(feed: _Feeder, pred, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        feed.pump()
        if pred():
            return True
        time.sleep(0.0005)
    return False


def _estop_runs(reps: int, *, signal_it: bool) -> list[float]:
    out: list[float] = []
    with tempfile.TemporaryDirectory(prefix="bench-interlock-") as tmp:
        d = Path(tmp)
        act = _spawn("actuator", "--backend", "sim", "--fifo-dir", tmp, "--duration", "120")
        feed = _Feeder(d, commands=True)
        world = WorldReader(world_path(d))
        try:
            for _ in range(reps):
                opened = _until(
                    feed, lambda: (s := world.read()) is not None and s.inlet_mA > 99, 20
                )
                if not opened:
                    raise RuntimeError("bench interlock: the actuator never opened the inlet")
                _until(feed, lambda: False, 0.1 + 0.048 * np.random.default_rng().random())
                pid = read_status(d)["actuator"]["pid"]
                t0 = time.monotonic()
                write_flag(d, "hold", by="bench")
                if signal_it:
                    os.kill(pid, signal.SIGUSR1)
                closed = None
                end = t0 + 2.0
                while time.monotonic() < end:
                    s = world.read()
                    if s is not None and s.inlet_mA == 0.0 and s.t >= t0:
                        closed = s.t
                        break
                    time.sleep(0.0002)
                if closed is None:
                    raise RuntimeError(
                        "bench interlock: the e-stop did not close the valves in 2 s"
                    )
                out.append((closed - t0) * 1000.0)
                clear_flag(d)
        finally:
            clear_flag(d)
            feed.close()
            world.close()
            _stop(act)
    return out


def _line_within(p: subprocess.Popen, word: str, timeout: float) -> float | None:
    """Monotonic time at which a line containing ``word`` came on ``p``'s stdout."""
    end = time.monotonic() + timeout
    assert p.stdout is not None
    while time.monotonic() < end:
        r, _, _ = select.select([p.stdout], [], [], 0.01)
        if r:
            line = p.stdout.readline()
            if not line:
                return None
            if word in line:
                return time.monotonic()
    return None


def _kill_runs(reps: int, victim: str) -> list[float]:
    out: list[float] = []
    for _ in range(reps):
        with tempfile.TemporaryDirectory(prefix="bench-interlock-") as tmp:
            d = Path(tmp)
            act = _spawn("actuator", "--backend", "sim", "--fifo-dir", tmp, "--duration", "60")
            cen = _spawn("central", "--fifo-dir", tmp, "--duration", "60")
            beam = _spawn("beam", "--fifo-dir", tmp, "--wait", "40")
            feed = _Feeder(d, commands=False)
            try:
                assert beam.stdout is not None
                os.set_blocking(beam.stdout.fileno(), True)
                permitted = None
                end = time.monotonic() + 40
                while permitted is None and time.monotonic() < end and beam.poll() is None:
                    feed.pump()
                    r, _, _ = select.select([beam.stdout], [], [], 0.005)
                    if r and "PERMIT" in beam.stdout.readline():
                        permitted = time.monotonic()
                if permitted is None:
                    raise RuntimeError("bench interlock: the beam consumer never saw a permit")
                _until(feed, lambda: False, 0.3 + 0.048 * np.random.default_rng().random())
                target = cen if victim == "central" else act
                t0 = time.monotonic()
                target.kill()
                lost = None
                while lost is None and time.monotonic() < t0 + 2.0:
                    feed.pump()
                    r, _, _ = select.select([beam.stdout], [], [], 0.002)
                    if r and "HOLD" in beam.stdout.readline():
                        lost = time.monotonic()
                if lost is None:
                    raise RuntimeError(f"bench interlock: {victim} killed, permit not lost in 2 s")
                out.append((lost - t0) * 1000.0)
            finally:
                feed.close()
                _stop(beam, cen, act)
    return out


def _summary(runs: list[float]) -> dict[str, Any]:
    return {
        "runs_ms": [round(x, 2) for x in runs],
        "median_ms": round(float(np.median(runs)), 2),
        "max_ms": round(float(np.max(runs)), 2),
    }


def measure(*, reps: int, kill_reps: int) -> dict[str, Any]:
    """The figures (see the module docstring)."""
    doc: dict[str, Any] = {
        "bench": "interlock",
        "provisional": "wall-clock timings of real processes; they depend on the machine's load",
        "cpu_count": os.cpu_count(),
        "loadavg_1min_start": round(os.getloadavg()[0], 2),
    }
    doc["estop_signal_ms"] = _summary(_estop_runs(reps, signal_it=True))
    doc["estop_flag_only_ms"] = _summary(_estop_runs(reps, signal_it=False))
    doc["central_killed_ms"] = _summary(_kill_runs(kill_reps, "central"))
    doc["actuator_killed_ms"] = _summary(_kill_runs(kill_reps, "actuator"))
    doc["loadavg_1min_end"] = round(os.getloadavg()[0], 2)
    return doc


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here")
    p.add_argument("--reps", type=int, default=10, metavar="N", help="e-stop runs each (10)")
    p.add_argument("--kill-reps", type=int, default=5, metavar="N", help="kill runs per victim (5)")


def run(args: argparse.Namespace) -> int:
    from fusion_svc.errors import ConfigError

    if args.reps < 1 or args.kill_reps < 1:
        raise ConfigError(f"--reps/--kill-reps: expected >= 1, found {args.reps}/{args.kill_reps}")
    doc = measure(reps=args.reps, kill_reps=args.kill_reps)
    Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    for k in ("estop_signal_ms", "estop_flag_only_ms", "central_killed_ms", "actuator_killed_ms"):
        log.info(
            "bench interlock: %s median %.1f ms, max %.1f ms",
            k,
            doc[k]["median_ms"],
            doc[k]["max_ms"],
        )
    log.info("wrote %s", args.json)
    return 0
