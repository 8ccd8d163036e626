"""``fusion-svc report RECORDING --out DIR``: ``report.json`` and ``report.png`` from any
recording: the demo's, one made with ``fusion-svc record`` on a running set, or one from the
real testbed (no simulated truth: the accuracy keys are null and the picture has no truth).

``demo`` writes its report through :func:`write_report` too, so ``fusion-svc report
DIR/run.msgpack`` gives the demo's figures again (the demo adds only ``exit_code``). The keys
and their units: ``docs/report.md``; the definitions: :mod:`fusion_svc.report`.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .recording import read_recording
from .report import build_report, series_from_records
from .report_plot import plot_report

__all__ = ["write_report", "add_arguments", "run"]

log = logging.getLogger(__name__)


def write_report(
    recording: str | Path, out: str | Path, *, title: str | None = None, **extra: Any
) -> dict[str, Any]:
    """Read ``recording`` (up to its last whole record), write ``out/report.json`` (the
    figures, then ``extra``) and ``out/report.png``; returns the report."""
    recording = Path(recording)
    records, dec = read_recording(recording)
    if not records:
        raise ConfigError(f"report: {recording} holds no whole record")
    if dec.pending:
        log.warning(
            "report: %s ends in %d byte(s) of an incomplete record (a truncated recording): "
            "reported up to its last whole record",
            recording,
            dec.pending,
        )
    if dec.garbage_bytes or dec.rejected:
        log.warning(
            "report: %s: skipped %d garbage byte(s), %d non-map object(s)",
            recording,
            dec.garbage_bytes,
            dec.rejected,
        )
    report = build_report(records) | extra
    for pipe, n in report["skipped"].items():
        log.warning("report: skipped %d %s record(s) with a missing or ill-typed key", n, pipe)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    truth = "simulated testbed" if report["truth"] else "no truth recorded"
    plot_report(
        series_from_records(records),
        str(out / "report.png"),
        title=title or f"{recording.name} ({report['duration_s']:.0f} s, {truth})",
    )
    return report


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = "report.json: every key with its unit in docs/report.md (in the repository)"
    p.add_argument("file", metavar="RECORDING", help="recording (run.msgpack)")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for report.json/.png")
    p.add_argument("--title", default=None, help="title of the picture")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def run(args: argparse.Namespace) -> int:
    report = write_report(args.file, args.out, title=args.title)
    print(json.dumps(report, indent=2))
    log.info("report: wrote %s, %s", Path(args.out) / "report.json", Path(args.out) / "report.png")
    return 0
