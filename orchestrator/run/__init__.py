"""One emulator run: the orchestrator, the recorder, runtime injection, status, preflight checks, the
footprint estimate and the results folder.
"""
