"""The configuration's modules: ``fusion_svc.config`` is the one import, and it stays light.

``fusion_svc.config`` re-exports what lives in its siblings (``config_base``,
``config_tracker``, ``config_central``, ``config_load``); every process imports it first, the
trackers before their heavy modules, so importing it must load the standard library only.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import fusion_svc.config as config
from fusion_svc import config_base, config_central, config_load, config_tracker

REPO = Path(__file__).resolve().parents[1]

#: the public names of ``fusion_svc.config`` (before the split, all defined in it)
PUBLIC = {
    "SENSORS",
    "SensorConfig",
    "TrackerConfig",
    "CentralConfig",
    "ActuatorConfig",
    "SimConfig",
    "PipesConfig",
    "SupervisorConfig",
    "Config",
    "load_config",
    "config_from_dict",
    "unknown_key_message",
}


def test_config_exports_the_same_public_names() -> None:
    assert set(config.__all__) == PUBLIC
    namespace: dict[str, object] = {}
    exec("from fusion_svc.config import *", namespace)  # the star import itself
    assert PUBLIC <= set(namespace)


@pytest.mark.parametrize(
    "home",
    [config_base, config_tracker, config_central, config_load],
    ids=["config_base", "config_tracker", "config_central", "config_load"],
)
def test_a_re_export_is_its_home_module_s_object(home) -> None:
    for name in set(home.__all__) & PUBLIC:
        assert getattr(config, name) is getattr(home, name), name


def test_importing_config_loads_the_standard_library_only() -> None:
    code = (
        "import sys\n"
        "before = set(sys.modules)\n"
        "import fusion_svc.config\n"
        "print('\\n'.join(sorted(set(sys.modules) - before)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
        cwd=REPO,  # `-c` puts the working directory first on sys.path
    ).stdout.split()
    ours = {m for m in out if m.partition(".")[0] == "fusion_svc"}
    assert {"fusion_svc.config", "fusion_svc.config_central", "fusion_svc.config_load"} <= ours
    others = sorted(m for m in out if m.partition(".")[0] not in sys.stdlib_module_names)
    assert [m for m in others if m not in ours] == []
