"""The unit files pass `systemd-analyze verify` and keep the restart contract."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNITS = Path(__file__).resolve().parents[1] / "systemd"


def test_units_verify(tmp_path):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed")
    exe = Path(sys.executable).with_name("fusion-svc")
    if not exe.exists():
        pytest.skip(f"console script not installed next to {sys.executable}")
    for f in list(UNITS.glob("*.service")) + list(UNITS.glob("*.target")):
        (tmp_path / f.name).write_text(f.read_text().replace("/usr/local/bin/fusion-svc", str(exe)))
    shutil.copy(
        tmp_path / "fusion-svc-tracker@.service", tmp_path / "fusion-svc-tracker@xbox360.service"
    )
    names = [
        "fusion-svc-actuator.service",
        "fusion-svc-central.service",
        "fusion-svc-tracker@xbox360.service",
        "fusion-svc.target",
    ]
    out = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", *[f"./{n}" for n in names]],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    problems = [ln for ln in (out.stdout + out.stderr).splitlines() if "fusion-svc" in ln]
    assert out.returncode == 0 and not problems, problems


@pytest.mark.parametrize(
    "unit",
    ["fusion-svc-actuator.service", "fusion-svc-central.service", "fusion-svc-tracker@.service"],
)
def test_systemd_owns_restarts_and_honours_bad_config(unit):
    text = (UNITS / unit).read_text()
    assert "Restart=on-failure" in text and "RestartPreventExitStatus=78" in text
    assert "--fifo-dir /run/fusion-svc" in text and "fusion-svc up" not in text.split("#")[0]
