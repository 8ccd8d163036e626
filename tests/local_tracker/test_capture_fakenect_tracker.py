"""The whole tracker process on the Kinect 360 path, replaying a generated dump under
libfreenect's ``fakenect`` (acceptance: track depth within 3 mm RMS of the dump's truth).

Skips, with the reason, where ``fakenect`` or the ``freenect`` binding is absent.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.pipes import FifoReader, ensure_dir, pipe_path
from fusion_svc.sim.dump import sim_frame_source, write_fakenect_dump

pytestmark = pytest.mark.hardware

#: the child's environment: this checkout first; fakenect builds that loop the dump told not to
_ENV = {**os.environ, "FAKENECT_LOOP": "0", "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
#: dump length and tracker run time, s (the tracker stops before the dump ends)
DUMP_S, RUN_S = 4.0, 3.5


def _need_fakenect() -> str:
    exe = shutil.which("fakenect")
    if exe is None:
        pytest.skip("libfreenect's fakenect is not installed (Debian libfreenect-bin)")
    if (
        subprocess.run([sys.executable, "-c", "import freenect"], capture_output=True).returncode
        != 0
    ):
        pytest.skip("the 'freenect' binding is not installed (pip install 'fusion-svc[kinect]')")
    return exe


def test_tracker_under_fakenect_tracks_the_dump_truth(tmp_path: Path) -> None:
    exe = _need_fakenect()
    dump_dir = tmp_path / "dump"
    # a slow 2 mm sine: the head breathing on the bladder
    write_fakenect_dump(
        dump_dir, sim_frame_source(Config(), amplitude_mm=2.0, period_s=6.0), seconds=DUMP_S
    )
    fifo = ensure_dir(tmp_path / "fifo")
    frames = []
    with FifoReader(pipe_path(fifo, "track.xbox360")) as reader:
        proc = subprocess.Popen(
            [
                exe,
                str(dump_dir),
                sys.executable,
                "-m",
                "fusion_svc",
                "tracker",
                "--sensor",
                "xbox360",
                "--source",
                "freenect",
                "--fifo-dir",
                str(fifo),
                "--duration",
                str(RUN_S),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=_ENV,
        )
        try:
            deadline = time.monotonic() + RUN_S + 20
            while proc.poll() is None and time.monotonic() < deadline:
                frames += reader.read()
                time.sleep(0.01)
            frames += reader.read()
        finally:
            if proc.poll() is None:
                proc.kill()
            out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0, out
    assert "depth mode raw11" in out and "fakenect dump" in out, out
    assert len(frames) >= 0.8 * 30 * (RUN_S - 1.0), out

    with (dump_dir / "truth.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    t_truth = np.array([float(r["t_s"]) for r in rows])
    z_truth = np.array([float(r["truth_mm"]) for r in rows])
    # fakenect plays the dump from the first depth read: track frame 0 is dump frame 0
    t = np.array([f.t_capture for f in frames]) - frames[0].t_capture
    tracking = np.array([f.state == "tracking" for f in frames])
    assert tracking.mean() > 0.6, [f.state for f in frames]
    d = np.array([f.x[0] for f in frames])[tracking]
    truth = np.interp(t[tracking], t_truth, z_truth)
    rms = float(np.sqrt(np.mean((d - truth) ** 2)))
    print(f"\nfakenect: track depth RMS error {rms:.2f} mm over {tracking.sum()} frames")
    assert rms < 3.0, f"track depth RMS error {rms:.2f} mm over {tracking.sum()} frames"
    assert all(f.detector == "cpu" and f.sensor == "xbox360" for f in frames)
