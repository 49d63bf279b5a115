"""Experiments built on the master: the paper reproduction, sweeps, plots."""
