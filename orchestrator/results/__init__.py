"""What a run leaves behind, typed: the summary (`summary`) and the traces (`traces`); below both
runners and the analysis.
"""
