"""Figures the rig tests measure, printed at the end of the run (see conftest.py)."""

FIGURES: dict[str, object] = {}
