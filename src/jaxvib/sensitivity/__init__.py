"""Sensitivity analysis of the MLRF: one-at-a-time sweeps, local gradients, Sobol, DGSM."""
