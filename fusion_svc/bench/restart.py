"""``fusion-svc bench restart --json OUT``: ``kill -9`` → the first frame of the new process.

The whole simulated set under the supervisor; after ``--warmup`` s, each process in turn is
killed with SIGKILL ``--repeats`` times (once it is up, i.e. has sent a frame, and at least
``--gap`` s after the previous kill — longer than the supervisor's ``startsecs``, so each death
is an ordinary crash restarted at once, not a failed start; the run ends when the last one is
back), and
the time from the kill to the first frame the new process sends is measured from the taps:
a tracker's ``track.<sensor>``, central's ``command`` (``t_send`` of the first frame sent after
the kill); the actuator sends no frame of its own here, so its sign of life is the first plant
step its sim backend writes to the world state after the kill (read each supervisor turn,
about every 0.1 s, so that figure is coarser by up to one turn). That span
is the supervisor noticing the death (SIGCHLD), the start of a fresh interpreter, the imports,
the opening of pipes and camera, and the first frame's work.

``import_s``: for each process, the wall time of importing its command module in a fresh
interpreter (``python -c 'import …'``; the part of a restart that lazy imports shrink), median
of three.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from typing import Any

from ..sim.world import WorldReader, world_path
from .common import SetRun, machine, positive, write_json

__all__ = [
    "add_arguments",
    "run",
    "PROCESSES",
    "Killer",
    "first_frame_after",
    "import_seconds",
    "summarise",
]

#: process → (the tap whose frames show it alive, its command module)
PROCESSES: dict[str, tuple[str, str]] = {
    "tracker.xbox360": ("track.xbox360", "fusion_svc.local_tracker.loop"),
    "tracker.kinect_v2": ("track.kinect_v2", "fusion_svc.local_tracker.loop"),
    "central": ("command", "fusion_svc.central.loop"),
    "actuator": ("world", "fusion_svc.actuator.loop"),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here")
    p.add_argument("--config", default=None, help="TOML configuration file")
    p.add_argument("--repeats", type=positive(int), default=3, help="kills per process (3)")
    p.add_argument("--gap", type=positive(float), default=5.0, help="s between kills (5)")
    p.add_argument("--warmup", type=positive(float), default=8.0, help="s before the first")
    p.add_argument(
        "--processes", default=",".join(PROCESSES), help="comma-separated processes to kill"
    )


def first_frame_after(frames: list[dict[str, Any]], t_kill: float) -> float | None:
    """``t_send`` of the first tapped frame sent after ``t_kill`` (s), or None."""
    for f in frames:
        t = f.get("t_send")
        if isinstance(t, (int, float)) and t > t_kill:
            return float(t)
    return None


def import_seconds(module: str, *, runs: int = 3) -> float:
    """Median wall time of ``python -c 'import module'`` in a fresh interpreter, s."""
    times = []
    env = os.environ | {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", f"import {module}"], check=True, env=env)
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times), 3)


class Killer:
    """The hook: kill each planned process once it is up (it sent a frame since its last
    start) and ``gap`` s have passed since the previous kill; stop the run (SIGTERM to this
    process, which the supervisor handles as a stop) once the last one is back or
    ``give_up_s`` after it died."""

    def __init__(
        self,
        plan: list[str],
        *,
        warmup: float,
        gap: float,
        give_up_s: float = 60.0,
        stop_when_done: bool = True,
    ) -> None:
        self.plan = plan
        self.stop_when_done = stop_when_done
        self.warmup, self.gap, self.give_up_s = warmup, gap, give_up_s
        self.kills: list[tuple[str, float, int]] = []  # (process, t_kill, old pid)
        self.world: list[dict[str, Any]] = []  # world steps seen, as {"t_send": t}
        self._reader: WorldReader | None = None
        self._done = False

    def frames(self, r: SetRun, name: str) -> list[dict[str, Any]]:
        tap = PROCESSES[name][0]
        return self.world if tap == "world" else r.taps[tap]

    def _alive(self, r: SetRun, name: str, now: float) -> bool:
        since = max((t for n, t, _ in self.kills if n == name), default=r.t0)
        return first_frame_after(self.frames(r, name), since) is not None

    def __call__(self, r: SetRun) -> None:
        if self._reader is None:
            self._reader = WorldReader(world_path(r.fifo))
        w = self._reader.read()
        if w is not None and (not self.world or w.t > self.world[-1]["t_send"]):
            self.world.append({"t_send": w.t})
        now = time.monotonic()
        if self._done or now - r.t0 < self.warmup:
            return
        last = self.kills[-1] if self.kills else None
        if last is not None and now - last[1] < self.gap:
            return
        if not self.plan:  # all done once the last one is back (or hopeless)
            if last is None or self._alive(r, last[0], now) or now - last[1] > self.give_up_s:
                self._done = True
                if self.stop_when_done:
                    os.kill(os.getpid(), signal.SIGTERM)  # the supervisor stops the set
            return
        name = self.plan[0]
        pid = r.sup.table()[name]["pid"] if r.sup is not None else None
        if pid is None or not self._alive(r, name, now):
            return  # not up yet: wait for it
        if last is not None and not self._alive(r, last[0], now):
            if now - last[1] <= self.give_up_s:
                return  # the previous one is not back yet
        self.plan.pop(0)
        r.drain_taps()
        t = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        self.kills.append((name, t, pid))


def summarise(killer: Killer, r: SetRun, names: list[str]) -> dict[str, Any]:
    """Per process: ``median_s``, ``max_s``, ``runs_s`` (kill → first frame), ``missed``."""
    spans: dict[str, list[float | None]] = {n: [] for n in names}
    for name, t_kill, _pid in killer.kills:
        t = first_frame_after(killer.frames(r, name), t_kill)
        spans[name].append(None if t is None else t - t_kill)
    procs: dict[str, Any] = {}
    for name, v in spans.items():
        ok = [x for x in v if x is not None]
        procs[name] = {
            "median_s": round(statistics.median(ok), 3) if ok else None,
            "max_s": round(max(ok), 3) if ok else None,
            "runs_s": [None if x is None else round(x, 3) for x in v],
            "missed": len(v) - len(ok),
        }
    return procs


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError

    names = [n for n in args.processes.split(",") if n]
    for n in names:
        if n not in PROCESSES:
            raise ConfigError(f"--processes: expected names in {tuple(PROCESSES)}, found {n!r}")
    plan = [n for _ in range(args.repeats) for n in names]
    killer = Killer(list(plan), warmup=args.warmup, gap=args.gap)
    cap = args.warmup + len(plan) * (args.gap + 60.0)
    print(f"bench restart: {len(plan)} kills, {args.gap:g} s apart at least ...", flush=True)
    r = SetRun(cap, config=args.config, hook=killer).run()
    procs = summarise(killer, r, names)
    for name, v in procs.items():
        v["import_s"] = import_seconds(PROCESSES[name][1])
    doc = {
        "processes": procs,
        "restarts": {n: r.table.get(n, {}).get("restarts") for n in names},
        "settings": {"repeats": args.repeats, "gap_s": args.gap, "warmup_s": args.warmup},
        "exit_code": r.exit_code,
        "machine": machine(),
    }
    write_json(args.json, doc)
    for n, v in procs.items():
        print(f"restart {n}: median {v['median_s']} s, max {v['max_s']} s, import {v['import_s']}")
    return 0 if r.exit_code == 0 and all(v["missed"] == 0 for v in procs.values()) else 1
