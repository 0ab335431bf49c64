"""Shared by the benchmark scripts: timing and writing figures into README.md."""

from __future__ import annotations

import pathlib
import time

import jax

from jaxstl.atomic import write_text

ROOT = pathlib.Path(__file__).resolve().parents[1]


def best_time(fn, repeats: int) -> float:
    """The fastest of ``repeats`` runs of ``fn`` (its result waited for), in seconds."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def write_readme_section(name: str, text: str) -> None:
    """Replace README.md's text between ``<!-- name:begin -->`` and ``<!-- name:end -->``,
    atomically (a temporary file renamed into place)."""
    readme = ROOT / "README.md"
    content = readme.read_text()
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    if begin not in content or end not in content:
        raise SystemExit(f"README.md lacks the markers {begin} ... {end}")
    head, rest = content.split(begin, 1)
    _, tail = rest.split(end, 1)
    write_text(readme, head + begin + "\n" + text + "\n" + end + tail)
