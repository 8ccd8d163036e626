import csv
import json
import math
import subprocess
import sys
from dataclasses import asdict

import numpy as np
import pytest

from fusion_svc import export
from fusion_svc.errors import ConfigError
from fusion_svc.export import frame_columns, mat_name, tables_from_records, write_mat
from fusion_svc.recording import read_recording
from fusion_svc.sim.world import WorldState
from fusion_svc.wire import SetpointFrame, TrackFrame, pack_map, to_json_dict
from tests.test_wire import command, track


def _recording(path, *, extra=()):
    """A recording of every record kind: both tracks (one with K/z/face null first), commands,
    a set-point, sim truth, a status sample, plus ``extra`` records."""
    recs = []
    t = 100.0
    for i in range(4):
        nulls = dict(K=None, z=None, face=None, state="searching") if i == 0 else {}
        for sensor in ("xbox360", "kinect_v2"):
            f = track(seq=i, sensor=sensor, src=f"tracker.{sensor}", t_capture=t + i, **nulls)
            recs.append({"pipe": f"track.{sensor}", "t_rx": t + i + 0.01, "frame": to_json_dict(f)})
        c = command(
            seq=i, t_send=t + i + 0.02, beam_hold=i == 1, mode="hold" if i == 0 else "track"
        )
        recs.append({"pipe": "command", "t_rx": t + i + 0.03, "frame": to_json_dict(c)})
        w = WorldState(t=t + i, depth_mm=700.0 - i, inlet_mA=90.0 + i, outlet_mA=0.5 * i)
        recs.append({"pipe": "world", "t_rx": t + i + 0.04, "frame": asdict(w)})
    sp = SetpointFrame(src="setpoint", seq=0, t_send=t + 2.5, by_mm=-5.0)
    recs.append({"pipe": "setpoint", "t_rx": t + 2.5, "frame": to_json_dict(sp)})
    doc = {"name": "central", "pid": 1, "state": "track"}
    recs.append(
        {
            "pipe": "status",
            "t_rx": t + 3.0,
            "frame": {"name": "central", "doc": json.dumps(doc), "cpu_percent": None},
        }
    )
    recs += list(extra)
    with open(path, "wb") as f:
        for r in recs:
            f.write(pack_map(r))
    return recs


def test_columns_come_from_the_schema_not_the_first_frame(tmp_path):
    rec = tmp_path / "run.msgpack"
    _recording(rec)
    t = tables_from_records(read_recording(rec)[0])
    export.write_csv(t, tmp_path / "csv")
    with open(tmp_path / "csv" / "track.xbox360.csv") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header == [c.name for c in frame_columns(TrackFrame)]
    # the first frame's K is null: no bare 'K' column, K[0]/K[1] once, in schema order
    assert "K" not in header and header.count("K[0]") == 1
    assert header.index("K[0]") == header.index("R") + 1
    k0 = header.index("K[0]")
    assert rows[1][k0] == "" and float(rows[2][k0]) == 0.3
    assert header[:2] == ["t_rx", "t_rx_s"] and float(rows[1][1]) == 0.0
    assert float(rows[2][1]) == pytest.approx(1.0)  # from the recording's first record
    assert "t_capture_s" in header and "t_send_s" in header


def test_unknown_frame_types_and_bad_records_are_skipped_with_a_count(tmp_path):
    rec = tmp_path / "run.msgpack"
    extra = [
        {"pipe": "gizmo", "t_rx": 101.0, "frame": {"type": "gizmo", "a": 1}},
        {"pipe": "gizmo", "t_rx": 101.1, "frame": {"type": "gizmo", "a": 2}},
        {"pipe": "command", "t_rx": 101.2, "frame": to_json_dict(track())},
        {"no": "pipe"},
    ]
    _recording(rec, extra=extra)
    t = tables_from_records(read_recording(rec)[0])
    assert "gizmo" not in t.tables and len(t.tables["command"]) == 4
    assert t.skipped == {
        "gizmo: records of unknown type 'gizmo'": 2,
        "status samples (free-form JSON: `fusion-svc decode` shows them)": 1,
        "command: records of type 'track' on a pipe of 'command'": 1,
        "records without a pipe name and a frame map": 1,
    }


def _equal(mat_col, values, kind):
    col = mat_col.ravel()
    assert col.size == len(values)
    for got, want in zip(col, values, strict=True):
        if kind == "str":
            got = "" if np.size(got) == 0 else str(np.ravel(got)[0])
            assert got == (want or "")
        elif want is None:
            assert math.isnan(float(got))
        else:
            assert float(got) == float(want)


def test_mat_round_trip_every_pipe_every_column(tmp_path):
    from scipy.io import loadmat

    rec = tmp_path / "run.msgpack"
    _recording(rec)
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "export", str(rec), "--mat", str(tmp_path / "r.mat")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    t = tables_from_records(read_recording(rec)[0])
    assert set(t.tables) == {"track.xbox360", "track.kinect_v2", "command", "world", "setpoint"}
    m = loadmat(tmp_path / "r.mat")
    assert float(m["recording"][0, 0]["t0"].ravel()[0]) == t.t0 == 100.01
    for pipe, table in t.tables.items():
        s = m[mat_name(pipe)][0, 0]
        assert list(s.dtype.names) == [mat_name(c.name) for c in table.columns]
        for c in table.columns:
            _equal(s[mat_name(c.name)], table.data[c.name], c.kind)
    assert m["track_xbox360"][0, 0]["seq"].dtype == np.int64
    assert m["command"][0, 0]["beam_hold"].ravel().tolist() == [0, 1, 0, 0]


def test_mat_names():
    assert mat_name("track.kinect_v2") == "track_kinect_v2"
    assert mat_name("P[0][1]") == "P_0_1" and mat_name("x[1]") == "x_1"


def test_parquet_typed_columns_or_a_message_naming_the_extra(tmp_path, monkeypatch):
    rec = tmp_path / "run.msgpack"
    _recording(rec)
    t = tables_from_records(read_recording(rec)[0])
    try:
        import pyarrow.parquet as pq
    except ImportError:
        pq = None
    if pq is not None:
        export.write_parquet(t, tmp_path / "pq")
        pt = pq.read_table(tmp_path / "pq" / "track.xbox360.parquet")
        assert pt.column_names == [c.name for c in frame_columns(TrackFrame)]
        assert str(pt.schema.field("seq").type) == "int64"
        assert str(pt.schema.field("state").type) == "string"
        assert pt.column("K[0]").to_pylist() == t.tables["track.xbox360"].data["K[0]"]
        assert pt.column("K[0]").null_count == 1
        cmd = pq.read_table(tmp_path / "pq" / "command.parquet")
        assert str(cmd.schema.field("beam_hold").type) == "bool"
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # as if not installed
    with pytest.raises(ConfigError, match=r"fusion-svc\[parquet\]"):
        export.write_parquet(t, tmp_path / "pq2")
    assert not (tmp_path / "pq2").exists()


def test_truncated_recording_exports_up_to_its_last_whole_record(tmp_path):
    rec = tmp_path / "run.msgpack"
    recs = _recording(rec)
    data = rec.read_bytes()
    last = len(pack_map(recs[-1]))
    rec.write_bytes(data[: len(data) - last // 2])  # half of the last record (a status)
    (tmp_path / "whole.msgpack").write_bytes(data[: len(data) - last])
    err = {}
    for name in ("run", "whole"):
        out = subprocess.run(
            [
                sys.executable, "-m", "fusion_svc", "export", str(tmp_path / f"{name}.msgpack"),
                "--mat", str(tmp_path / f"{name}.mat"), "--out", str(tmp_path / f"{name}-csv"),
            ],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        err[name] = out.stderr
    assert "incomplete record" in err["run"] and "incomplete record" not in err["whole"]
    for pipe in ("track.xbox360", "command", "world", "setpoint"):
        a = (tmp_path / "run-csv" / f"{pipe}.csv").read_text()
        assert a == (tmp_path / "whole-csv" / f"{pipe}.csv").read_text()
    from scipy.io import loadmat

    assert loadmat(tmp_path / "run.mat")["world"][0, 0]["t"].size == 4


def test_export_needs_an_output(tmp_path):
    rec = tmp_path / "run.msgpack"
    _recording(rec)
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "export", str(rec)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 78 and "--mat" in out.stderr


def test_write_mat_of_a_recording_without_truth(tmp_path):
    from scipy.io import loadmat

    recs = [
        {"pipe": "command", "t_rx": 5.0, "frame": to_json_dict(command())},
    ]
    write_mat(tables_from_records(recs), tmp_path / "a.mat")
    m = loadmat(tmp_path / "a.mat")
    assert "world" not in m and m["command"][0, 0]["mode"].ravel()[0][0] == "track"
