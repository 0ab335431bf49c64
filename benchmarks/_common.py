"""Shared by the benchmark scripts: timing and writing figures into the pages (README.md,
docs/benchmarks.md) between their markers."""

from __future__ import annotations

import pathlib
import time

import jax

from jaxstl.atomic import write_text

ROOT = pathlib.Path(__file__).resolve().parents[1]


def random_buffer(capacity: int, obs_size: int, action_size: int, seed: int = 7):
    """A full replay buffer (agents/buffer.py) of random transitions, one env: random
    frames, actions, rewards and weights, and each transition's next observation the frame
    after its own; for timing the updates that sample from it."""
    import jax.numpy as jnp

    from agents import buffer as replay

    key = jax.random.PRNGKey(seed)
    buf = replay.init(capacity, jnp.zeros((1, obs_size)), action_size)
    k1, k2, k3, k4 = jax.random.split(key, 4)
    rows = jnp.arange(capacity, dtype=jnp.int32)
    data = replay.Stored(obs=rows, action=jax.random.uniform(k2, (capacity, action_size),
                                                             minval=-1, maxval=1),
                         reward=jax.random.normal(k3, (capacity,)),
                         discount=jax.random.uniform(k4, (capacity,)), next_obs=rows + 1)
    frames = jax.random.normal(k1, buf.frames.shape)
    full = jnp.asarray(capacity, jnp.int32)
    return buf.replace(data=data, frames=frames, size=full, written=full,
                       iterations=full + 1)


def best_time(fn, repeats: int) -> float:
    """The fastest of ``repeats`` runs of ``fn`` (its result waited for), in seconds."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def write_readme_section(name: str, text: str) -> None:
    """Replace the text between ``<!-- name:begin -->`` and ``<!-- name:end -->`` in the
    page that holds those markers (README.md or a page of docs/), atomically (a temporary
    file renamed into place)."""
    begin, end = _markers(name)
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    holding = [p for p in pages if begin in (content := p.read_text()) and end in content]
    if len(holding) != 1:
        raise SystemExit(f"{len(holding)} pages hold the markers {begin} ... {end} "
                         "(README.md, docs/*.md); expected one")
    write_section(holding[0], name, text)


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:begin -->", f"<!-- {name}:end -->"


def write_section(page, name: str, text: str) -> None:
    """Replace the text between ``page``'s ``<!-- name:begin/end -->`` markers,
    atomically; SystemExit naming the page where it lacks them."""
    begin, end = _markers(name)
    content = pathlib.Path(page).read_text()
    if begin not in content or end not in content:
        raise SystemExit(f"{page} lacks the markers {begin} ... {end}")
    head, rest = content.split(begin, 1)
    _, tail = rest.split(end, 1)
    write_text(page, head + begin + "\n" + text + "\n" + end + tail)
