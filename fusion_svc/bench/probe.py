"""``fusion-svc bench probe --out FILE -- COMMAND ...``: run a process with its pipe reads timed.

The latency benchmark (:mod:`.latency`) needs to know when central *received* each track frame
and when the actuator received each command, which no frame carries. This wrapper runs the
ordinary command (``fusion-svc central …``, in the same interpreter) after wrapping
:meth:`fusion_svc.pipes.FifoReader.read` so that every frame it returns is recorded with the
time the read returned, and ``gc.callbacks`` so that every garbage collection after
:func:`fusion_svc.proc.settle` (the end of start-up) is timed. The
product code is unchanged: only this process is instrumented. At exit it writes ``FILE`` (JSON):
``{"reads": [[pipe, src, seq, t_send, t_capture|null, mode|null, t_recv], ...],
"gc": {"collections": [n0, n1, n2], "max_ms": [...], "total_ms": [...],
"full_collection_ms": {"before_freeze", "after_freeze"}}}``: the collections of the running
loop per generation, and what one full collection costs just before and just after
``gc.freeze()`` (the worst pause the collector could put into a tick, either way).

The recording costs a list append per frame; the wrapper also imports the benchmark package
(a larger process than the bare command; start-up and memory figures come from unprobed runs).
"""

from __future__ import annotations

import argparse
import gc
import json
import time
from collections import deque
from pathlib import Path
from typing import Any

__all__ = ["add_arguments", "run", "MAX_READS"]

#: frames recorded at most (the newest are kept): about 50 minutes of the set's pipes
MAX_READS = 400_000


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="FILE", help="write the records here")
    p.add_argument(
        "wrapped", nargs=argparse.REMAINDER, metavar="COMMAND", help="-- then the command"
    )


class _GcTimer:
    def __init__(self) -> None:
        self.n = [0, 0, 0]
        self.max_ms = [0.0, 0.0, 0.0]
        self.total_ms = [0.0, 0.0, 0.0]
        self._t = 0.0

    def reset(self) -> None:
        self.n, self.max_ms, self.total_ms = [0, 0, 0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]

    def __call__(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t = time.perf_counter()
            return
        g = int(info.get("generation", 0))
        ms = (time.perf_counter() - self._t) * 1e3
        self.n[g] += 1
        self.total_ms[g] += ms
        self.max_ms[g] = max(self.max_ms[g], ms)


def run(args: argparse.Namespace) -> int:
    import runpy
    import sys

    from .. import pipes, proc, wire

    cmd = args.wrapped[1:] if args.wrapped[:1] == ["--"] else args.wrapped
    reads: deque[list[Any]] = deque(maxlen=MAX_READS)
    real_read = pipes.FifoReader.read
    timed = (wire.TrackFrame, wire.CommandFrame)

    def timed_read(self: pipes.FifoReader) -> list:
        frames = real_read(self)
        if frames:
            now = time.monotonic()
            for f in frames:
                reads.append(
                    [
                        self.name,
                        f.src,
                        f.seq,
                        f.t_send,
                        f.t_capture if isinstance(f, timed) else None,
                        f.mode if isinstance(f, wire.CommandFrame) else None,
                        now,
                    ]
                )
        return frames

    pipes.FifoReader.read = timed_read  # type: ignore[method-assign]
    timer = _GcTimer()
    gc.callbacks.append(timer)
    real_settle = proc.settle

    full_ms: dict[str, float] = {}

    def settle_then_count(name: str) -> dict:
        # what a full collection costs in this process before and after the freeze (the
        # worst pause the gc could put into a tick)
        t = time.perf_counter()
        gc.collect()
        full_ms["before_freeze"] = round((time.perf_counter() - t) * 1e3, 3)
        out = real_settle(name)
        t = time.perf_counter()
        gc.collect()
        full_ms["after_freeze"] = round((time.perf_counter() - t) * 1e3, 3)
        timer.reset()  # the collections of the running loop only, not of the start-up
        return out

    proc.settle = settle_then_count  # type: ignore[assignment]  (before the loop imports it)
    sys.argv = ["fusion-svc", *cmd]
    try:  # the command as ``python -m fusion_svc COMMAND`` runs it (``__main__`` exits)
        runpy.run_module("fusion_svc", run_name="__main__", alter_sys=True)
        return 0
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1
    finally:
        gc.callbacks.remove(timer)
        pipes.FifoReader.read = real_read  # type: ignore[method-assign]
        doc = {
            "reads": list(reads),
            "gc": {
                "collections": timer.n,
                "max_ms": [round(v, 3) for v in timer.max_ms],
                "total_ms": [round(v, 3) for v in timer.total_ms],
                "full_collection_ms": full_ms,
            },
        }
        Path(args.out).write_text(json.dumps(doc))
