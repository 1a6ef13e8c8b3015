"""CLI of the evaluation stage: ``kinograph bench --preset paper`` (the paper's Tables I and II)."""

from __future__ import annotations

from kinograph.cli import app, bench_app  # noqa: F401
