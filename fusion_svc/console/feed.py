"""The console's I/O: the taps, the sim world and the status files, only while someone watches.

Nothing is opened while nobody watches (no page open, no ``/metrics`` scrape in the last
:data:`METRICS_LEASE_S`): a tap with no reader costs its writer one failed ``open()`` per
frame, which it pays with or without a console. When the first watcher comes, :class:`Feed`
opens the taps that exist (``tap/track.xbox360``, ``tap/track.kinect_v2``, ``tap/command``,
``tap/beam``, ``tap/actuator``; one not there yet is looked for again every second), and the
sim world if ``sim.world`` is there; when the last one leaves, it closes them all.

A tap opened here is read ``O_RDWR | O_NONBLOCK`` (:class:`fusion_svc.pipes.TapReader`), so a
writer that restarts carries on into it; a tap whose FIFO was replaced (the pipe directory made
anew) is noticed by its inode and reopened. Reading a tap never takes a frame from a real
reader. A tap FIFO has one set of lines: two readers of the same tap (the console and
``fusion-svc record``, say) would each get part of them.
"""

from __future__ import annotations

import logging
import os
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import PipeError
from ..pipes import TapReader, tap_path
from ..sim.world import WorldReader, world_path
from .live import LiveModel, permit_view
from .procs import ProcessTable, derive_events

__all__ = ["TAPS", "METRICS_LEASE_S", "ESTOP_FLAG", "Events", "Feed"]

log = logging.getLogger(__name__)

#: the taps the console reads (``beam`` and ``actuator`` appear with issue 8)
TAPS = ("track.xbox360", "track.kinect_v2", "command", "beam", "actuator")
#: a ``/metrics`` scrape keeps the taps open this long (s), so its counters stay continuous
METRICS_LEASE_S = 60.0
_SLOW_S = 1.0
#: the e-stop flag file in the pipe directory (issue 8's ``fusion-svc estop`` writes it)
ESTOP_FLAG = "estop"


class Events:
    """The latest events (wall time, level, text), numbered so a client asks for news."""

    def __init__(self, maxlen: int = 200) -> None:
        self.items: deque[dict[str, Any]] = deque(maxlen=maxlen)
        self.seq = 0

    def add(self, level: str, text: str) -> None:
        self.seq += 1
        self.items.append({"n": self.seq, "t": round(time.time(), 3), "level": level, "text": text})
        (log.warning if level == "warn" else log.info)("event: %s", text)

    def since(self, n: int) -> list[dict[str, Any]]:
        return [e for e in self.items if e["n"] > n]


class Feed:
    """Taps + world + process table → :class:`~fusion_svc.console.live.LiveModel`.

    Parameters
    ----------
    fifo_dir : the pipe directory
    group : the pipe group (``[pipes] group``), as the writers use it
    history_s : s of series kept
    on_latency : passed to the model (the metrics' histogram)
    """

    def __init__(
        self,
        fifo_dir: str | os.PathLike,
        *,
        group: str | None = None,
        history_s: float = 60.0,
        on_latency: Callable[[float], None] | None = None,
    ) -> None:
        self.fifo_dir = Path(fifo_dir)
        self.group = group
        self.events = Events()
        self.model = LiveModel(history_s=history_s, on_latency=on_latency, on_event=self.events.add)
        self.table = ProcessTable(self.fifo_dir)
        self.taps: dict[str, TapReader] = {}
        self.tap_state: dict[str, str] = {name: "closed" for name in TAPS}
        self.world: WorldReader | None = None
        self._world_ino: int | None = None
        self.watching = False
        self._next_slow = 0.0
        self._refusal_logged: set[str] = set()
        self.lines_read = 0
        self.estop: bool | None = None  # the flag file is there (None: not looked yet)

    # ------------------------------------------------------------ watching
    def start(self, now: float) -> None:
        """The first watcher came: open what exists (idempotent)."""
        if self.watching:
            return
        self.watching = True
        self.model.clear()
        self._next_slow = 0.0
        self._slow(now)
        log.info("watching: taps %s", ", ".join(f"{k} {v}" for k, v in self.tap_state.items()))

    def stop(self) -> None:
        """The last watcher left: close everything."""
        if not self.watching:
            return
        self.watching = False
        for name in list(self.taps):
            self._close_tap(name, "closed")
        if self.world is not None:
            self.world.close()
            self.world = None
        log.info("nobody watching: taps closed")

    # ------------------------------------------------------------ taps
    def _open_taps(self) -> None:
        for name in TAPS:
            if name in self.taps:
                continue
            path = tap_path(self.fifo_dir, name)
            if not os.path.lexists(path):
                self.tap_state[name] = "absent"
                continue
            try:
                self.taps[name] = TapReader(path, group=self.group)
                self.tap_state[name] = "open"
            except (PipeError, OSError) as exc:
                self.tap_state[name] = f"refused: {exc}"
                if name not in self._refusal_logged:  # once per tap, not once a second
                    self._refusal_logged.add(name)
                    log.warning("tap %s not read: %s", path, exc)

    def _close_tap(self, name: str, state: str) -> None:
        tap = self.taps.pop(name, None)
        if tap is not None:
            tap.close()
        self.tap_state[name] = state

    def _check_replaced(self) -> None:
        """Close taps whose FIFO was removed or replaced; they are reopened by name."""
        for name, tap in list(self.taps.items()):
            try:
                same = os.stat(tap.path).st_ino == os.fstat(tap.fileno()).st_ino
            except OSError:
                same = False
            if not same:
                self._close_tap(name, "reopening")
                self.events.add("info", f"tap {name} replaced: reopened")
        path = world_path(self.fifo_dir)
        try:
            ino = os.stat(path).st_ino
        except OSError:
            ino = None
        if ino != self._world_ino and self.world is not None:
            self.world.close()
            self.world = None
        if self.world is None and ino is not None:
            self.world = WorldReader(path)
        self._world_ino = ino

    # ------------------------------------------------------------ the tick
    def pump(self, now: float) -> int:
        """Drain every open tap and sample the world; lines read."""
        n = 0
        for name, tap in self.taps.items():
            for line in tap.read():
                self.model.ingest(name, line, now)
                n += 1
        if self.world is not None:
            w = self.world.read()
            if w is not None:
                self.model.world(w.t, w.depth_mm, w.inlet_mA, w.outlet_mA)
        self.lines_read += n
        return n

    def _slow(self, now: float) -> bool:
        """Once a second: status files, events, taps that appeared or were replaced."""
        if now < self._next_slow:
            return False
        self._next_slow = now + _SLOW_S
        prev_rows, prev_files = self.table.rows, self.table.files
        self.table.refresh()
        for level, text in derive_events(prev_rows, self.table.rows, prev_files, self.table.files):
            self.events.add(level, text)
        fused = self.table.files.get("central", {}).get("fused")
        try:
            self.model.fused_std = float(fused["P"][0][0]) ** 0.5
        except (TypeError, KeyError, IndexError, ValueError):
            self.model.fused_std = None
        self._check_replaced()
        self._open_taps()
        estop = os.path.lexists(self.fifo_dir / ESTOP_FLAG)
        if estop != self.estop:
            if self.estop is not None or estop:
                self.events.add(
                    "warn" if estop else "info", f"e-stop {'set' if estop else 'cleared'}"
                )
            self.estop = estop
        return True

    def tick(self, now: float, *, last_event: int) -> dict[str, Any]:
        """One update for the page: new samples, the permit, and (once a second) the table."""
        self.pump(now)
        slow = self._slow(now)
        self.model.trim(now)
        to_wall = time.time() - now
        out: dict[str, Any] = {
            "t": round(now + to_wall, 3),
            "s": self.model.take_fresh(to_wall),
            "permit": self.permit(now),
            "actuator": self.model.last.get("actuator"),
            "mode": (self.model.last.get("command") or {}).get("mode"),
            "events": self.events.since(last_event),
        }
        if slow:
            out["estop"] = self.estop
            out["procs"] = self.table.rows
            out["taps"] = dict(self.tap_state)
            out["fused_std"] = self.model.fused_std
            out["bad_lines"] = self.model.bad_lines
        return out

    def permit(self, now: float) -> dict[str, Any]:
        """The permit as shown (:func:`~fusion_svc.console.live.permit_view`)."""
        reason = str(self.table.files.get("central", {}).get("reason", "") or "")
        return permit_view(
            self.model.last.get("beam"), self.model.last.get("command"), now, reason=reason
        )

    def hello(self, now: float) -> dict[str, Any]:
        """What a new page gets first: the whole history and everything known."""
        to_wall = time.time() - now
        return {
            "t": round(now + to_wall, 3),
            "s": self.model.snapshot(to_wall),
            "permit": self.permit(now),
            "actuator": self.model.last.get("actuator"),
            "mode": (self.model.last.get("command") or {}).get("mode"),
            "events": list(self.events.items),
            "estop": self.estop,
            "procs": self.table.rows,
            "taps": dict(self.tap_state),
            "fused_std": self.model.fused_std,
            "bad_lines": self.model.bad_lines,
        }

    def close(self) -> None:
        self.stop()
