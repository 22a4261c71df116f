"""Analysis of recorded runs: scoring, figures, the campaign table, report and margin sweep.

Everything here reads alarms, traces and summaries; nothing here runs a process or touches a bus.
"""
