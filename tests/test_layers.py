"""The package's import structure: no import cycles between RAF's modules (at module level or
inside functions), and no private name (``_x``) imported from another package."""

import ast
from pathlib import Path

RAF = Path(__file__).resolve().parents[1] / "raf"


def _imports() -> dict:
    out = {}
    for f in RAF.rglob("*.py"):
        name = ".".join(f.relative_to(RAF.parent).with_suffix("").parts).removesuffix(".__init__")
        out[name] = [n for n in ast.walk(ast.parse(f.read_text())) if isinstance(n, ast.ImportFrom)
                     and n.module and n.module.startswith("raf")]
    return out


def test_no_import_cycles():
    graph = {m: {n.module for n in nodes} for m, nodes in _imports().items()}
    state: dict = {}  # 1: on the current path, 2: done
    cycles = []

    def visit(m, path):
        state[m] = 1
        for d in graph.get(m, ()):
            if state.get(d) == 1:
                cycles.append(path[path.index(d):] + [d])
            elif d not in state:
                visit(d, path + [d])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [m])
    assert not cycles, cycles


def test_no_private_names_across_packages():
    bad = []
    for m, nodes in _imports().items():
        pkg = m.rsplit(".", 1)[0]
        for n in nodes:
            if n.module.rsplit(".", 1)[0] != pkg:
                bad += [f"{m} imports {n.module}.{a.name}" for a in n.names if a.name.startswith("_")]
    assert not bad, bad


def test_the_world_and_the_frame_loop_name_no_solver():
    """The World steps registered solvers and couplings through their contracts: its module, the
    builder and the frame loop name no solver (a new solver is a module and its registration)."""
    import re

    from raf.solvers.registry import SOLVER_CLASSES

    for rel in ("engine/world.py", "engine/build.py", "runner.py", "run/frame.py", "run/fanout.py"):
        text = (RAF / rel).read_text()
        named = [s for s in SOLVER_CLASSES if re.search(rf"['\"]{s}['\"]", text)]
        assert not named, f"raf/{rel} names {named}"
