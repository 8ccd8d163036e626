"""``/metrics``: the service in the Prometheus text format (``prometheus-client``).

Per process (label ``process``: ``tracker.xbox360``, ``tracker.kinect_v2``, ``central``,
``actuator``, and any other status file's name), read at scrape time from the status files and
psutil (:class:`~fusion_svc.console.procs.ProcessTable`):

=============================================  ========  ====================================
metric                                         type      meaning
=============================================  ========  ====================================
``fusion_svc_process_up``                      gauge     1: its status file is fresh
``fusion_svc_process_fps``                     gauge     frames (trackers) / ticks (central) /
                                                         commands applied (actuator) per s
``fusion_svc_process_cpu_percent``             gauge     % of one core since the table's last
                                                         refresh (1 s while watched)
``fusion_svc_process_rss_bytes``               gauge     resident memory
``fusion_svc_process_uptime_seconds``          gauge     since the process started
``fusion_svc_process_restarts_total``          counter   by the supervisor (resets with it)
``fusion_svc_frames_dropped_total``            counter   pipe full, by ``pipe``
``fusion_svc_frames_refused_total``            counter   by ``reason`` (the status key)
``fusion_svc_actuator_latency_seconds``        gauge     capture → applied, ``quantile`` 0.5 |
                                                         0.99 (the actuator's own figures)
``fusion_svc_fused_std_mm``                    gauge     √P₀₀ of the fused depth
``fusion_svc_beam_permit``                     gauge     1 permit, 0 hold (absent: unknown)
=============================================  ========  ====================================

Observed on the taps while they are open (a page, or a scrape in the last
:data:`~fusion_svc.console.feed.METRICS_LEASE_S` s; a scraper that keeps scraping keeps them
continuous):

- ``fusion_svc_command_latency_seconds`` (histogram): camera capture → command sent
  (``t_send − t_capture`` of each command frame; the actuator's apply adds well under 1 ms);
- ``fusion_svc_beam_held_seconds_total`` (counter): time the beam was held (beam frames, else
  the command's ``beam_hold``);
- ``fusion_svc_console_tap_lines_total``, ``fusion_svc_console_bad_lines_total``,
  ``fusion_svc_console_watchers``, ``fusion_svc_console_actions_total``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

from .procs import STALE_S, dropped_counts, refused_counts

__all__ = ["ServiceCollector", "build_registry", "LATENCY_BUCKETS_S"]

#: capture → command buckets, s (the loop's budget is a few control periods of 48 ms)
LATENCY_BUCKETS_S = (0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0)


class ServiceCollector(Collector):
    """The per-process metrics, built at each scrape from ``snapshot()``.

    Parameters
    ----------
    snapshot : returns ``(rows, files, permit, extra)``: the process table
        (:attr:`ProcessTable.rows`), the status files behind it, the permit view, and a dict
        with ``watchers``, ``tap_lines``, ``bad_lines``, ``beam_held_s``
    """

    def __init__(self, snapshot: Callable[[], tuple[dict, dict, dict, dict]]) -> None:
        self._snapshot = snapshot

    def collect(self) -> Iterator[Any]:
        rows, files, permit, extra = self._snapshot()
        g = {
            k: GaugeMetricFamily(f"fusion_svc_{k}", h, labels=["process"])
            for k, h in (
                ("process_up", "1 when the process's status file is fresh"),
                ("process_fps", "frames / ticks / commands per second"),
                ("process_cpu_percent", "CPU % of one core since the previous refresh"),
                ("process_rss_bytes", "resident memory, bytes"),
                ("process_uptime_seconds", "seconds since the process started"),
            )
        }
        restarts = CounterMetricFamily(
            "fusion_svc_process_restarts", "restarts by the supervisor", labels=["process"]
        )
        dropped = CounterMetricFamily(
            "fusion_svc_frames_dropped", "frames dropped (pipe full)", labels=["process", "pipe"]
        )
        refused = CounterMetricFamily(
            "fusion_svc_frames_refused", "frames refused", labels=["process", "reason"]
        )
        for name, r in rows.items():
            up = r["age_s"] is not None and r["age_s"] <= STALE_S and r["state"] != "dead"
            g["process_up"].add_metric([name], 1.0 if up else 0.0)
            for key, metric, scale in (
                ("fps", "process_fps", 1.0),
                ("cpu_percent", "process_cpu_percent", 1.0),
                ("rss_mb", "process_rss_bytes", 2.0**20),
                ("uptime_s", "process_uptime_seconds", 1.0),
            ):
                if r[key] is not None:
                    g[metric].add_metric([name], float(r[key]) * scale)
            restarts.add_metric([name], float(r["restarts"]))
            st = files.get(name, {})
            for pipe, n in dropped_counts(st).items():
                dropped.add_metric([name, pipe], float(n))
            for reason, n in refused_counts(st).items():
                refused.add_metric([name, reason], float(n))
        yield from g.values()
        yield from (restarts, dropped, refused)
        lat = GaugeMetricFamily(
            "fusion_svc_actuator_latency_seconds",
            "camera capture to valves applied, the actuator's percentiles",
            labels=["quantile"],
        )
        for q, key in (("0.5", "p50"), ("0.99", "p99")):
            v = (files.get("actuator", {}).get("latency_ms") or {}).get(key)
            if isinstance(v, (int, float)):
                lat.add_metric([q], v / 1000.0)
        yield lat
        std = GaugeMetricFamily("fusion_svc_fused_std_mm", "fused depth standard deviation, mm")
        try:
            std.add_metric([], float(files["central"]["fused"]["P"][0][0]) ** 0.5)
        except (KeyError, TypeError, IndexError, ValueError):
            pass
        yield std
        pm = GaugeMetricFamily("fusion_svc_beam_permit", "1 beam permitted, 0 held")
        if permit.get("permit") is not None:
            pm.add_metric([], 1.0 if permit["permit"] else 0.0)
        yield pm
        yield CounterMetricFamily(
            "fusion_svc_beam_held_seconds", "time the beam was held, s", value=extra["beam_held_s"]
        )
        yield CounterMetricFamily(
            "fusion_svc_console_tap_lines", "tap lines read", value=extra["tap_lines"]
        )
        yield CounterMetricFamily(
            "fusion_svc_console_bad_lines", "tap lines refused", value=extra["bad_lines"]
        )
        yield GaugeMetricFamily(
            "fusion_svc_console_watchers", "open pages", value=extra["watchers"]
        )


def build_registry(
    snapshot: Callable[[], tuple[dict, dict, dict, dict]],
) -> tuple[CollectorRegistry, Histogram, Counter]:
    """A registry with the collector, the latency histogram and the actions counter."""
    reg = CollectorRegistry()
    reg.register(ServiceCollector(snapshot))
    hist = Histogram(
        "fusion_svc_command_latency_seconds",
        "camera capture to command sent, s (observed on the command tap)",
        buckets=LATENCY_BUCKETS_S,
        registry=reg,
    )
    actions = Counter(
        "fusion_svc_console_actions",
        "operator actions through the console",
        labelnames=["action", "result"],
        registry=reg,
    )
    return reg, hist, actions
