"""Tests of fusion_svc/bench/suite.py (``bench all``): the page comes from the JSON."""

import argparse
from pathlib import Path

from fusion_svc.bench import suite


def _doc(**kw):
    return kw | {"machine": {"cpu": "Test CPU", "cores": 2, "load_avg_1m": 0.1}}


def test_page_has_a_table_per_bench_and_the_machine():
    docs = {
        "ipc": _doc(
            fifo_msgpack={"p50_us": 41.5, "p99_us": 90.0, "msgs_per_s": 50000, "dropped": 3},
            zmq_ipc=None,
            frame_bytes=260,
        ),
        "latency": _doc(
            p50_ms=12.5,
            p99_ms=30.25,
            n=100,
            stages={"capture_to_track_sent": {"p50_ms": 6.5, "p99_ms": 9.0}},
            tracker={"xbox360": {"p50_ms": 6.0, "p99_ms": 8.0, "n": 900}},
            newest={"p50_ms": 9.5, "p99_ms": 20.0, "n": 100},
            variants={"fixed_grid": {"p50_ms": 30.5, "p99_ms": 44.0, "central_align_wait_s": 0.0}},
        ),
        "soak": _doc(duration_s=60, rss_growth_mb=0.5, fd_growth=0, frames_dropped=0, restarts={}),
        "load": _doc(tick_overruns=0, watchdog_trips=1, tick_jitter_p99_ms=3.5, exit_code=1),
    }
    md = suite.page(docs, source="docs/results")
    assert "| fifo_msgpack | 41.5 | 90 | 50000 | 3 |" in md
    assert "| zmq_ipc | skipped |" in md
    assert "| total: capture (oldest frame) → applied | 12.5 | 30.25 |" in md
    assert "| total: capture (newest frame) → applied | 9.5 | 20 |" in md
    assert "| total: capture (oldest frame) → applied | 30.5 | 44 |" in md  # the fixed grid
    assert "| xbox360 | 6 | 8 | 900 |" in md
    assert md.count("Test CPU") == 4 and "*The set exited 1 during this run.*" in md
    assert "do not edit by hand" in md and "Provisional" not in md
    assert "## soak, by hand" not in md
    docs["soak-1h"] = _doc(
        duration_s=3600.0, rss_growth_mb=3.2, fd_growth=0, frames_dropped=0, processes={}
    )
    assert "## soak, by hand: 3600.0 s" in suite.page(docs, source="x")
    docs["ipc"]["machine"]["load_avg_1m"] = 9.5  # a busy 2-core machine: said so
    assert "**Provisional**: ipc ran on a busy machine" in suite.page(docs, source="x")


def test_each_bench_gets_its_durations_and_config():
    a = argparse.Namespace(config="x.toml", soak_duration=3600.0, load_duration=200.0)
    assert suite.bench_argv("soak", Path("o.json"), a)[-2:] == ["--duration", "3600.0"]
    assert suite.bench_argv("load", Path("o.json"), a)[2:4] == ["--config", "x.toml"]
    assert suite.bench_argv("ipc", Path("o.json"), a) == ["--json", "o.json"]
    assert "--variants" not in suite.bench_argv("latency", Path("o.json"), a)  # a config given
    a.config = None
    assert suite.bench_argv("latency", Path("o.json"), a)[-1] == "--variants"
