"""Telemetry: MCAP episode logs (written, read back, drawn, replayed) and the services' Prometheus metrics."""
