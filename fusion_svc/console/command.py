"""``fusion-svc console``: the operator console's process (options, token, serve, stop).

::

    fusion-svc console --fifo-dir fifo                 # http://127.0.0.1:8800/
    fusion-svc console --listen 0.0.0.0:8800 --token-file /etc/fusion-svc/console.token

It writes ``status/console.json`` (its URL and port, pages open, updates sent) once a second,
like every process of the set, and generates the action token into
``<fifo-dir>/console.token`` (``0600``) unless ``--token-file`` names one; a generated token is
removed at a clean stop. Bad options, an unsafe token file or an address that cannot be bound
exit 78 (not restarted). SIGTERM / SIGINT / SIGHUP stop it.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import signal
import time
from pathlib import Path
from typing import Any

from ..cliargs import add_common
from ..config import load_config
from ..errors import ConfigError
from ..pipes import ensure_dir
from ..status import StatusWriter
from . import access as acc
from .server import Console, need_web

__all__ = ["add_arguments", "run"]

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument(
        "--listen",
        default="127.0.0.1:8800",
        metavar="HOST:PORT",
        help="address to serve on (default 127.0.0.1:8800, loopback; port 0: any free port). "
        "Off loopback the token is needed for viewing too",
    )
    p.add_argument(
        "--token-file",
        default=None,
        metavar="FILE",
        help="read the action token from FILE (0600, this user's) instead of generating one "
        "into <fifo-dir>/console.token at start",
    )
    p.add_argument("--rate", type=float, default=20.0, metavar="HZ", help="updates/s (20)")
    p.add_argument("--history", type=float, default=60.0, metavar="S", help="s kept (60)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S s")


def run(args: argparse.Namespace) -> int:
    web = need_web()
    _need_metrics()
    host, port = acc.parse_listen(args.listen)
    if not (math.isfinite(args.rate) and 1.0 <= args.rate <= 60.0):
        raise ConfigError(f"--rate: expected 1..60 updates/s, found {args.rate!r}")
    if not (math.isfinite(args.history) and 5.0 <= args.history <= 3600.0):
        raise ConfigError(f"--history: expected 5..3600 s, found {args.history!r}")
    cfg = load_config(args.config)
    group = cfg.pipes.group or None
    fifo = ensure_dir(args.fifo_dir, group=group)
    generated = args.token_file is None
    token_path = fifo / acc.TOKEN_FILE if generated else Path(args.token_file)
    token = acc.create_token(token_path) if generated else acc.read_token(token_path)
    console = Console(
        fifo_dir=str(fifo),
        config=args.config,
        access=acc.Access(token=token, loopback=acc.is_loopback(host)),
        rate_hz=args.rate,
        history_s=args.history,
        tolerance_mm=cfg.central.tolerance_mm,
        group=group,
    )
    try:
        return asyncio.run(_serve(web, console, host, port, token_path, args.duration, fifo, group))
    finally:
        if generated:
            acc.remove_token(token_path, token)


def _need_metrics() -> None:
    try:
        import prometheus_client  # noqa: F401
    except ImportError:
        raise ConfigError(
            "console: prometheus-client is missing; install the 'console' extra: "
            "pip install 'fusion-svc[console]'"
        ) from None


async def _serve(
    web: Any,
    console: Console,
    host: str,
    port: int,
    token_path: Path,
    duration: float | None,
    fifo: Path,
    group: str | None,
) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        loop.add_signal_handler(sig, stop.set)
    runner = web.AppRunner(console.app(), access_log=None, shutdown_timeout=2.0)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    try:
        await site.start()
    except OSError as exc:
        await runner.cleanup()
        raise ConfigError(f"--listen {host}:{port}: cannot bind ({exc.strerror or exc})") from None
    bound = runner.addresses[0][1] if runner.addresses else port
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{bound}/"
    log.info(
        "console on %s (%s); action token in %s",
        url,
        "loopback: viewing open" if console.access.loopback else "viewing needs the token",
        token_path,
    )
    status = StatusWriter(fifo, "console", group=group)
    end = math.inf if duration is None else time.monotonic() + duration
    try:
        while not stop.is_set() and time.monotonic() < end:
            status.update(
                time.monotonic(),
                state="running",
                watching=console.feed.watching,
                url=url,
                port=bound,
                pages=len(console.clients),
                updates=console.updates,
                token_file=str(token_path),
            )
            try:
                await asyncio.wait_for(stop.wait(), min(1.0, max(0.0, end - time.monotonic())))
            except TimeoutError:
                pass
    finally:
        console.close_pages()
        await runner.cleanup()
        status.update(time.monotonic(), force=True, state="stopped", url=url, port=bound)
        log.info("console stopped")
    return 0
