import subprocess
import sys

import pytest

from fusion_svc.cli import COMMANDS, main


@pytest.mark.parametrize("cmd", sorted(COMMANDS), ids=sorted(COMMANDS))
def test_every_command_has_help(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        main([cmd, "--help"])
    assert e.value.code == 0
    assert "usage: fusion-svc " + cmd in capsys.readouterr().out


def test_bad_config_exits_78_naming_the_key(tmp_path):
    bad = tmp_path / "c.toml"
    bad.write_text("[actuator]\nwatchdog = 1\n")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "fusion_svc",
            "actuator",
            "--config",
            str(bad),
            "--fifo-dir",
            str(tmp_path / "f"),
            "--duration",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 78
    assert "unknown key 'actuator.watchdog'" in out.stderr


def test_unsafe_fifo_dir_exits_78(tmp_path):
    d = tmp_path / "f"
    d.mkdir(mode=0o777)
    d.chmod(0o777)
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "actuator", "--fifo-dir", str(d), "--duration", "1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 78 and "writable by others" in out.stderr


def test_status_json_shape(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "status", "--json", "--fifo-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    import json

    doc = json.loads(out.stdout)
    assert set(doc["processes"]) == {"tracker.xbox360", "tracker.kinect_v2", "central", "actuator"}
    assert doc["processes"]["central"] == {
        "pid": None,
        "state": "absent",
        "cpu_percent": None,
        "rss_mb": None,
        "uptime_s": None,
        "restarts": 0,
    }
