"""The console's systemd unit verifies and keeps the restart and loopback contract."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNITS = Path(__file__).resolve().parents[2] / "systemd"
UNIT = "fusion-svc-console.service"


def test_console_unit_contract():
    text = (UNITS / UNIT).read_text()
    assert "Restart=on-failure" in text and "RestartPreventExitStatus=78" in text
    assert "--fifo-dir /run/fusion-svc" in text
    assert "FUSION_SVC_CONSOLE_LISTEN=127.0.0.1:8800" in text  # loopback by default
    assert "WantedBy=fusion-svc.target" in text


def test_console_unit_verifies(tmp_path):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed")
    exe = Path(sys.executable).with_name("fusion-svc")
    if not exe.exists():
        pytest.skip(f"console script not installed next to {sys.executable}")
    for name in (UNIT, "fusion-svc.target"):
        text = (UNITS / name).read_text().replace("/usr/local/bin/fusion-svc", str(exe))
        (tmp_path / name).write_text(text)
    out = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", f"./{UNIT}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    problems = [ln for ln in (out.stdout + out.stderr).splitlines() if "fusion-svc" in ln]
    assert out.returncode == 0 and not problems, problems
