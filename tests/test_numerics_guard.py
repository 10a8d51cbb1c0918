"""The code that decides an episode uses no CPU-dependent numerics (see slim_envs/numerics.py).

numpy's ``@``/``dot``/``einsum``/``linalg`` go to OpenBLAS, whose kernels depend on the CPU, and numpy's
transcendental functions dispatch to SIMD variants by CPU features. The simulation loop, controller,
tasks, experts and conditions must use slim_envs.numerics, ``math`` or MuJoCo's functions instead.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "slim_envs"
SIM_PATH = sorted([*ROOT.glob("robot/*.py"), *ROOT.glob("tasks/*.py"), *ROOT.glob("experts/*.py"),
                   *ROOT.glob("conditions/*.py"), ROOT / "env.py", ROOT / "arena.py", ROOT / "props.py",
                   ROOT / "scene.py", ROOT / "evaluation" / "trace.py",
                   ROOT / "numerics.py", ROOT / "policies" / "builtin.py"])
FORBIDDEN_NP = {"dot", "vdot", "matmul", "einsum", "inner", "outer", "tensordot", "kron", "linalg",
                "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh",
                "exp", "expm1", "log", "log1p", "log2", "log10", "power", "hypot", "cbrt"}


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.BinOp, ast.AugAssign)) and isinstance(node.op, ast.MatMult):
            found.append(f"{path.name}:{node.lineno}: the @ operator (BLAS)")
        elif isinstance(node, ast.Attribute):
            if isinstance(node.value, ast.Name) and node.value.id in ("np", "numpy") and node.attr in FORBIDDEN_NP:
                found.append(f"{path.name}:{node.lineno}: np.{node.attr}")
            elif node.attr == "dot" and not (isinstance(node.value, ast.Name) and node.value.id == "numerics"):
                found.append(f"{path.name}:{node.lineno}: .dot() (BLAS)")
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) else [])
            if any(n and (n.startswith("scipy") or n.startswith("numpy.linalg")) for n in names):
                found.append(f"{path.name}:{node.lineno}: imports {names}")
    return found


def test_the_guard_catches_what_it_forbids(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import numpy as np\nx = np.linalg.norm(v)\ny = a @ b\nz = np.cos(t)\nw = a.dot(b)\n")
    assert len(_violations(bad)) == 4


@pytest.mark.parametrize("path", SIM_PATH, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_cpu_dependent_numerics_in_the_simulation_path(path):
    assert _violations(path) == []
