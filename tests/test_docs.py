"""The documentation stays true: the generated envs page matches ``envs.specs``, and no
page points outside the repository (a file it does not hold, an issue tracker, the work
periods the project was built in)."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_the_envs_page_is_fresh():
    from tools.envs_page import PAGE, render

    assert pathlib.Path(PAGE).read_text() == render(), \
        "docs/envs.md is stale: python tools/envs_page.py"


def _pages():
    pages = [ROOT / "README.md"]
    for folder in ("docs", "results"):
        pages += sorted((ROOT / folder).rglob("*.md"))
    return pages


def _tracked() -> set:
    """Every file and folder of the repository, as paths relative to its root (git's list
    where there is one; else the tree)."""
    import subprocess

    try:
        files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                               check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        files = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*") if p.is_file()]
    out = set()
    for f in filter(None, files):
        parts = f.split("/")
        out |= {"/".join(parts[i:j]) for i in range(len(parts)) for j in range(i + 1, len(parts) + 1)}
    return out


OUTSIDE_WORDS = re.compile(
    r"\bthe issue\b|\bissues? #?\d+\b|\bissue's\b|\bsessions? \d+\b|\b(earlier|previous|"
    r"last|this|next) sessions?\b|\bwork periods?\b|\.\./shared\b|\bNOTES\.md\b|\bSPEC\.md\b",
    re.IGNORECASE)
# a path-like name with an extension the repository's files have
PATH = re.compile(r"(?<![\w./-])((?:[\w.-]+/)*[\w.-]+\.(?:py|md|json|csv|png|svg|gif|toml|cff|"
                  r"npz|txt|sh))(?![\w/-])")
PLACEHOLDER = re.compile(r"[<>*{}$]|\b[A-Z_]{3,}\b|example|\bmy|\bfoo")
# the files the tools write into a run or experiment directory: named as outputs, not as
# files of this repository
OUTPUTS = {"table.md", "table.csv", "table.json", "evaluation.json", "evaluation.csv",
           "metrics.csv", "config.json", "params.npz", "policy.json", "learning_curves.png",
           "learning_curves.svg", "robustness_traces.png", "metrics.png", "metrics.svg",
           "cell.json", "sweep.json"}


def _outside_refs(text: str, tracked: set) -> list:
    found = [m.group(0) for m in OUTSIDE_WORDS.finditer(text)]
    for m in PATH.finditer(text):
        name = m.group(1).strip("./")
        before = text[max(0, m.start() - 8):m.start()]
        if PLACEHOLDER.search(m.group(1)) or name.startswith(("http", "www.")) \
                or name in OUTPUTS \
                or re.search(r"(--out|-o)[ =]$", before):   # a file a command writes
            continue
        if name not in tracked and not any(t.endswith("/" + name) for t in tracked):
            found.append(m.group(1))
    return found


def test_no_page_points_outside_the_repository():
    tracked = _tracked()
    bad = {}
    for page in _pages():
        refs = _outside_refs(page.read_text(), tracked)
        if refs:
            bad[str(page.relative_to(ROOT))] = sorted(set(refs))
    assert bad == {}, bad


@pytest.mark.parametrize("planted", ["as issue 9 asked", "see NOTES.md", "in session 6 we",
                                     "the issue's choices", "see benchmarks/nonexistent.py",
                                     "an earlier session"])
def test_the_stale_words_check_can_fail(planted):
    assert _outside_refs(f"Some text; {planted}.", _tracked())


def test_the_gymnasium_page_gives_the_trainers_reward_for_a_spec_of_your_own():
    """docs/gymnasium.md tells a wrapper user how to reward as ``jaxstl train`` does for a
    spec of their own; the sentence must follow the constants when they change."""
    from agents.config import USER_SPEC_MARGIN, USER_SPEC_SEMANTICS

    text = " ".join((ROOT / "docs" / "gymnasium.md").read_text().split())
    (semantics,) = USER_SPEC_SEMANTICS
    assert (f'STLReward(env, spec=..., semantics="{semantics}", margin={USER_SPEC_MARGIN:g})'
            in text)
    assert f"`{semantics}` and `--spec-margin {USER_SPEC_MARGIN:g}`" in text
