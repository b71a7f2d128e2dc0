"""Evaluation: the paper's metrics and the benchmark report."""
