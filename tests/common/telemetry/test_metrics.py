"""Serving a registry: the service's metrics and the process's own, on the port asked for."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter

from common.telemetry.metrics import serve
from services.launcher.progress import scrape, total
from tests.helpers import free_port


def test_a_served_registry_carries_the_process_cpu_and_memory_too() -> None:
    registry = CollectorRegistry()
    Counter("inet_test_things", "things", registry=registry).inc(3)
    port = free_port()
    serve(registry, port)
    found = scrape(f"http://127.0.0.1:{port}/metrics")
    assert total(found, "inet_test_things_total") == 3
    assert (total(found, "process_cpu_seconds_total") or 0) > 0  # this test process has run
    assert (total(found, "process_resident_memory_bytes") or 0) > 1 << 20
