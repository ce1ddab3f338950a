"""Sweeps: the grid, its runs and their state, and the report."""
