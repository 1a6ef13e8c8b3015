"""Keep the README's results tables true: benchmarks render markdown and replace the section between
``<!-- NAME:start -->`` and ``<!-- NAME:end -->`` (``--readme README.md`` on a bench command)."""

from __future__ import annotations

import re
from pathlib import Path

from kinograph.errors import InputError
from kinograph.io.demo import read_text_file
from kinograph.io.atomic import write_text


def update_section(readme: str | Path, name: str, markdown: str) -> None:
    path = Path(readme)
    text = read_text_file(path, encoding="utf-8")
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise InputError(f"{path}: no section markers {start} … {end}")
    write_text(path, pattern.sub(lambda _: f"{start}\n{markdown.rstrip()}\n{end}", text, count=1))


def markdown_table(header: list[str], rows: list[list[str]], align: list[str] | None = None) -> str:
    align = align or ["l"] * len(header)
    sep = ["---:" if a == "r" else ":---:" if a == "c" else "---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(sep) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
