"""Console fixtures: a console process on an ephemeral loopback port, its URL and token."""

from __future__ import annotations

import json
import time
from pathlib import Path


def wait_console(fifo_dir: Path, proc, timeout: float = 20.0) -> tuple[str, str]:
    """The console's URL (from its status file) and token, once it serves."""
    deadline = time.monotonic() + timeout
    st = fifo_dir / "status" / "console.json"
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the console exited with {proc.returncode}"
        try:
            doc = json.loads(st.read_text())
            if doc.get("state") == "running":
                return doc["url"], (fifo_dir / "console.token").read_text().strip()
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.1)
    raise AssertionError(f"the console wrote no {st} within {timeout} s")
