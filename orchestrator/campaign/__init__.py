"""Campaigns: the spec, the local pool of runs, the Dask cluster, calibration and the report."""
