"""Telemetry: MCAP episode logs (written, read back, drawn and replayed) and the services' Prometheus metrics."""
