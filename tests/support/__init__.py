"""Helpers shared by the tests: processes, threads, certificates, namespaces, models and references."""
