"""InstructioNet shared library: simulator, data, expert, metrics, policy, wire and telemetry."""
