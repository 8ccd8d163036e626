"""Shared world state of the simulated testbed (true head pose, valve currents).

One writer (the actuator's sim backend) and many readers (the sim cameras, the demo report)
share a small memory-mapped file, ``<fifo_dir>/sim.world`` (tmpfs under ``/run``). A sequence
lock makes reads consistent without blocking the writer: the writer makes the counter odd,
writes, makes it even; a reader retries while the counter is odd or changed under it.

Under CPU contention the writer can be preempted between its two counter writes, and a reader
that only spins then sees an odd counter for as long as the writer is off the CPU. So a reader
spins briefly, then sleeps between tries (letting the writer finish) for up to
``WorldReader.wait_s``; if that is still not enough, it returns the **last good state** it read
and counts the read in :attr:`WorldReader.failures` — it never makes a state up.
"""

from __future__ import annotations

import mmap
import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["WorldState", "WorldWriter", "WorldReader", "world_path", "SPIN_TRIES", "WAIT_S"]

#: tries of a read before it starts sleeping between tries
SPIN_TRIES = 200
#: how long a read waits for a consistent snapshot before it falls back to the last good one, s
WAIT_S = 0.02

_FIELDS = (
    "t",
    "depth_mm",
    "u_cmd_mA",
    "u_eff_mA",
    "inlet_mA",
    "outlet_mA",
    "lateral_mm",
    "roll_deg",
)
_FMT = "<Q" + "d" * len(_FIELDS)
_SIZE = struct.calcsize(_FMT)
#: index of the sequence counter among the file's 8-byte words. The counter is read and written
#: through a memoryview of native words (one aligned 8-byte load or store), never with
#: ``struct.pack_into``, which clears its target before it packs: a reader between the two saw
#: the counter as 0 ("never written") a few hundred times in 10 s of a busy writer, and a read
#: returned None after states had been read (two CI failures). The file never leaves the host.
_SEQ_WORD = 1  # after the 8-byte magic
_MAGIC = b"FSVCWLD1"
_TOTAL = len(_MAGIC) + _SIZE


@dataclass(frozen=True, slots=True)
class WorldState:
    """t : s, monotonic time of the last plant step; depth_mm : true head depth, mm;
    u_cmd_mA : commanded signed current; u_eff_mA : flow-equivalent current;
    inlet_mA, outlet_mA : currents on the two valve drivers; lateral_mm, roll_deg : head pose."""

    t: float
    depth_mm: float
    u_cmd_mA: float = 0.0
    u_eff_mA: float = 0.0
    inlet_mA: float = 0.0
    outlet_mA: float = 0.0
    lateral_mm: float = 0.0
    roll_deg: float = 0.0


def world_path(fifo_dir: str | os.PathLike) -> Path:
    return Path(fifo_dir) / "sim.world"


class WorldWriter:
    """The single writer. Creates the file (0600) if needed."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
        try:
            os.ftruncate(fd, _TOTAL)
            self._mm = mmap.mmap(fd, _TOTAL)
        finally:
            os.close(fd)
        self._mm[: len(_MAGIC)] = _MAGIC
        self._words = memoryview(self._mm).cast("Q")
        self._seq = self._words[_SEQ_WORD] & ~1

    def write(self, s: WorldState) -> None:
        off = len(_MAGIC)
        self._seq += 1  # odd: write in progress
        self._words[_SEQ_WORD] = self._seq
        struct.pack_into(
            "<" + "d" * len(_FIELDS), self._mm, off + 8, *(getattr(s, f) for f in _FIELDS)
        )
        self._seq += 1  # even: consistent
        self._words[_SEQ_WORD] = self._seq

    def close(self) -> None:
        self._words.release()
        self._mm.close()


class WorldReader:
    """A reader; :meth:`read` returns None while no writer has written the file yet.

    Parameters
    ----------
    path : the world file
    wait_s : s, how long one read keeps trying for a consistent snapshot (sleeping 0.2 ms
        between tries after :data:`SPIN_TRIES`) before it returns the last good state

    Attributes
    ----------
    failures : reads that got no consistent snapshot within ``wait_s`` (each returned the last
        good state, or None if there was none)
    last : the last consistent state read (None: none yet)
    """

    def __init__(self, path: str | os.PathLike, *, wait_s: float = WAIT_S) -> None:
        self.path = Path(path)
        self.wait_s = wait_s
        self.failures = 0
        self.last: WorldState | None = None
        self._mm: mmap.mmap | None = None
        self._words: memoryview | None = None

    def _open(self) -> bool:
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        except FileNotFoundError:
            return False
        try:
            if os.fstat(fd).st_size < _TOTAL:
                return False
            self._mm = mmap.mmap(fd, _TOTAL, prot=mmap.PROT_READ)
            self._words = memoryview(self._mm).cast("Q")
        finally:
            os.close(fd)
        return True

    def read(self) -> WorldState | None:
        """The latest consistent state; the last good one if the writer held the lock for
        longer than ``wait_s`` (counted in :attr:`failures`); None while never written."""
        if self._mm is None and not self._open():
            return None
        mm, words = self._mm, self._words
        if mm is None or words is None or mm[: len(_MAGIC)] != _MAGIC:
            return None
        off = len(_MAGIC)
        tries, deadline = 0, None
        while True:
            seq1 = words[_SEQ_WORD]
            vals = struct.unpack_from("<" + "d" * len(_FIELDS), mm, off + 8)
            seq2 = words[_SEQ_WORD]
            if seq1 == seq2 and seq1 % 2 == 0:
                if seq1 == 0:
                    return None  # never written
                self.last = WorldState(**dict(zip(_FIELDS, vals, strict=True)))
                return self.last
            tries += 1
            if tries < SPIN_TRIES:
                continue
            now = time.monotonic()
            if deadline is None:
                deadline = now + self.wait_s
            elif now >= deadline:
                self.failures += 1
                return self.last
            time.sleep(0.0002)  # let a preempted writer finish

    def close(self) -> None:
        if self._mm is not None:
            self._words.release()
            self._mm.close()
            self._mm = self._words = None
