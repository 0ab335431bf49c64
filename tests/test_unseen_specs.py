"""The held-out spec suite (benchmarks/specs/unseen.toml) and its loader: the suite covers
what the benchmark promises (8 specs over Hopper, Walker2d, Ant and HalfCheetah; speed caps,
posture and effort limits, reach-then-hold, an until, a nested gait rhythm), and a malformed
suite is refused naming the spec and the culprit."""

from __future__ import annotations

import os
import sys

import pytest

import jaxstl
from jaxstl import syntax as S

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

from unseen_specs import load_suite  # noqa: E402


def _nodes(formula):
    yield formula
    for child in formula.children():
        yield from _nodes(child)


def test_the_suite_covers_what_the_benchmark_promises():
    suite = load_suite()
    assert len(suite) >= 8
    assert {e["env"] for e in suite} == {"hopper", "walker2d", "ant", "halfcheetah"}
    texts = [e["spec"] for e in suite]
    formulas = [jaxstl.parse(t) for t in texts]
    assert any(isinstance(n, S.Until) for f in formulas for n in _nodes(f))
    # a gait rhythm: an eventually inside an always
    assert any(isinstance(n, S.Always) and any(isinstance(m, S.Eventually)
                                               for m in _nodes(n.children()[0]))
               for f in formulas for n in _nodes(f))
    assert any("u <" in t for t in texts)                  # effort limit
    assert any("abs(a) <" in t for t in texts)             # posture limit
    assert any("v < " in t or "vx < " in t for t in texts)  # speed cap
    assert any("(x > " in t and "always" in t for t in texts)  # reach then hold
    for entry in suite:
        assert entry["varies"].strip() and entry["why"].strip()


@pytest.mark.parametrize("body, says", [
    ('name = "s"\nenv = "hopper"\nspec = "always[0,5](speed > 1)"\nvaries = "x"\nwhy = "y"',
     "s's spec reads ['speed'], which hopper does not have"),
    ('name = "s"\nenv = "hopper"\nspec = "always[0,5](z > 1)"\nvaries = "x"',
     "spec 's' lacks ['why']"),
    ('name = "s"\nenv = "hopper"\nspec = "always[2,5](z > 1)"\nvaries = "x"\nwhy = "y"',
     "s's spec is not finite from an episode's first step"),
])
def test_a_malformed_suite_is_refused_naming_the_spec(tmp_path, body, says):
    path = tmp_path / "suite.toml"
    path.write_text("[[spec]]\n" + body + "\n")
    with pytest.raises(SystemExit, match=None) as err:
        load_suite(path)
    assert says in str(err.value)


def test_two_specs_of_one_name_are_refused(tmp_path):
    entry = 'name = "s"\nenv = "hopper"\nspec = "always[0,5](z > 1)"\nvaries = "x"\nwhy = "y"\n'
    path = tmp_path / "suite.toml"
    path.write_text(f"[[spec]]\n{entry}[[spec]]\n{entry}")
    with pytest.raises(SystemExit) as err:
        load_suite(path)
    assert "two specs are named 's'" in str(err.value)


def test_a_spec_that_does_not_parse_is_refused_with_the_parsers_message(tmp_path):
    path = tmp_path / "suite.toml"
    path.write_text('[[spec]]\nname = "s"\nenv = "hopper"\nspec = "always[0,5](z >)"\n'
                    'varies = "x"\nwhy = "y"\n')
    with pytest.raises(SystemExit) as err:
        load_suite(path)
    assert "s's spec: " in str(err.value) and "^" in str(err.value)   # the parser's caret
