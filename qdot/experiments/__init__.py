"""Experiments: sweeps (local pool or Ray), the results table and the figures, all from run directories."""
