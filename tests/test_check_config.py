"""`fusion-svc check-config`, and `up` checking the whole configuration before it starts
anything: through the command line, where a user meets them."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from fusion_svc.check_config import PROCESSES, check, parse_sources
from fusion_svc.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]


def _cli(*args: str, env: dict | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fusion_svc", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def _errors(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if " ERROR " in ln]


@pytest.mark.parametrize(
    "toml, named, suggested",
    [
        ('[central]\nfuson = "naive"\n', "unknown key 'central.fuson'", "did you mean 'fusion'?"),
        ("[actuator]\nwatchdog = 0.2\n", "unknown key 'actuator.watchdog'", "'watchdog_s'"),
        ("[centrl]\nts_s = 0.048\n", "unknown key 'centrl'", "did you mean 'central'?"),
        ('[central]\nfusion = "naiv"\n', "central.fusion: expected one of", "'naive'"),
    ],
    ids=["key", "key-prefix", "section", "fusion-value"],
)
def test_check_config_names_the_bad_key_and_suggests_the_right_one(
    tmp_path, toml, named, suggested
):
    cfg = tmp_path / "c.toml"
    cfg.write_text(toml)
    out = _cli("check-config", "--sim", "--config", str(cfg))
    assert out.returncode == 78, out.stderr
    (line,) = _errors(out.stderr)
    assert named in line and suggested in line


def test_check_config_passes_a_good_configuration_and_says_what_it_checked(tmp_path):
    out = _cli(
        "check-config", "--sim", "--config", str(REPO / "config" / "sim-recorded-noise.toml")
    )
    assert out.returncode == 0, out.stderr
    assert [ln.split()[1] for ln in out.stdout.splitlines()] == [
        "config:",
        "actuator:",
        "central:",
        "tracker.xbox360:",
        "tracker.kinect_v2:",
    ]


def test_no_myrio_says_use_sim_or_which_file_to_set():
    with pytest.raises(ConfigError, match=r"myrio_host.*found ''.*--sim.*config/testbed\.toml"):
        check(None, backend="myrio", only=("actuator",))
    check(None, backend="sim", only=("actuator",))  # the sim needs no address


def test_every_problem_is_a_config_error_naming_the_setting(tmp_path):
    cases = {
        "--ref-mm: initial set-point 5000": dict(
            central_args=("--ref-mm=5000",), only=("central",)
        ),
        "--central-arg: central does not take": dict(
            central_args=("--no-such",), only=("central",)
        ),
        "--only": dict(only=("centrl",)),
        "--source xbox360=replay:": dict(
            sources={"xbox360": f"replay:{tmp_path}/nope"}, only=("tracker.xbox360",)
        ),
        "expected one of sim": dict(sources={"xbox360": "simm"}, only=("tracker.xbox360",)),
    }
    for what, kw in cases.items():
        with pytest.raises(ConfigError, match=what.replace("+", r"\+")):
            check(None, sim=True, **kw)
    with pytest.raises(ConfigError, match="SENSOR=SPEC"):
        parse_sources(["xbox360"])
    assert set(PROCESSES) == {"actuator", "central", "tracker.xbox360", "tracker.kinect_v2"}


def test_up_checks_the_whole_configuration_before_starting_anything(tmp_path):
    # central's setting is bad; before, the actuator and both trackers were up for ~5 s
    # when central found it
    cfg = tmp_path / "c.toml"
    cfg.write_text('[central]\nfusion = "naiv"\n')
    fifo = tmp_path / "fifo"
    t0 = time.monotonic()
    out = _cli("up", "--sim", "--quiet", "--config", str(cfg), "--fifo-dir", str(fifo))
    assert out.returncode == 78
    assert time.monotonic() - t0 < 30
    (line,) = _errors(out.stderr)
    assert "central.fusion" in line and "'naive'" in line
    assert not fifo.exists()  # not even the pipe directory: nothing was started
    assert "started" not in out.stderr


def _no_camera_libraries(tmp_path: Path) -> dict:
    """An environment in which both camera bindings are installed but their libraries are
    not (importing them fails as a binding without its .so does)."""
    shadow = tmp_path / "shadow"
    shadow.mkdir()
    for mod, lib in (("freenect", "libfreenect.so.0"), ("pylibfreenect2", "libfreenect2.so.0.2")):
        (shadow / f"{mod}.py").write_text(
            f"raise ImportError('{lib}: cannot open shared object file: No such file')\n"
        )
    import os

    return {**os.environ, "PYTHONPATH": f"{shadow}{os.pathsep}{REPO}"}


def test_up_with_no_camera_library_ends_with_78_and_one_message(tmp_path):
    # before: each tracker restarted ~12 times over 40 s, then gave up, and `up` ran on
    # with no camera and no word of it
    fifo = tmp_path / "fifo"
    t0 = time.monotonic()
    out = _cli(
        "up",
        "--backend",
        "sim",
        "--quiet",
        "--fifo-dir",
        str(fifo),
        "--duration",
        "30",
        env=_no_camera_libraries(tmp_path),
    )
    assert out.returncode == 78
    assert time.monotonic() - t0 < 30
    (line,) = _errors(out.stderr)
    assert "tracker.xbox360" in line and "libfreenect-dev" in line
    assert "tracker.kinect_v2" in line and "pylibfreenect2" in line
    assert "--sim" in line
    assert "restarting" not in out.stderr and not fifo.exists()


def test_a_tracker_alone_with_no_camera_library_exits_78(tmp_path):
    # the tracker itself (as a systemd unit starts it): 78, not a failure to restart
    out = _cli(
        "tracker",
        "--sensor",
        "kinect_v2",
        "--source",
        "freenect2",
        "--fifo-dir",
        str(tmp_path / "fifo"),
        env=_no_camera_libraries(tmp_path),
    )
    assert out.returncode == 78 and "pip install pylibfreenect2" in out.stderr


def test_the_myrio_backend_needs_a_usable_key_file(tmp_path):
    """check-config (and so `up` and each unit's ExecStartPre) refuses a myRIO backend whose
    shared key is missing or readable by others, before anything starts."""
    from fusion_svc.actuator.myrio_wire import write_new_key

    key = tmp_path / "myrio.key"
    cfg = tmp_path / "c.toml"

    def with_key(path):
        cfg.write_text(
            f'[actuator]\nbackend = "myrio"\nmyrio_host = "10.0.0.2"\nmyrio_key_file = "{path}"\n'
        )
        return str(cfg)

    with pytest.raises(ConfigError, match=r"actuator\.myrio_key_file: .*cannot open"):
        check(with_key(key), backend="myrio", only=("actuator",))
    write_new_key(key)
    assert (
        "backend myrio 10.0.0.2:5005"
        in check(with_key(key), backend="myrio", only=("actuator",)).lines[-1]
    )
    key.chmod(0o640)
    with pytest.raises(ConfigError, match=r"actuator\.myrio_key_file: .*0640"):
        check(with_key(key), backend="myrio", only=("actuator",))
