"""The console's web application: the live page, its Server-Sent Events stream, actions,
``/metrics``, ``/healthz`` (the process around it: :mod:`fusion_svc.console.command`).

Routes: ``/`` (the page, with uPlot vendored in ``static/``), ``/api/stream`` (SSE: one
``hello`` with the last 60 s, then an update every 1/``--rate`` s), ``/api/snapshot`` (the
``hello`` as JSON), ``POST /api/action/<setpoint|hold|vent|estop|clear>`` (the token; see
:mod:`~fusion_svc.console.access` and :mod:`~fusion_svc.console.actions`), ``/metrics``,
``/healthz``.

The update loop runs only while a page is open (or a scrape is recent: ``feed.METRICS_LEASE_S``);
with neither, the console sleeps in ``select`` and the taps are closed.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from . import access as acc
from .actions import argv_for, run_action
from .feed import METRICS_LEASE_S, Feed

__all__ = ["Console", "need_web"]

log = logging.getLogger(__name__)

STATIC = Path(__file__).resolve().parent / "static"
_QUEUE = 64  # updates a slow page may fall behind before it is dropped (it reconnects)


def need_web() -> Any:
    """``aiohttp.web``, or :class:`ConfigError` naming the extra to install."""
    try:
        from aiohttp import web
    except ImportError as exc:
        raise ConfigError(
            f"console: the web stack is missing ({exc.name}); install the 'console' extra: "
            "pip install 'fusion-svc[console]'"
        ) from None
    return web


def _json(obj: Any) -> str:
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except ValueError:  # a NaN in a status file: JSON for the browser has none
        return json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False)


def _finite(o: Any) -> Any:
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


class Console:
    """The application's state: access rules, the feed, the open pages, the metrics."""

    def __init__(
        self,
        *,
        fifo_dir: str,
        config: str | None,
        access: acc.Access,
        rate_hz: float,
        history_s: float,
        tolerance_mm: float,
        group: str | None,
    ) -> None:
        from .metrics import build_registry

        self.fifo_dir, self.config, self.access = fifo_dir, config, access
        self.period = 1.0 / rate_hz
        self.settings = {
            "rate_hz": rate_hz,
            "history_s": history_s,
            "tolerance_mm": tolerance_mm,
            "loopback": access.loopback,
        }
        self.registry, self.latency, self.actions = build_registry(self._metrics_snapshot)
        self.feed = Feed(
            fifo_dir, group=group, history_s=history_s, on_latency=self.latency.observe
        )
        self.clients: set[asyncio.Queue[str | None]] = set()
        self.lease_until = 0.0
        self.updates = 0
        self.tick_errors = 0
        self._error_logged = -1e9
        self._task: asyncio.Task[None] | None = None

    # ------------------------------------------------------------ the update loop
    def _wanted(self, now: float) -> bool:
        return bool(self.clients) or now < self.lease_until

    def wake(self) -> None:
        """Start the update loop (and open the taps) unless it runs."""
        if self._task is None or self._task.done():
            self.feed.start(time.monotonic())
            self._task = asyncio.get_running_loop().create_task(self._loop())

    async def _loop(self) -> None:
        last_event = self.feed.events.seq
        nxt = time.monotonic()
        try:
            while self._wanted(time.monotonic()):
                now = time.monotonic()
                try:
                    batch = self.feed.tick(now, last_event=last_event)
                except Exception:  # a bug here must not end the page's updates for good
                    self.tick_errors += 1
                    if now - self._error_logged >= 10.0:
                        self._error_logged = now
                        log.exception("console update failed (%d so far)", self.tick_errors)
                    batch = None
                last_event = self.feed.events.seq
                if self.clients and batch is not None:
                    msg = f"data: {_json(batch)}\n\n"
                    for q in list(self.clients):
                        try:
                            q.put_nowait(msg)
                        except asyncio.QueueFull:  # a stalled page: drop it, it reconnects
                            self.clients.discard(q)
                            _hang_up(q)
                    self.updates += 1
                nxt = max(nxt + self.period, time.monotonic())
                await asyncio.sleep(nxt - time.monotonic())
        finally:
            self.feed.stop()

    def _metrics_snapshot(self) -> tuple[dict, dict, dict, dict]:
        now = time.monotonic()
        if not self.feed.watching:
            self.feed.table.refresh()
        extra = {
            "watchers": len(self.clients),
            "tap_lines": self.feed.lines_read,
            "bad_lines": self.feed.model.bad_lines,
            "beam_held_s": self.feed.model.beam_held_s,
        }
        return self.feed.table.rows, self.feed.table.files, self.feed.permit(now), extra

    # ------------------------------------------------------------ handlers
    async def index(self, request: Any) -> Any:
        """``/``: the page."""
        web = need_web()
        if "token" in request.query:  # off loopback: ?token= once sets the viewing cookie
            resp = web.HTTPFound("/")
            resp.set_cookie(acc.COOKIE, request.query["token"], httponly=True, samesite="Strict")
            raise resp
        return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    async def stream(self, request: Any) -> Any:
        """``/api/stream``: SSE, a ``hello`` (the history) then one update per period."""
        web = need_web()
        resp = web.StreamResponse(
            headers={
                "Content-Type": "text/event-stream",
                "Cache-Control": "no-cache",
                "X-Accel-Buffering": "no",
            }
        )
        await resp.prepare(request)
        q: asyncio.Queue[str | None] = asyncio.Queue(maxsize=_QUEUE)
        self.clients.add(q)
        self.wake()
        log.info("page opened from %s (%d open)", request.remote, len(self.clients))
        try:
            hello = self.feed.hello(time.monotonic()) | {"settings": self.settings}
            await resp.write(f"event: hello\ndata: {_json(hello)}\n\n".encode())
            while (msg := await q.get()) is not None:
                await resp.write(msg.encode())
        except (ConnectionResetError, ConnectionError):
            pass
        finally:
            self.clients.discard(q)
            log.info("page closed from %s (%d open)", request.remote, len(self.clients))
        return resp

    async def snapshot(self, request: Any) -> Any:
        """``/api/snapshot``: the ``hello`` as one JSON document (keeps the taps open 5 s)."""
        web = need_web()
        self.lease_until = max(self.lease_until, time.monotonic() + 5.0)
        self.wake()
        doc = self.feed.hello(time.monotonic()) | {"settings": self.settings}
        return web.Response(text=_json(doc), content_type="application/json")

    async def action(self, request: Any) -> Any:
        """``POST /api/action/<name>``: the token, then the CLI command; what it printed."""
        web = need_web()
        name = request.match_info["name"]
        who = acc.origin(request.remote, request.headers)
        refusal = self.access.action_refusal(request.headers)
        if refusal is not None:
            code, why = refusal
            log.warning("action %s refused (%d, %s) from %s", name, code, why, who)
            self.feed.events.add("warn", f"action {name} refused ({code}) from {request.remote}")
            self.actions.labels(name, f"refused_{code}").inc()
            return web.json_response({"ok": False, "error": why}, status=code)
        try:
            body = await request.json() if request.can_read_body else {}
            if not isinstance(body, dict):
                raise ConfigError(f"action {name}: expected a JSON object, found {body!r}")
            argv = argv_for(name, body, fifo_dir=self.fifo_dir, config=self.config)
        except (ConfigError, ValueError) as exc:
            log.warning("action %s from %s: bad request: %s", name, who, exc)
            self.actions.labels(name, "bad_request").inc()
            return web.json_response({"ok": False, "error": str(exc)}, status=400)
        log.info("action %s from %s: %s", name, who, " ".join(argv[3:]))
        result = await run_action(name, argv)
        outcome = "ok" if result.ok else "failed"
        self.actions.labels(name, outcome).inc()
        text = f"action {name} from {request.remote}: {outcome} (exit {result.rc})"
        said = (result.stdout.strip() or result.stderr.strip()).splitlines()
        (log.info if result.ok else log.warning)("%s: %s", text, said[-1][-200:] if said else "")
        self.feed.events.add("info" if result.ok else "warn", text)
        return web.json_response(result.as_dict())

    async def metrics(self, request: Any) -> Any:
        """``/metrics``: Prometheus text (keeps the taps open ``METRICS_LEASE_S``)."""
        web = need_web()
        from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

        self.lease_until = time.monotonic() + METRICS_LEASE_S
        self.wake()
        body = generate_latest(self.registry)  # a few ms: status files and psutil, no waits
        return web.Response(body=body, headers={"Content-Type": CONTENT_TYPE_LATEST})

    async def healthz(self, request: Any) -> Any:
        """``/healthz``: 200 while the console serves."""
        web = need_web()
        return web.json_response({"ok": True, "watching": self.feed.watching})

    def app(self) -> Any:
        """The aiohttp application: the routes behind the access guard."""
        web = need_web()

        @web.middleware
        async def guard(request: Any, handler: Any) -> Any:
            if not self.access.host_ok(request.host):
                return web.Response(status=421, text="Host is not a loopback name\n")
            open_paths = ("/healthz", "/static/")
            if request.path.startswith("/api/action/") or request.path.startswith(open_paths):
                return await handler(request)
            if not self.access.may_view(request.headers, request.cookies, request.query):
                return web.Response(status=401, text="this console needs its token to view\n")
            return await handler(request)

        app = web.Application(middlewares=[guard])
        app.router.add_get("/", self.index)
        app.router.add_get("/api/stream", self.stream)
        app.router.add_get("/api/snapshot", self.snapshot)
        app.router.add_post("/api/action/{name}", self.action)
        app.router.add_get("/metrics", self.metrics)
        app.router.add_get("/healthz", self.healthz)
        app.router.add_static("/static/", STATIC)
        return app

    def close_pages(self) -> None:
        for q in list(self.clients):
            _hang_up(q)
        self.clients.clear()


def _hang_up(q: asyncio.Queue[str | None]) -> None:
    """End a page's stream: what it had not sent is dropped, then the end mark."""
    while not q.empty():
        q.get_nowait()
    q.put_nowait(None)
