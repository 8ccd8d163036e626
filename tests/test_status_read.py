"""Status files are read as carefully as they are written: what they say drives displays,
``fusion-svc status`` and the supervisor's hang detection."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fusion_svc import status as status_mod
from fusion_svc.status import StatusWriter, read_status

NOBODY = 65534


@pytest.fixture(autouse=True)
def _fresh_warnings(monkeypatch):
    monkeypatch.setattr(status_mod, "_read_warned", set())


def _set(fifo_dir: Path) -> Path:
    StatusWriter(fifo_dir, "central").update(1.0, force=True, state="track")
    return fifo_dir / "status"


def test_the_files_of_a_good_directory_are_read(fifo_dir):
    d = _set(fifo_dir)
    (d / "central.json.tmp").write_text("{}")  # a write in progress: not a status file
    (d / ".hidden.json").write_text("{}")
    assert set(read_status(fifo_dir)) == {"central"}
    assert read_status(fifo_dir)["central"]["state"] == "track"


def test_a_symlinked_status_directory_is_not_read(fifo_dir, tmp_path, caplog):
    planted = tmp_path / "planted"
    planted.mkdir()
    (planted / "central.json").write_text(json.dumps({"state": "track", "pid": 1}))
    os.symlink(planted, fifo_dir / "status")
    with caplog.at_level(logging.WARNING):
        assert read_status(fifo_dir) == {}
        assert read_status(fifo_dir) == {}
    said = [r.getMessage() for r in caplog.records if "status directory" in r.getMessage()]
    assert len(said) == 1 and "is a symlink" in said[0]  # once, naming the rule


def test_a_world_writable_status_directory_is_not_read(fifo_dir, caplog):
    d = _set(fifo_dir)
    os.chmod(d, 0o777)
    with caplog.at_level(logging.WARNING):
        assert read_status(fifo_dir) == {}
    assert "writable by others (mode 0777)" in caplog.text
    os.chmod(d, 0o700)
    assert set(read_status(fifo_dir)) == {"central"}


def test_symlinked_odd_or_oversized_files_are_skipped(fifo_dir, tmp_path, monkeypatch):
    d = _set(fifo_dir)
    fake = tmp_path / "fake.json"
    fake.write_text(json.dumps({"state": "track"}))
    os.symlink(fake, d / "actuator.json")
    (d / "tracker.xbox360.json").write_text("[1, 2]")  # JSON, not a status document
    (d / "tracker.kinect_v2.json").write_text("{not json")
    os.mkfifo(d / "console.json")  # not a regular file (and never blocks the reader)
    cap = (d / "central.json").stat().st_size
    monkeypatch.setattr(status_mod, "MAX_STATUS_BYTES", cap)
    (d / "supervisor.json").write_text(json.dumps({"pad": "x" * cap}))
    assert set(read_status(fifo_dir)) == {"central"}


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to give a file to another user")
def test_a_file_of_another_owner_is_skipped(fifo_dir):
    d = _set(fifo_dir)
    planted = d / "actuator.json"
    planted.write_text(json.dumps({"state": "track", "pid": 1}))
    os.chown(planted, NOBODY, NOBODY)
    assert set(read_status(fifo_dir)) == {"central"}


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run as another user (setpriv)")
def test_as_an_unprivileged_user_a_status_directory_of_another_owner_still_reads(tmp_path):
    """An operator reads the service user's status (a reader is not the writer): the owner
    rule is the files' against their directory's, not the reader's."""
    fifo = tmp_path / "fifo"
    fifo.mkdir(mode=0o755)
    StatusWriter(fifo, "central").update(1.0, force=True, state="track")
    os.chmod(fifo / "status", 0o755)
    os.chmod(fifo / "status" / "central.json", 0o644)
    for p in [tmp_path, *tmp_path.parents]:  # let nobody traverse to it
        if p != Path("/"):
            os.chmod(p, os.stat(p).st_mode | 0o001)
    code = (
        "import sys; from fusion_svc.status import read_status; "
        "print(sorted(read_status(sys.argv[1])))"
    )
    r = subprocess.run(
        [
            "setpriv",
            f"--reuid={NOBODY}",
            f"--regid={NOBODY}",
            "--clear-groups",
            sys.executable,
            "-c",
            code,
            str(fifo),
        ],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
        timeout=60,
    )
    if r.returncode != 0 and "Permission denied" in r.stderr:
        pytest.skip(f"nobody cannot reach the checkout here: {r.stderr.strip()[-200:]}")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "['central']"
