"""The orchestrator: launches and starts a run, records alarms and telemetry, scores it, runs campaigns."""
