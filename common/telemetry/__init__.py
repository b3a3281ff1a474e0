"""Telemetry: MCAP episode logs (written, read back, drawn and replayed); Prometheus metrics later."""
