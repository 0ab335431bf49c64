"""The Python examples of the README and of docs/specs.md run as written (and check
themselves with asserts)."""

import pathlib
import re

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_blocks_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 2
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)  # noqa: S102
    assert namespace["rho"].shape == (100,)
    assert namespace["rewards"].shape == (100,)
    assert namespace["reward"].shape == (4,)
    assert namespace["env"].observation_space.shape == (11,)   # the gymnasium Hopper


def test_the_specs_page_python_blocks_run():
    page = README.parent / "docs" / "specs.md"
    blocks = re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)
    assert blocks
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(page), "exec"), namespace)  # noqa: S102
    assert namespace["phi"].horizon == 20
