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


def _units() -> dict[str, str]:
    return {
        u: (UNITS / u).read_text()
        for u in (
            "fusion-svc-actuator.service",
            "fusion-svc-central.service",
            "fusion-svc-tracker@.service",
        )
    }


def _settings(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for ln in text.splitlines():
        if ln and not ln.startswith(("#", "[")) and "=" in ln:
            k, _, v = ln.partition("=")
            out.setdefault(k, []).append(v)
    return out


@pytest.mark.parametrize("unit", sorted(_units()), ids=sorted(_units()))
def test_units_keep_the_supervisors_policy(unit):
    """The crash loop, the start-up timeout and the hang timeout are the supervisor's, so a
    set behaves the same under systemd as under `fusion-svc up`."""
    import inspect

    from fusion_svc.supervisor import Supervisor

    d = {k: v.default for k, v in inspect.signature(Supervisor).parameters.items()}
    s = _settings(_units()[unit])
    assert s["StartLimitBurst"] == [str(d["max_crashes"])]
    assert s["StartLimitIntervalSec"] == [f"{d['crash_window_s']:g}"]
    assert s["WatchdogSec"] == [f"{d['hang_s']:g}"]
    assert float(s["TimeoutStartSec"][0]) >= d["start_timeout_s"]
    assert s["Type"] == ["notify"] and s["NotifyAccess"] == ["main"]
    name = {"fusion-svc-actuator.service": "actuator", "fusion-svc-central.service": "central"}
    only = name.get(unit, "tracker.%i")
    (pre,) = s["ExecStartPre"]
    assert pre.startswith("/usr/local/bin/fusion-svc check-config --only " + only + " ")
    assert "--config /etc/fusion-svc/config.toml" in pre


@pytest.mark.parametrize("unit", sorted(_units()), ids=sorted(_units()))
def test_units_are_hardened(unit):
    s = _settings(_units()[unit])
    for k in ("NoNewPrivileges", "ProtectHome", "PrivateTmp", "ProtectKernelTunables"):
        assert s[k] == ["yes"], k
    assert s["ProtectSystem"] == ["strict"] and s["ReadWritePaths"] == ["/run/fusion-svc"]
    assert "AF_UNIX" in s["RestrictAddressFamilies"][0]  # the notify socket
    assert s["CapabilityBoundingSet"] == [""]
    if unit != "fusion-svc-tracker@.service":  # the trackers run at the default priority
        assert int(s["Nice"][0]) < 0


def test_security_exposure_is_low(tmp_path):
    """`systemd-analyze security` scores each unit (0 safe … 10 unsafe): 9.2 each before the
    hardening; the scores now are in docs/safety.md."""
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed")
    for u, text in _units().items():
        name = u.replace("@.", "@xbox360.")
        (tmp_path / name).write_text(text)
        out = subprocess.run(
            ["systemd-analyze", "security", "--offline=true", "--no-pager", f"./{name}"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=60,
        )
        if "Unknown command verb" in out.stderr or "unrecognized option" in out.stderr:
            pytest.skip("this systemd-analyze has no offline security check (systemd < 250)")
        last = [ln for ln in out.stdout.splitlines() if "Overall exposure level" in ln]
        assert last, out.stdout + out.stderr
        score = float(last[-1].split(":")[1].split()[0])
        assert score <= 2.0, (u, last[-1])
