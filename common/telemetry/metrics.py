"""Serving a service's Prometheus registry (`inet_` prefix, base units, `_total` counters, bounded labels)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, ProcessCollector, start_http_server


def serve(registry: CollectorRegistry, port: int, addr: str = "127.0.0.1") -> None:
    """Serve `registry` on http://addr:port/metrics from a daemon thread (port 0: not at all).

    The process's own `process_*` metrics (CPU seconds, memory, open files; Prometheus' standard names)
    are added to it, so that a dashboard can tell which service takes a box's cores.
    """
    if port:
        ProcessCollector(registry=registry)
        start_http_server(port, addr=addr, registry=registry)
