import json
import subprocess
import sys

import numpy as np
import pytest

from fusion_svc.report import build_report, compute_metrics, process_figures, series_from_records
from fusion_svc.report_plot import hold_intervals, plot_report, time_origin
from fusion_svc.wire import pack_map


def _records(noise_fused=0.3, settle_after=5.0):
    rng = np.random.default_rng(1)
    recs = []
    ts = np.arange(0.0, 60.0, 0.048)
    for t in ts:  # truth: 700 until 20 s, then a first-order move to 690 (tau 1 s), back at 40
        if t < 20:
            d = 700.0
        elif t < 40:
            d = 690.0 + 10.0 * np.exp(-(t - 20.0) / 1.0)
        else:
            d = 700.0 - 10.0 * np.exp(-(t - 40.0) / 1.0)
        recs.append(
            {
                "pipe": "world",
                "t_rx": t,
                "frame": {"t": t, "depth_mm": d, "inlet_mA": 100.0, "outlet_mA": 0.0},
            }
        )
        ref = 690.0 if 20 <= t < 40 else 700.0
        recs.append(
            {
                "pipe": "command",
                "t_rx": t,
                "frame": {
                    "t_send": t,
                    "t_capture": t - 0.03,
                    "u_mA": 100.0,
                    "ref_mm": ref,
                    "est_mm": d + rng.normal(0, noise_fused),
                    "mode": "track",
                    "beam_hold": t < 1.0,
                },
            }
        )
    for sensor, sd in (("xbox360", 2.0), ("kinect_v2", 1.5)):
        for i, t in enumerate(np.arange(0.0, 60.0, 1 / 30)):
            d = np.interp(t, ts, [r["frame"]["depth_mm"] for r in recs if r["pipe"] == "world"])
            recs.append(
                {
                    "pipe": f"track.{sensor}",
                    "t_rx": t,
                    "frame": {
                        "t_capture": t,
                        "x": [d + rng.normal(0, sd), 0.0],
                        "z": None,
                        "face": None if i % 20 == 0 else [1, 2, 3, 4],
                        "state": "warming_up" if t < 1 else "tracking",
                    },
                }
            )
    return recs


def test_metrics_on_known_signals():
    m = compute_metrics(series_from_records(_records()))
    assert m["fps"]["xbox360"] == pytest.approx(30.0, rel=1e-3)
    assert m["detect_rate"]["kinect_v2"] == pytest.approx(0.95, abs=0.001)
    assert m["rmse_mm"]["xbox360"] == pytest.approx(2.0, rel=0.1)
    assert m["rmse_mm"]["kinect_v2"] == pytest.approx(1.5, rel=0.1)
    assert m["rmse_mm"]["fused"] == pytest.approx(0.3, rel=0.1)
    assert m["fused_std_static_mm"] == pytest.approx(0.3, rel=0.15)
    # 10 mm exponential with tau 1 s enters the ±1 mm band at ln(10) s
    assert m["settling_time_s"] == pytest.approx(np.log(10.0), abs=0.05)
    assert m["overshoot_mm"] == 0.0
    assert m["steady_state_rms_mm"] == pytest.approx(0.0, abs=0.01)
    assert m["beam_hold_fraction"] == pytest.approx(1.0 / 60.0, abs=0.002)


def test_never_settling_is_null_not_a_number():
    recs = [r for r in _records() if r["pipe"] != "world"]
    for t in np.arange(0, 60, 0.048):  # truth never moves
        recs.append(
            {
                "pipe": "world",
                "t_rx": t,
                "frame": {"t": t, "depth_mm": 700.0, "inlet_mA": 0.0, "outlet_mA": 0.0},
            }
        )
    m = compute_metrics(series_from_records(recs))
    assert m["settling_time_s"] is None
    assert m["steady_state_rms_mm"] == pytest.approx(10.0, abs=0.01)


def test_plot_written(tmp_path):
    p = tmp_path / "r.png"
    plot_report(series_from_records(_records()), str(p))
    assert p.stat().st_size > 10_000


def test_hold_before_the_first_estimate_is_no_reference_step():
    recs = _records()
    early = [
        {
            "pipe": "command",
            "t_rx": -1.0 + 0.048 * k,
            "frame": {
                "t_send": -1.0 + 0.048 * k,
                "t_capture": -1.0 + 0.048 * k,
                "u_mA": 0.0,
                "ref_mm": 0.0,
                "est_mm": 0.0,
                "mode": "hold",
                "beam_hold": True,
            },
        }
        for k in range(20)
    ]
    m = compute_metrics(series_from_records(early + recs))
    assert m["settling_time_s"] == pytest.approx(np.log(10.0), abs=0.05)
    assert m["fused_std_static_mm"] == pytest.approx(0.3, rel=0.15)


def test_no_world_samples_gives_null_accuracy_and_control_from_the_fused_estimate():
    # a real-testbed recording: no truth, so no accuracy figures; the control figures judge
    # central's fused estimate instead, and say so
    recs = [r for r in _records(noise_fused=0.05) if r["pipe"] != "world"]
    m = compute_metrics(series_from_records(recs))
    assert m["rmse_mm"] == {"xbox360": None, "kinect_v2": None, "fused": None}
    assert m["control_depth"] == "fused"
    assert m["settling_time_s"] == pytest.approx(np.log(10.0), abs=0.1)
    assert m["fused_std_static_mm"] == pytest.approx(0.05, rel=0.2)
    assert compute_metrics(series_from_records(_records()))["control_depth"] == "truth"


def test_bad_world_samples_are_skipped_not_a_crash():
    good = _records()
    bad = [
        {"pipe": "world", "t_rx": 1.0, "frame": f}
        for f in (
            {"t": 1.0},
            {"t": float("nan"), "depth_mm": 700.0},
            {"t": 2.0, "depth_mm": "x"},
            None,
        )
    ]
    s = series_from_records(good + bad)
    ref = series_from_records(good)
    assert np.array_equal(s.truth_t, ref.truth_t) and np.array_equal(s.truth_mm, ref.truth_mm)
    assert compute_metrics(s) == compute_metrics(ref)


def _status(t, name, doc, cpu=None, rss=None):
    return {
        "pipe": "status",
        "t_rx": t,
        "frame": {"name": name, "doc": json.dumps(doc), "cpu_percent": cpu, "rss_mb": rss},
    }


def test_process_figures_from_status_samples():
    recs = [
        _status(1.0, "tracker.xbox360", {"pid": 10, "dropped": 0}, None, 50.0),
        _status(2.0, "tracker.xbox360", {"pid": 10, "dropped": 2}, 40.0, 55.0),
        _status(3.0, "tracker.xbox360", {"pid": 11, "dropped": 0}, 60.0, 52.0),
        _status(
            2.0, "central", {"pid": 20, "commands_dropped": 1, "controller": "lqi"}, 10.0, 80.0
        ),
        _status(2.5, "actuator", {"pid": 30, "latency_ms": {"p50": 40.0, "p99": 90.0}}),
        {"pipe": "status", "t_rx": 2.6, "frame": {"name": "central", "doc": "not json"}},
    ]
    pipes = ["track.xbox360", "track.kinect_v2", "command", "beam"]
    f = process_figures(recs, pipes)
    assert f["latency_ms"] == {"p50": 40.0, "p99": 90.0}
    assert f["controller"] == "lqi"  # central's last parsed status ("not json" is skipped)
    assert f["cpu_percent"] == {"tracker.xbox360": 50.0, "central": 10.0}
    assert f["rss_mb"] == {"tracker.xbox360": 55.0, "central": 80.0}
    # no supervisor: restarts are the pid changes seen
    assert f["restarts"] == {"tracker.xbox360": 1, "central": 0, "actuator": 0}
    # the last status of each writer; a pipe whose counter is unknown is left out
    assert f["frames_dropped"] == {
        "track.xbox360": 0,
        "track.kinect_v2": None,
        "command": 1,
        "beam": None,  # central's sample here has no beam_dropped: unknown, not 0
    }
    sup = _status(4.0, "supervisor", {"pid": 1, "restarts": {"tracker.xbox360": 3}})
    assert process_figures(recs + [sup], pipes)["restarts"] == {"tracker.xbox360": 3}
    assert process_figures([], [])["latency_ms"] == {"p50": None, "p99": None}
    assert process_figures([], [])["controller"] is None


def test_unknown_pipes_and_bad_records_are_counted_not_a_crash():
    recs = _records()
    extra = [
        {"pipe": "gizmo", "t_rx": 3.0, "frame": {"type": "gizmo"}},
        {"pipe": "command", "t_rx": 3.0, "frame": {"t_send": "x"}},
        {"pipe": "track.xbox360", "t_rx": 3.0, "frame": None},
        {"pipe": "status", "t_rx": 3.0, "frame": 5},
    ]
    r = build_report(recs + extra)
    assert r["skipped"] == {"command": 1, "track.xbox360": 1}
    assert r["records"]["gizmo"] == 1 and r["records"]["command"] == 1251
    assert {k: r[k] for k in ("rmse_mm", "settling_time_s")} == {
        k: v for k, v in build_report(recs).items() if k in ("rmse_mm", "settling_time_s")
    }


def test_hold_intervals_carry_the_reason_and_times_start_at_the_first_estimate():
    recs = _records()
    recs.append(_status(0.5, "central", {"beam_hold": True, "reason": "no camera for 250 ms"}))
    s = series_from_records(recs)
    (a, b, label), *rest = hold_intervals(s)
    assert rest == [] and a == 0.0 and b == pytest.approx(1.008, abs=0.05)
    assert label == "no camera for # ms"
    beam = [
        {
            "pipe": "beam",
            "t_rx": 0.2,
            "frame": {"t_send": 0.2, "permit": False, "reason": "startup"},
        }
    ]
    assert hold_intervals(series_from_records(recs + beam))[0][2] == "startup"
    assert time_origin(s) == (0.0, "the first fused estimate")
    hold_first = [
        {
            "pipe": "command",
            "t_rx": -2.0,
            "frame": {
                "t_send": -2.0, "t_capture": -2.0, "u_mA": 0.0, "ref_mm": 0.0, "est_mm": 0.0,
                "mode": "hold", "beam_hold": True,
            },
        }
    ]  # fmt: skip
    assert time_origin(series_from_records(hold_first + recs))[0] == 0.0
    no_cmd = [r for r in recs if r["pipe"] != "command"]
    assert time_origin(series_from_records(no_cmd)) == (0.0, "the recording's start")


def _write(path, recs):
    with open(path, "wb") as f:
        for r in recs:  # numpy scalars as plain values, as a real recording has them
            f.write(pack_map(json.loads(json.dumps(r, default=lambda o: o.item()))))


def _report_cli(rec, out):
    return subprocess.run(
        [sys.executable, "-m", "fusion_svc", "report", str(rec), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_report_command_without_truth_and_on_a_truncated_recording(tmp_path):
    recs = [r for r in _records() if r["pipe"] != "world"]
    recs.append(_status(59.0, "actuator", {"pid": 3, "latency_ms": {"p50": 41.0, "p99": 80.0}}))
    rec = tmp_path / "real.msgpack"
    _write(rec, recs)
    out = _report_cli(rec, tmp_path / "a")
    assert out.returncode == 0, out.stderr
    a = json.loads((tmp_path / "a" / "report.json").read_text())
    assert a["truth"] is None and a["rmse_mm"]["fused"] is None and a["control_depth"] == "fused"
    assert a["latency_ms"] == {"p50": 41.0, "p99": 80.0} and a["fps"]["kinect_v2"] > 29
    assert (tmp_path / "a" / "report.png").stat().st_size > 10_000
    data = rec.read_bytes()
    rec.write_bytes(data[:-7])  # the last record cut
    out = _report_cli(rec, tmp_path / "b")
    assert out.returncode == 0, out.stderr
    assert "incomplete record" in out.stderr
    b = json.loads((tmp_path / "b" / "report.json").read_text())
    assert b["latency_ms"] == {"p50": None, "p99": None}  # that record is gone, the rest is not
    assert b["fps"] == a["fps"] and b["settling_time_s"] == a["settling_time_s"]
    rec.write_bytes(b"")
    out = _report_cli(rec, tmp_path / "c")
    assert out.returncode == 78 and "no whole record" in out.stderr


def test_report_of_a_real_testbed_run_without_truth(tmp_path):
    """The original testbed's closed-loop run expt1_run0 (fused depth, set-point, current;
    0.1667 s apart) as central's commands: no truth, so no accuracy figures and a picture
    without truth; the fused depth's figures are there."""
    from tests.conftest import shared_data

    d = shared_data("closed_loop")
    cols = {
        k: np.loadtxt(d / f"expt1_run0_{k}.csv") for k in ("fused_mm", "setpoint_mm", "current_mA")
    }
    recs = []
    for i, (est, ref, u) in enumerate(zip(*cols.values(), strict=True)):
        t = 1000.0 + i / 6.0
        frame = {
            "t_send": t, "t_capture": t - 0.05, "u_mA": float(u), "ref_mm": float(ref),
            "est_mm": float(est), "mode": "track", "beam_hold": False,
        }  # fmt: skip
        recs.append({"pipe": "command", "t_rx": t, "frame": frame})
    r = build_report(recs)
    assert r["truth"] is None and r["rmse_mm"] == {"fused": None}
    assert r["control_depth"] == "fused" and r["settling_time_s"] is None  # a constant set-point
    # the rest segment: 5 s after the first command to the first step (none: the last command)
    t = 1000.0 + np.arange(len(recs)) / 6.0
    rest = (t >= 1005.0) & (t < t[-1])
    assert r["fused_std_static_mm"] == pytest.approx(np.std(cols["fused_mm"][rest]), abs=1e-3)
    assert r["duration_s"] == pytest.approx((len(recs) - 1) / 6.0, abs=0.1)
    plot_report(series_from_records(recs), str(tmp_path / "real.png"))
    assert (tmp_path / "real.png").stat().st_size > 10_000
