"""The layout's two promises, checked by reading the code: imports flow one way
(``jaxstl`` <- ``envs`` <- ``agents``, with no cycle among the project's modules, imports
inside functions included), and the engine imports and runs without the RL stack."""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAYERS = {"jaxstl": 0, "envs": 1, "agents": 2}
RL_STACK = ("brax", "mujoco", "mujoco_mjx", "flax", "optax", "orbax", "gymnasium",
            "tensorboardX", "rich", "matplotlib")


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module an ``ImportFrom`` names (``from .x import y`` in ``a.b`` is
    ``a.x``; in the package ``a``'s ``__init__`` it is ``a.x``)."""
    if node.level == 0:
        return node.module or ""
    parts = module.split(".") if is_package else module.split(".")[:-1]
    base = parts[: len(parts) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _modules(root: pathlib.Path) -> dict:
    """module name -> set of project modules it imports (anywhere in its body, relative
    imports resolved). ``from p import x`` names the module ``p.x`` where there is one,
    else ``p`` itself (a name of p's ``__init__``, which must then have run)."""
    files = {}
    for package in LAYERS:
        for path in sorted((root / package).rglob("*.py")):
            name = ".".join(path.relative_to(root).with_suffix("").parts)
            files[name.removesuffix(".__init__")] = path
    names = set(files)
    out = {}
    for name, path in files.items():
        is_package = path.name == "__init__.py"
        imported = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                imported |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(name, is_package, node)
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    imported.add(sub if sub in names else base)
        out[name] = {m for m in imported if m in names and m != name}
    return out


def upward_imports(root: pathlib.Path = ROOT) -> list:
    return sorted((m, i) for m, imports in _modules(root).items() for i in imports
                  if LAYERS[i.split(".")[0]] > LAYERS[m.split(".")[0]])


def import_cycles(root: pathlib.Path = ROOT) -> list:
    graph = _modules(root)
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return cycles


def test_imports_flow_one_way():
    assert upward_imports() == [], f"upward imports: {upward_imports()}"


def test_no_import_cycles():
    assert import_cycles() == [], f"import cycles: {import_cycles()}"


def _copy_tree(tmp_path) -> pathlib.Path:
    import shutil

    for package in LAYERS:
        shutil.copytree(ROOT / package, tmp_path / package)
    return tmp_path


@pytest.mark.parametrize("planted", [
    "def f():\n    from agents import sac\n    return sac\n",     # inside a function
    "import agents.train\n",
    "from agents.rundir import load_config\n",
])
def test_the_checker_finds_a_planted_upward_import(tmp_path, planted):
    """The layering test can fail: an upward import written into a copy of the tree."""
    root = _copy_tree(tmp_path)
    (root / "jaxstl" / "planted.py").write_text(planted)
    found = upward_imports(root)
    assert found and all(m == "jaxstl.planted" for m, _ in found), found


@pytest.mark.parametrize("a, b", [
    ("from jaxstl import planted_b\n", "from jaxstl import planted_a\n"),   # absolute
    ("from . import planted_b\n", "from .planted_a import anything\n"),     # relative
    # the package's __init__ imports a module that needs a name of that __init__
    (None, "from envs import make\n"),
])
def test_the_checker_finds_a_planted_cycle(tmp_path, a, b):
    root = _copy_tree(tmp_path)
    if a is None:   # envs/__init__.py -> envs.planted_b -> envs (a name of __init__)
        init = root / "envs" / "__init__.py"
        init.write_text(init.read_text() + "\nfrom envs import planted_b  # noqa\n")
        (root / "envs" / "planted_b.py").write_text(b)
        want = {"envs", "envs.planted_b"}
    else:
        (root / "jaxstl" / "planted_a.py").write_text(a)
        (root / "jaxstl" / "planted_b.py").write_text(b)
        want = {"jaxstl.planted_a", "jaxstl.planted_b"}
    cycles = import_cycles(root)
    assert any(set(c) == want for c in cycles), cycles
    assert upward_imports(root) == []


_BLOCKER = f"""
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {RL_STACK!r}:
            raise ImportError(f"blocked for this test: {{name}}")
        return None
sys.meta_path.insert(0, Block())
"""


def _run_blocked(code: str):
    return subprocess.run([sys.executable, "-c", _BLOCKER + code], capture_output=True,
                          text=True, timeout=300, cwd=ROOT)


def test_engine_works_without_the_rl_stack():
    proc = _run_blocked("""
import jax.numpy as jnp, jaxstl
phi = jaxstl.parse("eventually[0,3](v > 0.5) and always[0,4](z > 0.7)")
sig = {"v": jnp.linspace(0, 1, 10), "z": jnp.ones(10)}
rho = jaxstl.robustness(phi, sig, "sss")
mon = jaxstl.Monitor(phi, "classical")
out = mon.run(sig)
assert rho.shape == out.shape == (10,)
from jaxstl.cli import main
assert main(["monitor", "v > 0.5", "examples/hopper_trace.csv"]) == 0
import sys
bad = [m for m in sys.modules if m.split(".")[0] in {blocked!r}]
assert not bad, bad
print("ok")
""".replace("{blocked!r}", repr(RL_STACK)))
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-3000:]


def test_rl_commands_say_what_to_install_without_the_rl_stack():
    proc = _run_blocked("""
import importlib.util, sys
real = importlib.util.find_spec
def find(name, *a):
    if name.split(".")[0] in {blocked!r}:
        return None
    return real(name, *a)
importlib.util.find_spec = find
from agents.cli import main
assert main(["monitor", "v > 0.5", "examples/hopper_trace.csv"]) == 0
sys.exit(main(["train", "--env", "hopper"]))
""".replace("{blocked!r}", repr(RL_STACK)))
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "needs the rl extra" in proc.stderr and "pip install 'jaxstl[rl]'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_plot_needs_only_matplotlib(tmp_path):
    """``jaxstl plot`` reads metrics.csv files: it runs with the physics and the learner
    blocked (matplotlib allowed), and a metrics.csv without a column it draws is one line
    naming the file and the column, not a KeyError."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(ROOT / "results" / "satisfy" / "hopper", run,
                    ignore=shutil.ignore_patterns("policy*", "eval-*", "checkpoints", "tb"))
    blocked = tuple(m for m in RL_STACK if m != "matplotlib")
    code = f"""
import sys
from agents.cli import main
code = main(["plot", {str(run)!r}, "--out", {str(tmp_path / "c.png")!r}])
bad = [m for m in sys.modules if m.split(".")[0] in {blocked!r}]
assert not bad, bad
sys.exit(code)
"""
    proc = subprocess.run([sys.executable, "-c", _BLOCKER.replace(repr(RL_STACK), repr(blocked))
                           + code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = (run / "metrics.csv").read_text().splitlines()
    header = lines[0].split(",")
    drop = header.index("wall_s")
    (run / "metrics.csv").write_text("\n".join(
        ",".join(c for i, c in enumerate(line.split(",")) if i != drop) for line in lines))
    proc = subprocess.run([sys.executable, "-m", "agents", "plot", str(run), "--out",
                           str(tmp_path / "d.png")], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert f"{run / 'metrics.csv'} has no column 'wall_s'" in proc.stderr
