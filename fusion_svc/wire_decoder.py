"""The streaming decoder of the pipes: :class:`FrameDecoder`, bytes → maps → frames.

One of the parts of :mod:`fusion_svc.wire`, which re-exports :class:`FrameDecoder`; import it
from there. This part is the only stateful one: a resynchronising decoder in the style of
msgpack's ``Unpacker`` that does no I/O (you :meth:`~FrameDecoder.feed` it bytes and iterate),
keeps a bounded buffer because the peer is untrusted, and skips and counts garbage and refused
frames. It validates with :func:`~fusion_svc.wire_validate.from_map`; everything it decides
about bytes (which can start a map, when a head is garbage) is here.
"""

from __future__ import annotations

from typing import Any, Iterator

import msgpack

from .errors import FrameError
from .wire_frames import MAX_FRAME, Frame
from .wire_validate import from_map

__all__ = ["FrameDecoder"]

# first bytes that can start a msgpack map: fixmap, map16, map32
_MAP_START = frozenset(range(0x80, 0x90)) | {0xDE, 0xDF}
#: what :meth:`FrameDecoder._next` returns while no complete object is at the head
_NOT_YET = object()


class FrameDecoder:
    """Streaming, resynchronising decoder of a stream of msgpack maps.

    One ``msgpack.Unpacker`` per stream is fed the bytes as they arrive, so each object is
    parsed once however the stream is split (a new one replaces it only after bytes it was
    parsing turned out to be garbage). Beside it the decoder keeps the bytes from the head (the
    start of the object being decoded) on, so that it can skip what is not a frame and
    resynchronise:

    - a head byte that cannot start a map is garbage, skipped up to the next one that can;
    - a head that is undecodable, or not a complete object within ``max_frame + 1`` bytes,
      cannot be a frame: its first byte is skipped;
    - :meth:`iter_frames` only: a half-received head behind which a complete, valid frame
      already lies is garbage that looks like a map header; it is skipped up to that frame.
      Each later byte that can start a map is tried once, and tried again only when more bytes
      have arrived if its map was still incomplete. Only validated frames can prove the head
      is garbage: in :meth:`iter_maps`, a few bytes inside a half-received record can look
      like a small complete map, so there a half-received head is always "not yet".

    Parameters
    ----------
    max_buffer : int
        Bytes kept, at most: :attr:`pending` never exceeds it. Bytes fed beyond it before the
        decoder is iterated push the oldest ones out, counted as garbage.
    max_frame : int
        Largest accepted object, bytes (less than ``max_buffer``).

    Counters ``frames``, ``rejected`` (well-formed maps that failed validation) and
    ``garbage_bytes`` (bytes skipped while resynchronising) only grow; ``last_error`` is the
    message of the latest rejection.
    """

    def __init__(self, *, max_buffer: int = 4 * MAX_FRAME, max_frame: int = MAX_FRAME) -> None:
        if not 0 < max_frame < max_buffer:
            raise ValueError(
                f"FrameDecoder: expected 0 < max_frame < max_buffer, found "
                f"max_frame={max_frame}, max_buffer={max_buffer}"
            )
        self.max_buffer = max_buffer
        self.max_frame = max_frame
        self._buf = bytearray()  # the stream from the head on
        self._base = 0  # stream offset of the head, _buf[0]
        self._unpacker = self._new_unpacker()
        self._origin = 0  # stream offset at which the unpacker started
        self._fed_to = 0  # stream offset up to which it has been fed
        self._clean = True  # it is between objects, at the head (else: mid-object/failed)
        self._probes: list[int] = []  # later map starts whose map was incomplete, ascending
        self._probed_to = 0  # later map starts before this offset have been tried
        self._probed_end = -1  # stream end at the last scan that found no frame
        self.frames = 0
        self.rejected = 0
        self.garbage_bytes = 0
        self.last_error: str | None = None

    def _new_unpacker(self) -> msgpack.Unpacker:
        return msgpack.Unpacker(
            raw=False,
            max_buffer_size=self.max_buffer,
            max_str_len=self.max_frame,
            max_bin_len=self.max_frame,
            max_array_len=64,
            max_map_len=64,
            max_ext_len=0,
        )

    def feed(self, data: bytes) -> None:
        """Append bytes read from the stream.

        At most ``max_buffer`` bytes are kept: if more are waiting, the oldest are skipped as
        garbage (the decoder was not iterated often enough for its peer).
        """
        over = len(self._buf) + len(data) - self.max_buffer
        if over > 0:
            kept = len(self._buf)
            self._drop(over)
            if over > kept:  # the oldest part of ``data`` too
                data = memoryview(data)[over - kept :]
            self.garbage_bytes += over
            self.last_error = (
                f"frame: more than {self.max_buffer} bytes waiting; skipped the oldest {over}"
            )
        self._buf += data

    @property
    def pending(self) -> int:
        """Bytes buffered but not yet decoded (part of a frame, or not yet scanned)."""
        return len(self._buf)

    def pending_bytes(self) -> bytes:
        """A copy of the bytes buffered but not yet decoded (what :attr:`pending` counts)."""
        return bytes(self._buf)

    def __iter__(self) -> Iterator[Frame]:
        return self.iter_frames()

    def iter_frames(self) -> Iterator[Frame]:
        """The validated frames now complete, oldest first (also what iterating yields).

        A decoded object that :func:`from_map` refuses is counted in ``rejected``.
        """
        while (obj := self._next(later_frames=True)) is not _NOT_YET:
            try:
                frame = from_map(obj)
            except FrameError as exc:
                self._reject(str(exc), 0)
                continue
            self.frames += 1
            yield frame

    def iter_maps(self) -> Iterator[dict[str, Any]]:
        """The decoded maps now complete, unvalidated, oldest first (for recordings, which
        hold other record types). An object that is not a map is counted in ``rejected``."""
        while (obj := self._next(later_frames=False)) is not _NOT_YET:
            if not isinstance(obj, dict):
                self._reject(f"record: expected a map, found {type(obj).__name__}", 0)
                continue
            self.frames += 1
            yield obj

    def _next(self, *, later_frames: bool) -> Any:
        """The next object decoded at the head, or ``_NOT_YET``; garbage on the way is skipped.

        ``later_frames``: on a half-received head, look for a complete frame behind it.
        """
        buf = self._buf
        while buf:
            if buf[0] not in _MAP_START:
                self._skip_garbage()
                continue
            # the unpacker sees at most max_frame + 1 bytes from the head
            want = self._base + min(len(buf), self.max_frame + 1)
            if self._fed_to < want:
                self._unpacker.feed(buf[self._fed_to - self._base : want - self._base])
                self._fed_to = want
            self._clean = False
            try:
                obj = self._unpacker.unpack()
            except msgpack.OutOfData:
                if len(buf) > self.max_frame:
                    # a map header announcing more than max_frame bytes: not a frame
                    self._reject(f"frame: no complete map within {self.max_frame} bytes", 1)
                    continue
                later = self._later_frame() if later_frames else 0
                if later:
                    # garbage that looks like the start of a map has swallowed real frames
                    # behind it: skip to the first complete frame
                    self._reject(f"frame: skipped {later} byte(s) of an unfinishable map", later)
                    continue
                return _NOT_YET  # half a frame: not yet
            except Exception as exc:  # the peer is untrusted: any decode failure is garbage
                self._reject(f"frame: undecodable bytes ({type(exc).__name__}: {exc})", 1)
                continue
            self._clean = True
            used = self._origin + self._unpacker.tell() - self._base
            del buf[:used]
            self._base += used
            return obj
        return _NOT_YET

    def _drop(self, n: int) -> None:
        """Forget the ``n`` oldest bytes from the head on (those beyond the buffer never came
        in), keeping the unpacker at the new head."""
        head = self._base
        del self._buf[:n]
        self._base += n
        if not self._clean:  # mid-object or failed: parse afresh from the new head
            self._unpacker = self._new_unpacker()
            self._origin = self._fed_to = self._base
            self._clean = True
            return
        held = self._fed_to - head  # bytes it was fed beyond the old head
        if held > 0:
            self._unpacker.read_bytes(min(n, held))
        if self._fed_to < self._base:  # it skips what it never saw
            self._origin += self._base - self._fed_to
            self._fed_to = self._base

    def _probe(self, at: int) -> bool | None:
        """Whether a complete, acceptable frame starts at stream offset ``at``; None while its
        map is incomplete (more bytes may complete it)."""
        i = at - self._base
        window = self._buf[i : i + self.max_frame + 1]
        try:
            obj = msgpack.unpackb(
                window,
                raw=False,
                max_str_len=self.max_buffer,
                max_bin_len=self.max_buffer,
                max_array_len=64,
                max_map_len=64,
                max_ext_len=0,
            )
        except msgpack.ExtraData as exc:  # a complete object, and bytes after it
            obj = exc.unpacked
        except (msgpack.FormatError, msgpack.StackError, UnicodeDecodeError):
            return False  # undecodable at a byte it has: more bytes change nothing
        except Exception:
            # incomplete (a plain ValueError), or refused by a length limit or the str-keys
            # rule: more bytes may complete the former and never change the latter, so trying
            # again costs time, never the answer
            return False if len(window) > self.max_frame else None
        try:
            from_map(obj)
        except FrameError:
            return False
        return True

    def _later_frame(self) -> int:
        """Offset of the first complete frame after the head, or 0 (only on a stalled head)."""
        end = self._base + len(self._buf)
        if end == self._probed_end:  # every later map start was tried on these bytes
            return 0
        lo = self._base + 1
        retry, self._probes = [p for p in self._probes if p >= lo], []
        for k, at in enumerate(retry):
            found = self._probe(at)
            if found:
                self._probes += retry[k + 1 :]
                return at - self._base
            if found is None:
                self._probes.append(at)
        buf = self._buf
        for at in range(max(self._probed_to, lo), end):
            if buf[at - self._base] not in _MAP_START:
                continue
            found = self._probe(at)
            if found:
                self._probed_to = at + 1
                return at - self._base
            if found is None:
                self._probes.append(at)
        self._probed_to = self._probed_end = end
        return 0

    def _skip_garbage(self) -> None:
        n = 0
        while n < len(self._buf) and self._buf[n] not in _MAP_START:
            n += 1
        self._drop(n)
        self.garbage_bytes += n
        self.last_error = f"frame: skipped {n} garbage byte(s)"

    def _reject(self, message: str, skip: int) -> None:
        if skip:
            self._drop(skip)
            self.garbage_bytes += skip
        else:
            self.rejected += 1
        self.last_error = message
