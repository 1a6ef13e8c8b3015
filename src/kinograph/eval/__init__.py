"""Evaluation: metrics, the paper's tables, benchmarks."""
