"""Experiments: the open-loop bench (SSP), closed-loop runs and Monte Carlo campaigns."""
