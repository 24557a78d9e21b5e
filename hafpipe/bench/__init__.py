"""Benchmarks: synthetic accuracy (paper 4.1), robustness and speed."""
