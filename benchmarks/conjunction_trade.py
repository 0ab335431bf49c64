"""What a conjunction pays for breaking one of its parts while another is unmet.

    python benchmarks/conjunction_trade.py [--no-docs]

A spec of the form ``eventually[0,T](goal) and always[0,W](safe)`` is rewarded, online, with
the conjunction of its two parts' robustness. Far from the goal, the goal's part is
negative; the question is then whether the reward still falls when the safety part breaks.
For each semantics of the paper (``jaxstl.SEMANTICS``) and each extension
(``jaxstl.EXTENSIONS``: ``agm-unbounded``, the reward of a spec of one's own on the
benchmark envs), at their default parameters, and a range of goal robustness ``g``, this
computes

    change = conj(g, -0.1) - conj(g, +0.1)

(the safety part moved from kept by 0.1 to broken by 0.1): negative where breaking costs,
zero where the reward does not see it, positive where breaking *pays*; and, on a grid of
goals from -0.01 down to -20, the range of goals where breaking pays. All in float64 on
the host (``Semantics.conj_floats``); no timing, no randomness. The table goes to
docs/benchmarks.md ("What a conjunction pays for breaking a part") and is printed.
"""

from __future__ import annotations

import argparse
import sys
from typing import Optional

import jaxstl
from _common import write_readme_section

GOALS = (0.3, -0.3, -0.5, -1.0, -2.0, -3.0, -5.0)
"""The goal part's robustness: met (0.3), then unmet by more and more."""

SAFETY_MARGIN = 0.1
"""How far the safety part is kept (+) or broken (-) in the two values compared."""


def change(sem, goal: float, margin: float = SAFETY_MARGIN) -> float:
    """The conjunction's change when the safety part goes from ``+margin`` to ``-margin``."""
    return sem.conj_floats([goal, -margin]) - sem.conj_floats([goal, margin])


GRID = tuple(-0.01 * k for k in range(1, 2001))
"""Goal robustness scanned for where breaking pays: -0.01 down to -20, in steps of 0.01."""


PAYS = 1e-6
"""A change counts as paying above this: far out, float64 rounding of SSS's ``D erf(mu D)``
leaves changes of a few 1e-15 either side of 0."""


def paying_goals(sem) -> Optional[tuple[float, float]]:
    """``(highest, lowest)`` goal robustness of ``GRID`` at which breaking the safety part
    raises the conjunction, None where it nowhere does; SystemExit where those goals are
    not one run of the grid (the table's one range would then be wrong)."""
    paying = [i for i, goal in enumerate(GRID) if change(sem, goal) > PAYS]
    if not paying:
        return None
    if paying != list(range(paying[0], paying[-1] + 1)):
        raise SystemExit(f"{sem!r}: breaking pays on more than one range of goals")
    return GRID[paying[0]], GRID[paying[-1]]


def _signed(value: float) -> str:
    return "0" if value == 0 else f"{value:+.4f}"


def table() -> str:
    names = jaxstl.SEMANTICS + jaxstl.EXTENSIONS
    lines = ["| semantics | " + " | ".join(f"goal {g:g}" for g in GOALS)
             + " | breaking pays at goals (to -20) |",
             "|---|" + "---:|" * (len(GOALS) + 1)]
    for name in names:
        sem = jaxstl.semantics(name)
        found = paying_goals(sem)
        paying = "none" if found is None else f"{found[0]:.2f} to {found[1]:.2f}"
        lines.append(f"| {name} | " + " | ".join(_signed(change(sem, g)) for g in GOALS)
                     + f" | {paying} |")
    lines += ["", f"Each cell: `conj(goal, -{SAFETY_MARGIN:g}) - conj(goal, "
              f"+{SAFETY_MARGIN:g})`, the reward's change when the safety part goes from kept "
              f"by {SAFETY_MARGIN:g} to broken by {SAFETY_MARGIN:g} with the goal part at "
              "`goal`; negative: breaking costs, 0: unseen, positive: breaking pays. "
              "`python benchmarks/conjunction_trade.py` (float64, `Semantics.conj_floats`, "
              "each semantics at its default parameters)."]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--no-docs", action="store_true", help="leave docs/benchmarks.md")
    args = parser.parse_args(argv)
    text = table()
    if not args.no_docs:
        write_readme_section("conjunction-trade", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
