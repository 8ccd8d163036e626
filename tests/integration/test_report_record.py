"""Reports and exports of real recordings of the whole set on the simulated testbed.

- the demo's recording round-trips through ``.mat``, and ``fusion-svc report`` on it gives
  the demo's own figures (the demo writes through the same code, from the recording alone);
- a recording made with ``fusion-svc record`` on a set started with ``up --sim`` reports
  every figure the demo does (process figures included), and a truncated copy still exports
  and reports.

Real processes, real pipes, temp directories; two short runs (~18 s and ~15 s).
"""

import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fusion_svc.export import mat_name, tables_from_records
from fusion_svc.recording import read_recording
from fusion_svc.status import PROCESS_NAMES, read_status

pytestmark = pytest.mark.slow


def _cli(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "fusion_svc", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def _mat_equals_tables(mat_path, tables):
    from scipy.io import loadmat

    m = loadmat(mat_path)
    for pipe, table in tables.tables.items():
        s = m[mat_name(pipe)][0, 0]
        assert list(s.dtype.names) == [mat_name(c.name) for c in table.columns], pipe
        for c in table.columns:
            col, want = s[mat_name(c.name)].ravel(), table.data[c.name]
            assert col.size == len(want), (pipe, c.name)
            if c.kind == "str":
                got = ["" if np.size(v) == 0 else str(np.ravel(v)[0]) for v in col]
                assert got == [w or "" for w in want], (pipe, c.name)
            else:
                exp = np.array([math.nan if w is None else float(w) for w in want])
                np.testing.assert_array_equal(col.astype(float), exp, err_msg=f"{pipe} {c.name}")


def test_demo_recording_round_trips_and_reports_the_demos_figures(tmp_path):
    out = tmp_path / "demo"
    r = _cli("demo", "--duration", 18, "--out", out, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    demo = json.loads((out / "report.json").read_text())
    rec = out / "run.msgpack"
    r = _cli("report", rec, "--out", tmp_path / "again")
    assert r.returncode == 0, r.stderr[-3000:]
    again = json.loads((tmp_path / "again" / "report.json").read_text())
    assert demo.pop("exit_code") == 0
    assert again == demo
    # the figures are real: both cameras, fused accuracy against the sim's truth, processes
    assert demo["truth"] == "sim" and demo["rmse_mm"]["fused"] is not None
    assert set(demo["fps"]) == {"xbox360", "kinect_v2"} and min(demo["fps"].values()) > 5
    assert demo["latency_ms"]["p50"] is not None
    assert demo["controller"] == "lqi"  # the default
    assert set(PROCESS_NAMES) <= set(demo["cpu_percent"]) and set(PROCESS_NAMES) <= set(
        demo["rss_mb"]
    )
    r = _cli("export", rec, "--mat", tmp_path / "run.mat")
    assert r.returncode == 0, r.stderr[-3000:]
    tables = tables_from_records(read_recording(rec)[0])
    assert {"track.xbox360", "track.kinect_v2", "command", "world"} <= set(tables.tables)
    _mat_equals_tables(tmp_path / "run.mat", tables)


def _wait_until_commanding(fifo, timeout_s=90.0):
    """Until central commands in mode ``track`` (every process up, both cameras fused); on a
    loaded machine the first start of a child can take long."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = read_status(fifo)
        if st.get("central", {}).get("state") == "track" and all(n in st for n in PROCESS_NAMES):
            return
        time.sleep(0.5)
    pytest.fail(f"the set in {fifo} did not reach mode 'track' within {timeout_s:.0f} s")


def test_record_on_a_running_set_reports_and_a_truncated_copy_still_does(tmp_path, spawn):
    fifo = tmp_path / "fifo"
    up = spawn(
        "up", "--sim", "--quiet", "--fifo-dir", str(fifo), "--log-dir", str(tmp_path / "logs")
    )  # fmt: skip
    _wait_until_commanding(fifo)
    rec = tmp_path / "run.msgpack"
    r = _cli("record", "--fifo-dir", fifo, "--out", rec, "--duration", 15, timeout=60)
    assert r.returncode == 0, r.stderr[-3000:]
    up.send_signal(signal.SIGTERM)
    assert up.wait(timeout=60) == 0
    r = _cli("report", rec, "--out", tmp_path / "rep")
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert 14 <= rep["duration_s"] <= 16
    assert set(rep["fps"]) == {"xbox360", "kinect_v2"} and min(rep["fps"].values()) > 5
    assert rep["rmse_mm"]["fused"] is not None and rep["latency_ms"]["p50"] is not None
    assert set(PROCESS_NAMES) <= set(rep["cpu_percent"])
    assert set(rep["restarts"]) >= set(PROCESS_NAMES)
    assert set(rep["frames_dropped"]) == {
        "track.xbox360",
        "track.kinect_v2",
        "command",
        "beam",
        "actuator",
    }
    data = rec.read_bytes()
    cut = tmp_path / "cut.msgpack"
    cut.write_bytes(data[: len(data) * 2 // 3 + 5])  # most likely inside a record
    r = _cli("report", cut, "--out", tmp_path / "cut")
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((tmp_path / "cut" / "report.json").read_text())["fps"]["xbox360"] > 5
    r = _cli("export", cut, "--mat", tmp_path / "cut.mat", "--out", tmp_path / "cut-csv")
    assert r.returncode == 0, r.stderr[-3000:]
    _mat_equals_tables(tmp_path / "cut.mat", tables_from_records(read_recording(cut)[0]))
