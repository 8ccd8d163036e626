"""Measure the console's cost (not a test; writes JSON): ``python tests/console/measure_console.py
--json OUT [--phase-s 20]``.

One simulated set (``fusion-svc up --sim``) runs throughout; after a warm-up, four phases of
``--phase-s`` seconds each, back to back so the box's load drifts as little as possible:

1. ``no_console``: the set alone;
2. ``console_idle``: the console running, no page open (its taps must stay closed);
3. ``console_page``: one headless chromium page open (the console's CPU, the update rate);
4. ``no_console_again``: the console stopped.

Per phase: each process's CPU % of one core (psutil ``cpu_times`` over the phase), the
trackers' median capture → sent time (their status files' ``ms``), central's tick overruns;
for ``console_page`` also the page's own update rate and the console's update count. Figures
from a shared, loaded machine are provisional: compare the phases, not runs on other days.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

LOOP = ("tracker.xbox360", "tracker.kinect_v2", "central", "actuator")


def _status(fifo: Path, name: str) -> dict:
    try:
        return json.loads((fifo / "status" / f"{name}.json").read_text())
    except (OSError, ValueError):
        return {}


def _phase(fifo: Path, seconds: float, extra: dict[str, int]) -> dict:
    pids = {n: _status(fifo, n).get("pid") for n in LOOP} | extra
    procs, c0 = {}, {}
    for n, pid in pids.items():
        try:
            procs[n] = psutil.Process(pid)
            c0[n] = sum(procs[n].cpu_times()[:2])
        except (psutil.Error, TypeError, ValueError):
            procs.pop(n, None)
    t0 = time.monotonic()
    ov0 = _status(fifo, "central").get("tick_overruns", 0)
    ms: dict[str, list[float]] = {"tracker.xbox360": [], "tracker.kinect_v2": []}
    seen: dict[str, float] = {}
    while time.monotonic() - t0 < seconds:
        time.sleep(1.0)
        for n in ms:
            st = _status(fifo, n)
            total = (st.get("ms") or {}).get("total")
            if st.get("t_mono") != seen.get(n) and isinstance(total, (int, float)):
                seen[n] = st["t_mono"]
                ms[n].append(total)
    dt = time.monotonic() - t0
    cpu: dict[str, float | None] = {}
    for n, p in procs.items():
        try:
            cpu[n] = round(100 * (sum(p.cpu_times()[:2]) - c0[n]) / dt, 2)
        except psutil.Error:  # it died (or was restarted) during the phase
            cpu[n] = None
    return {
        "seconds": round(dt, 1),
        "cpu_percent": cpu,
        "loop_cpu_percent": round(sum(cpu[n] or 0.0 for n in LOOP if n in cpu), 2),
        "complete": all(cpu.get(n) is not None for n in LOOP),
        "restarts": _status(fifo, "supervisor").get("restarts"),
        "tracker_total_ms_median": {
            n: round(sorted(v)[len(v) // 2], 2) if v else None for n, v in ms.items()
        },
        "central_tick_overruns": _status(fifo, "central").get("tick_overruns", 0) - ov0,
        "load_average_1m": round(os.getloadavg()[0], 2),
    }


def _browser(url: str):
    from selenium import webdriver

    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(a)
    d = webdriver.Chrome(options=opts, service=webdriver.ChromeService("/usr/bin/chromedriver"))
    d.get(url)
    return d


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True)
    ap.add_argument("--phase-s", type=float, default=20.0)
    ap.add_argument("--warmup-s", type=float, default=20.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="console-measure-"))
    fifo = tmp / "fifo"
    total = args.warmup_s + 4 * args.phase_s + 30
    py = [sys.executable, "-m", "fusion_svc"]
    up = subprocess.Popen(
        [*py, "up", "--sim", "--quiet", "--fifo-dir", str(fifo), "--duration", str(total)]
        + ["--log-dir", str(tmp / "logs")],
        stdin=subprocess.DEVNULL,
    )
    console = None
    out: dict = {"phase_s": args.phase_s, "machine": f"{os.cpu_count()} cores (shared)"}
    try:
        time.sleep(args.warmup_s)
        out["no_console"] = _phase(fifo, args.phase_s, {})
        console = subprocess.Popen(
            [*py, "console", "--fifo-dir", str(fifo), "--listen", "127.0.0.1:0"],
            stdin=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 20
        while not _status(fifo, "console").get("url") and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)
        extra = {"console": console.pid}
        out["console_idle"] = _phase(fifo, args.phase_s, extra)
        out["console_idle"]["taps_open"] = _status(fifo, "console").get("watching")
        driver = _browser(_status(fifo, "console")["url"])
        try:
            time.sleep(3.0)
            u0, t0 = _status(fifo, "console").get("updates", 0), time.monotonic()
            out["console_page"] = _phase(fifo, args.phase_s, extra)
            u1, t1 = _status(fifo, "console").get("updates", 0), time.monotonic()
            out["console_page"]["server_updates_per_s"] = round((u1 - u0) / (t1 - t0), 2)
            out["console_page"]["page_updates_per_s"] = round(
                driver.execute_script("return window.fsvc.rateHz"), 2
            )
        finally:
            driver.quit()
        console.send_signal(signal.SIGTERM)
        console.wait(timeout=10)
        console = None
        time.sleep(2.0)
        out["no_console_again"] = _phase(fifo, args.phase_s, {})
    finally:
        if console is not None:
            console.kill()
            console.wait()
        up.send_signal(signal.SIGTERM)
        up.wait(timeout=30)
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
