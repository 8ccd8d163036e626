"""The CI-sized soak (about a minute of the whole set; ``pytest -m soak`` selects it) and the
pure helpers of the soak, resources and load benchmarks. Loose sanity bounds only: the 1 h
figures are the benchmark's."""

import argparse
import json

import pytest

from fusion_svc.bench import load, resources, soak


def test_growth_compares_the_first_and_last_three_samples():
    rows = [(t, 1.0, 100.0 + t, 20 + (t >= 5), 7) for t in range(8)]
    rss, fds = soak.growth(rows)
    assert rss == pytest.approx(5.0) and fds == 1
    assert soak.growth(rows[:5]) == (None, None)  # too short to say, not "no growth"


def test_resources_summary_sums_the_cpu_of_the_set():
    d = resources.summarise(
        {"central": [(0, 10.0, 50.0, 9, 1), (1, 20.0, 52.0, 9, 1)], "actuator": [(0, 2, 30, 5, 2)]}
    )
    assert d["processes"]["central"] == {"cpu_percent": 15.0, "rss_mb": 52.0, "samples": 2}
    assert d["total_cpu_percent"] == 17.0


def test_jitter_is_the_deviation_from_the_period():
    assert load.jitter_ms([0.0, 0.048, 0.100, 0.148], 0.048) == pytest.approx([0.0, 4.0, 0.0])


@pytest.mark.soak
def test_ci_soak_the_set_runs_a_minute_without_leaking_or_dropping(tmp_path):
    p = argparse.ArgumentParser()
    soak.add_arguments(p)
    out = tmp_path / "soak.json"
    args = p.parse_args(["--json", str(out), "--duration", "60", "--warmup", "20"])
    assert soak.run(args) == 0
    d = json.loads(out.read_text())
    assert d["duration_s"] == 60 and set(d["processes"]) >= {"central", "actuator"}
    assert sum(d["restarts"].values()) == 0  # nothing died
    assert abs(d["fd_growth"]) <= 2  # no descriptor leak (a tap reader may come and go)
    assert d["rss_growth_mb"] < 30.0  # loose: a leak of frames would be far more
