"""The layout's two promises, checked by reading the code: imports flow one way
(``jaxstl`` <- ``envs`` <- ``agents``, with no cycle among the project's modules, imports
inside functions included), and the engine imports and runs without the RL stack."""

import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAYERS = {"jaxstl": 0, "envs": 1, "agents": 2}
RL_STACK = ("brax", "mujoco", "mujoco_mjx", "flax", "optax", "orbax", "gymnasium",
            "tensorboardX", "rich", "matplotlib")


def _modules() -> dict:
    """module name -> set of project modules it imports (anywhere in its body)."""
    out = {}
    for package in LAYERS:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            name = name.removesuffix(".__init__")
            imported = set()
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    imported |= {a.name for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    imported.add(node.module)
                    # `from agents import sac` names the module agents.sac
                    imported |= {f"{node.module}.{a.name}" for a in node.names}
            out[name] = {m for m in imported if m.split(".")[0] in LAYERS}
    names = set(out)
    return {k: {m for m in v if m in names and m != k} for k, v in out.items()}


def test_imports_flow_one_way():
    upward = sorted((m, i) for m, imports in _modules().items() for i in imports
                    if LAYERS[i.split(".")[0]] > LAYERS[m.split(".")[0]])
    assert upward == [], f"upward imports: {upward}"


def test_no_import_cycles():
    graph = _modules()
    # a package's __init__ re-exporting its own modules is not a cycle of code
    graph = {k: {m for m in v if not (k == m.split(".")[0])} for k, v in graph.items()}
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
    assert cycles == [], f"import cycles: {cycles}"


def test_the_checker_sees_a_planted_upward_import(tmp_path, monkeypatch):
    """The test above can fail: an upward import written into a copy of the tree is found."""
    import shutil

    for package in LAYERS:
        shutil.copytree(ROOT / package, tmp_path / package)
    planted = tmp_path / "jaxstl" / "planted.py"
    planted.write_text("def f():\n    from agents import sac\n    return sac\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    graph = _modules()
    assert "agents.sac" in graph["jaxstl.planted"]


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
