"""Experiment tooling that is not the algorithm: :mod:`~hacx_torchrl.tools.sweep` runs grids of recipe runs on Ray.

Nothing here is imported by the algorithm's modules; it drives the recipes as a researcher would, one
process per run (``recipes/sweep.py``, docs/sweeps.md).
"""
