"""The status directory is checked, made or found: a real directory, ours, not writable by
others nor (unless it is ``pipes.group``'s) by its group. Bad at start-up: PipeError (exit 78);
bad later: a counted write failure, never written through."""

from __future__ import annotations

import grp
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from fusion_svc.errors import EXIT_CONFIG, PipeError
from fusion_svc.status import StatusWriter, read_status

REPO = Path(__file__).resolve().parents[1]
NOBODY = 65534


def _status(fifo: Path, mode: int = 0o700) -> Path:
    d = fifo / "status"
    d.mkdir()
    os.chmod(d, mode)
    return d


def test_a_made_status_directory_is_private_and_used(fifo_dir):
    w = StatusWriter(fifo_dir, "central")
    assert (os.stat(w.dir).st_mode & 0o777) == 0o700
    assert w.update(1.0, state="x") and read_status(fifo_dir)["central"]["state"] == "x"


def test_a_symlinked_status_directory_is_refused_and_its_target_not_written(fifo_dir, tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(mode=0o700)  # a good directory, ours: only the link is wrong
    os.symlink(elsewhere, fifo_dir / "status")
    with pytest.raises(PipeError, match=r"status directory .*status: is a symlink"):
        StatusWriter(fifo_dir, "central")
    assert list(elsewhere.iterdir()) == []


@pytest.mark.parametrize("mode", [0o777, 0o703, 0o1777], ids=["0777", "0703", "sticky-1777"])
def test_a_world_writable_status_directory_is_refused(fifo_dir, mode):
    _status(fifo_dir, mode)
    with pytest.raises(PipeError, match=rf"writable by others \(mode {mode:04o}\)"):
        StatusWriter(fifo_dir, "central")
    assert list((fifo_dir / "status").iterdir()) == []


def test_a_group_writable_status_directory_needs_the_configured_group(fifo_dir):
    d = _status(fifo_dir, 0o770)
    gid = os.stat(d).st_gid
    with pytest.raises(PipeError, match=r"writable by its group .*pipes.group is not set"):
        StatusWriter(fifo_dir, "central")
    # with pipes.group the directory's own group, its members may write there: accepted
    w = StatusWriter(fifo_dir, "central", group=grp.getgrgid(gid).gr_name)
    assert w.update(1.0, state="x")


def test_a_status_directory_that_is_a_file_is_refused(fifo_dir):
    (fifo_dir / "status").write_text("")
    with pytest.raises(PipeError, match="expected a directory"):
        StatusWriter(fifo_dir, "central")


def test_a_status_directory_of_another_owner_is_refused(fifo_dir):
    if os.geteuid() != 0:
        pytest.skip("needs root to chown a directory to another user")
    d = _status(fifo_dir)
    os.chown(d, 12345, -1)
    with pytest.raises(PipeError, match="owned by uid 12345, expected uid 0"):
        StatusWriter(fifo_dir, "central")


@pytest.fixture
def nobody_dir():
    """A directory that the unprivileged user ``nobody`` owns and can reach (tmp_path's
    parents are root's 0700), removed afterwards."""
    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        pytest.skip("needs root and setpriv to run a process as the unprivileged user nobody")
    top = Path(tempfile.mkdtemp(prefix="fusion-status-"))
    try:
        os.chmod(top, 0o711)
        fifo = top / "fifo"
        fifo.mkdir(mode=0o700)
        os.chown(fifo, NOBODY, NOBODY)
        yield fifo
    finally:
        shutil.rmtree(top)


def _as_nobody(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    cmd = ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups", *args]
    env = os.environ | {"PYTHONPATH": str(REPO), "HOME": "/nonexistent"}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def test_a_process_run_as_an_ordinary_user_exits_on_a_foreign_status_directory(nobody_dir):
    """The actuator, run as nobody on a pipe directory of its own whose status directory is
    root's (0755: readable, not writable by nobody, so the permission bits alone would not
    stop the check from being skipped), exits 78 with the reason and writes nothing there."""
    d = _status(nobody_dir, 0o755)
    probe = _as_nobody(sys.executable, "-c", "import os; print(os.geteuid())")
    if probe.returncode != 0:  # e.g. a checkout under root's 0700 home (.ci/run opens it)
        pytest.skip(f"nobody cannot run {sys.executable}: {probe.stderr.strip()[-300:]}")
    assert probe.stdout.strip() == str(NOBODY), probe.stderr
    r = _as_nobody(
        sys.executable, "-m", "fusion_svc", "actuator", "--backend", "sim",
        "--fifo-dir", str(nobody_dir), "--duration", "2",
    )  # fmt: skip
    assert r.returncode == EXIT_CONFIG, (r.returncode, r.stderr[-2000:])
    assert f"status directory {d}: owned by uid 0, expected uid {NOBODY}" in r.stderr
    assert list(d.iterdir()) == []


def test_a_status_directory_swapped_for_a_symlink_later_is_not_written_through(fifo_dir, tmp_path):
    w = StatusWriter(fifo_dir, "central")
    assert w.update(1.0, state="a")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(mode=0o700)
    os.rename(fifo_dir / "status", tmp_path / "old-status")
    os.symlink(elsewhere, fifo_dir / "status")
    assert w.update(2.0, state="b") is False and w.update(3.0, state="c") is False
    assert w.errors == 2 and list(elsewhere.iterdir()) == []
    # a good directory put back is checked and used again
    os.unlink(fifo_dir / "status")
    os.mkdir(fifo_dir / "status", 0o700)
    assert w.update(4.0, state="d") and read_status(fifo_dir)["central"]["state"] == "d"


def test_a_status_directory_made_writable_later_is_a_counted_failure(fifo_dir):
    w = StatusWriter(fifo_dir, "central")
    os.chmod(w.dir, 0o777)
    assert w.update(1.0, state="x") is False and w.errors == 1
    assert not w.path.exists()
    os.chmod(w.dir, 0o700)
    assert w.update(2.0, state="y") and w.errors == 1


def test_the_processes_pass_pipes_group_to_their_status_directory(fifo_dir, tmp_path):
    """With ``pipes.group`` set, a process accepts a status directory writable by that group
    (the set's shared directory); fails (exit 78) when a loop does not pass the group."""
    d = _status(fifo_dir, 0o770)
    name = grp.getgrgid(os.stat(d).st_gid).gr_name
    cfg = tmp_path / "group.toml"
    cfg.write_text(f'[pipes]\ngroup = "{name}"\n')
    r = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "actuator", "--backend", "sim"]
        + ["--fifo-dir", str(fifo_dir), "--duration", "1", "--config", str(cfg)],
        capture_output=True,
        text=True,
        timeout=60,
        env=os.environ | {"PYTHONPATH": str(REPO)},
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert read_status(fifo_dir)["actuator"]["state"] == "stopped"
