"""Adaptive thresholds: continuous-time bounds (`continuous`), discrete-time bounds (`discrete`),
message age (`age`), the precomputed tables (`tables`), calibration (`calibration`).
"""
