"""Tests of ``--save-frames`` (fusion_svc/local_tracker/frame_saver.py)."""

from __future__ import annotations

import errno
import threading
from pathlib import Path

import numpy as np
import pytest

from fusion_svc.errors import ConfigError
from fusion_svc.local_tracker import capture_replay as cr
from fusion_svc.local_tracker import frame_saver as fs
from fusion_svc.local_tracker.capture import RGBDFrame


def _frames(n: int) -> list[RGBDFrame]:
    rng = np.random.default_rng(3)
    return [
        RGBDFrame(
            rng.integers(0, 256, (16, 24, 3), dtype=np.uint8),
            rng.integers(0, 4000, (12, 20), dtype=np.uint16),
            1.0 + k / 30,
        )
        for k in range(n)
    ]


def test_a_full_queue_drops_and_counts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    gate = threading.Event()
    real = fs.npz_bytes

    def slow(frame, *, compresslevel):
        gate.wait(5)
        return real(frame, compresslevel=compresslevel)

    monkeypatch.setattr(fs, "npz_bytes", slow)
    saver = fs.FrameSaver(tmp_path, sensor="kinect_v2", max_queue=2)
    results = [saver.save(f) for f in _frames(6)]
    gate.set()
    saver.close()
    assert results[:2] == [True, True] and not all(results)
    assert saver.saved == sum(results) and saver.dropped == results.count(False)
    assert len(cr.load_index(tmp_path)[1]) == saver.saved


@pytest.mark.parametrize(
    "failure",
    [OSError(errno.ENOSPC, "No space left on device"), TypeError("cannot encode")],
    ids=["enospc", "other"],
)
def test_close_returns_when_the_writer_died_with_a_full_queue(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, failure: Exception
) -> None:
    gate = threading.Event()

    def failing(frame, *, compresslevel):
        gate.wait(5)
        raise failure

    monkeypatch.setattr(fs, "npz_bytes", failing)
    saver = fs.FrameSaver(tmp_path, sensor="xbox360", max_queue=2)
    assert saver.save(_frames(1)[0])
    for _ in range(100):  # the writer has taken the first frame and is writing it
        if saver._q.empty():
            break
        threading.Event().wait(0.005)
    assert all(saver.save(f) for f in _frames(2))  # the queue is full again
    gate.set()
    saver._thread.join(2)
    closer = threading.Thread(target=saver.close, daemon=True)
    closer.start()
    closer.join(2)
    assert not closer.is_alive(), "close() blocked on a queue nobody drains"
    assert saver.error is failure and saver.saved == 0 and saver.dropped == 3
    assert not saver.save(_frames(1)[0]) and saver.dropped == 4


def test_saver_refuses_a_directory_with_a_recording(tmp_path: Path) -> None:
    with fs.FrameSaver(tmp_path) as saver:
        saver.save(_frames(1)[0])
    with pytest.raises(ConfigError, match="already holds a recording"):
        fs.FrameSaver(tmp_path)
