"""Serving a service's Prometheus registry (`inet_` prefix, base units, `_total` counters, bounded labels)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, start_http_server


def serve(registry: CollectorRegistry, port: int, addr: str = "127.0.0.1") -> None:
    """Serve `registry` on http://addr:port/metrics from a daemon thread (port 0: not at all)."""
    if port:
        start_http_server(port, addr=addr, registry=registry)
