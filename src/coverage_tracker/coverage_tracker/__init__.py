"""Probabilistic search model (camera footprint, terrain occlusion, GSD-dependent detection) and the coverage and eta bookkeeping node."""
