"""docs/status.md documents every key the status files hold, and no key that nothing writes.

The keys written are taken from a real run: ``fusion-svc up --sim`` for ~8 s (and a console
beside it, when aiohttp is installed), its status files read every 0.25 s while it runs and
once after; plus the status fields of every fusion method (``diagnostics()``), of which a run
shows only the default's. The keys documented are parsed from the tables of docs/status.md,
one section per process. ~12 s; the tests that need the run are marked ``slow``.
"""

from __future__ import annotations

import importlib.util
import re
import signal
import subprocess
import sys
import time
from typing import Any, Iterator

import pytest

from fusion_svc.config import SENSORS, Config
from fusion_svc.status import PROCESS_NAMES, read_status
from tests.conftest import REPO

DOC = REPO / "docs" / "status.md"
#: what a placeholder of the page stands for (a written key must name one of these)
PLACEHOLDERS = {
    "sensor": SENSORS,
    "process": PROCESS_NAMES,
    "pipe": (*(f"track.{s}" for s in SENSORS), "setpoint", "actuator", "command", "beam"),
}
#: the section of the page (the first word of its `## ` heading) for each status file
SECTIONS = ("supervisor", "central", "actuator", "tracker", "console")
COMMON = "Every"  # "## Every file": the keys of every status file
#: s, the least the set runs (the files of a few seconds of tracking), and the most
RUN_S = 7.0
LIMIT_S = 60.0
HAS_WEB = importlib.util.find_spec("aiohttp") is not None


def _section(process: str) -> str:
    """The page's section for a status file's name (``tracker.xbox360`` → ``tracker``)."""
    return process.split(".", 1)[0]


# --- the page ------------------------------------------------------------------------------
def documented(text: str) -> dict[str, set[str]]:
    """The keys in the first cell of each table row, by section (``## `` heading's first word;
    ``###`` subsections belong to their section)."""
    out: dict[str, set[str]] = {}
    section = None
    for line in text.splitlines():
        if line.startswith("## "):
            section = re.sub(r"[^\w].*", "", line[3:])
            out.setdefault(section, set())
        elif section is not None and line.startswith("| `"):
            first = line.split("|")[1]
            out[section].update(re.findall(r"`([^`]+)`", first))
    return out


def _regex(pattern: str) -> re.Pattern[str]:
    """``children.<process>.pid`` → a regex matching each name the placeholder stands for."""
    parts = re.split(r"<(\w+)>", pattern)
    rx = ""
    for i, part in enumerate(parts):
        if i % 2:
            assert part in PLACEHOLDERS, f"docs/status.md: unknown placeholder <{part}>"
            rx += "(?:" + "|".join(re.escape(v) for v in PLACEHOLDERS[part]) + ")"
        else:
            rx += re.escape(part)
    return re.compile(rx)


def _ancestors(pattern: str) -> list[str]:
    """``a.<x>.b`` → ``a``, ``a.<x>`` (a pattern's own dots separate its levels)."""
    parts = pattern.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


# --- what is written -----------------------------------------------------------------------
def flatten(doc: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, bool]]:
    """``(key, empty)`` of each leaf: nested objects are walked (``a.b``); a value that is not
    a non-empty object (a number, a string, a list, null, ``{}``) is a leaf, ``empty`` when
    it is null or ``{}``."""
    for k, v in doc.items():
        key = prefix + k
        if isinstance(v, dict) and v:
            yield from flatten(v, key + ".")
        else:
            yield key, v is None or v == {}


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
    try:
        p.wait(timeout=15)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> dict[str, set[tuple[str, bool]]]:
    """``(key, empty)`` of every status file of a short simulated run, by section: the set
    runs until central has fused an estimate and for at least :data:`RUN_S`, then stops on
    SIGTERM (the last files of a clean stop are read too)."""
    fifo = tmp_path_factory.mktemp("statusdoc") / "fifo"
    fifo.mkdir(mode=0o700)
    cmd = [sys.executable, "-m", "fusion_svc"]
    up = subprocess.Popen(  # --duration: a bound, should this test die before it stops it
        [*cmd, "up", "--sim", "--quiet", "--fifo-dir", str(fifo), "--duration", str(LIMIT_S)],
        stdin=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    console = None
    out: dict[str, set[tuple[str, bool]]] = {}

    def take() -> bool:
        """Read the files; whether central has fused an estimate."""
        files = read_status(fifo)
        for name, doc in files.items():
            out.setdefault(name, set()).update(flatten(doc))
        return files.get("central", {}).get("fused") is not None

    try:
        t0 = time.monotonic()
        fused = False
        while not (fused and time.monotonic() - t0 >= RUN_S):
            assert up.poll() is None, f"`up --sim` ended early (exit {up.returncode})"
            assert time.monotonic() - t0 < LIMIT_S - 5, "central fused nothing in time"
            if console is None and HAS_WEB and (fifo / "status" / "supervisor.json").exists():
                console = subprocess.Popen(
                    [*cmd, "console", "--fifo-dir", str(fifo), "--listen", "127.0.0.1:0"]
                    + ["--duration", "4"],
                    stdin=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            fused = take() or fused
            time.sleep(0.25)
        up.send_signal(signal.SIGTERM)
        assert up.wait(timeout=20) == 0, f"`up --sim` did not stop cleanly ({up.returncode})"
        if console is not None:
            console.wait(timeout=15)
        take()
    finally:
        _stop(up)
        if console is not None:
            _stop(console)
    by_section: dict[str, set[tuple[str, bool]]] = {}
    for name, keys in out.items():
        by_section.setdefault(_section(name), set()).update(keys)
    return by_section


def _fusion_fields() -> set[tuple[str, bool]]:
    """The status fields of every fusion method (blended, as central builds it by default)."""
    from fusion_svc.central.fusion import METHODS, make_fuser

    c = Config()
    keys: set[tuple[str, bool]] = set()
    for m in METHODS:
        fuser = make_fuser(m, sigma_a2=c.tracker.sigma_a2, blend_s=c.central.fusion_blend_s)
        keys |= set(flatten(fuser.diagnostics()))
    return keys


@pytest.fixture(scope="module")
def page() -> dict[str, set[str]]:
    doc = documented(DOC.read_text())
    assert COMMON in doc and set(SECTIONS) <= set(doc), f"sections of {DOC}: {sorted(doc)}"
    return doc


def _undocumented(keys: set[tuple[str, bool]], patterns: set[str]) -> list[str]:
    """The written keys no pattern documents. A null or ``{}`` value is documented also by a
    pattern below it (``cross_cov: null`` by ``cross_cov.gains_skipped``)."""
    exact = [_regex(p) for p in patterns]
    above = [_regex(a) for p in patterns for a in _ancestors(p)]
    return sorted(
        {
            k
            for k, empty in keys
            if not any(r.fullmatch(k) for r in exact)
            and not (empty and any(r.fullmatch(k) for r in above))
        }
    )


def _unwritten(keys: set[tuple[str, bool]], patterns: set[str]) -> list[str]:
    """The documented patterns no written key matches. A per-name map (``late_frames.<sensor>``)
    written as ``{}`` counts as written: its entries come with the data."""
    out = []
    for p in patterns:
        if any(_regex(p).fullmatch(k) for k, _ in keys):
            continue
        parent, _, last = p.rpartition(".")
        if parent and re.fullmatch(r"<\w+>", last):
            if any(empty and _regex(parent).fullmatch(k) for k, empty in keys):
                continue
        out.append(p)
    return sorted(out)


def test_the_page_parses_into_keys_per_process(page):
    assert {"name", "pid", "started_wall", "t_mono", "wall", "state"} <= page[COMMON]
    assert {"latency_ms.p50", "latency_ms.p99"} <= page["actuator"]  # two keys in one cell
    assert "frames.<sensor>" in page["central"]
    assert _undocumented({("frames.xbox360", False)}, page["central"]) == []
    assert _undocumented({("frames.camera3", False)}, page["central"]) == ["frames.camera3"]
    assert _undocumented({("cross_cov", True)}, page["central"]) == []
    assert _undocumented({("fused.x", True)}, {"fused"}) == ["fused.x"]


@pytest.mark.slow  # starts the whole set
def test_every_process_of_the_set_wrote_a_status_file(written):
    expected = {"supervisor", "central", "actuator", "tracker"}
    if HAS_WEB:
        expected.add("console")
    assert expected <= set(written), f"status files seen: {sorted(written)}"
    assert set(written) <= set(SECTIONS), f"a status file without a section: {sorted(written)}"


@pytest.mark.slow  # starts the whole set
@pytest.mark.parametrize("section", SECTIONS)
def test_every_key_written_is_documented(written, page, section):
    if section not in written:
        pytest.skip(f"no {section} status file in this run (aiohttp not installed?)")
    keys = written[section] | (_fusion_fields() if section == "central" else set())
    missing = _undocumented(keys, page[section] | page[COMMON])
    assert not missing, f"{section} writes keys docs/status.md does not document: {missing}"


@pytest.mark.slow  # starts the whole set
@pytest.mark.parametrize("section", SECTIONS)
def test_every_key_documented_is_written(written, page, section):
    if section not in written:
        pytest.skip(f"no {section} status file in this run (aiohttp not installed?)")
    keys = written[section] | (_fusion_fields() if section == "central" else set())
    stale = _unwritten(keys, page[section] | page[COMMON])
    assert not stale, f"docs/status.md documents {section} keys nothing wrote: {stale}"


def test_the_fusion_fields_of_every_method_are_documented(page):
    missing = _undocumented(_fusion_fields(), page["central"])
    assert not missing, f"a fusion method's diagnostics() not in docs/status.md: {missing}"


def test_status_help_names_the_page():
    import argparse

    from fusion_svc.status_cmd import add_arguments

    p = argparse.ArgumentParser()
    add_arguments(p)
    assert "docs/status.md" in p.format_help() and DOC.is_file()
