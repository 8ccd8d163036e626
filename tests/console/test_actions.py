"""Operator actions are the CLI's commands, with the CLI's own input checks."""

from __future__ import annotations

import asyncio
import sys

import pytest

from fusion_svc.console.actions import ACTIONS, argv_for, run_action
from fusion_svc.errors import ConfigError

PRE = (sys.executable, "-m", "fusion_svc")


@pytest.mark.parametrize(
    ("action", "body", "args"),
    [
        ("setpoint", {"mm": 695}, ("setpoint", "695")),
        ("setpoint", {"by": 2}, ("setpoint", "--by", "+2")),
        ("setpoint", {"by": "-1.5"}, ("setpoint", "--by", "-1.5")),
        ("hold", {}, ("estop",)),
        ("estop", {}, ("estop",)),
        ("vent", {}, ("estop", "--vent")),
        ("clear", {}, ("estop", "--clear")),
    ],
    ids=["absolute", "relative", "relative-text", "hold", "estop", "vent", "clear"],
)
def test_argv(action, body, args):
    got = argv_for(action, body, fifo_dir="/run/x", config="/etc/c.toml")
    assert got == (*PRE, *args, "--fifo-dir", "/run/x", "--config", "/etc/c.toml")


def test_confirmation_where_the_patient_moves():
    assert {a for a, (_, confirm) in ACTIONS.items() if confirm} == {"setpoint", "vent", "clear"}


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ({}, "neither"),
        ({"mm": 700, "by": 1}, "both"),
        ({"by": "x"}, "expected a number"),
        ({"mm": "nan"}, "finite"),
        ({"mm": -3}, r"\(0, 10000\]"),
    ],
    ids=["neither", "both", "text", "nan", "negative"],
)
def test_setpoint_input_refused(body, match):
    with pytest.raises(ConfigError, match=match):
        argv_for("setpoint", body, fifo_dir="f", config=None)


def test_unknown_action():
    with pytest.raises(ConfigError, match="expected one of"):
        argv_for("inflate", {}, fifo_dir="f", config=None)


def test_run_action_reports_the_command(tmp_path):
    argv = argv_for("setpoint", {"by": 1}, fifo_dir=str(tmp_path), config=None)
    r = asyncio.run(run_action("setpoint", argv))
    assert r.rc == 1 and not r.ok and "no such pipe" in r.stderr
    d = r.as_dict()
    assert d["command"] == f"fusion-svc setpoint --by +1 --fifo-dir {tmp_path}"
    r = asyncio.run(run_action("x", ("/nonexistent/bin",)))
    assert r.rc == -1 and "could not start" in r.stderr
