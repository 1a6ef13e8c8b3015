"""CLI commands of the sim stage (registered on the main app when imported)."""

from __future__ import annotations

from kinograph.cli import app, bench_app  # noqa: F401
