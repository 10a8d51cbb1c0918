"""slim_envs has no import cycles, function-local imports included (they do not hide a cycle, they only
delay it): every module is parsed with ``ast`` and each ``import`` / ``from ... import`` of a slim_envs
module becomes an edge."""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "slim_envs"


def module_names(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every .py under the package directory ``root``."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(name: str, modules) -> str | None:
    """The module ``name`` refers to: itself, or the longest prefix that is a module
    (``slim_envs.protocol.check_name`` -> ``slim_envs.protocol``)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(root: Path) -> dict[str, dict[str, int]]:
    """module -> {imported module of the package: line of the first such import}, from every import
    statement anywhere in the file (module level, function bodies, conditionals)."""
    modules = module_names(root)
    graph: dict[str, dict[str, int]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:   # relative: from . import x / from ..a import b
                    anchor = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                # ``from pkg import sub`` depends on the module pkg.sub when there is one, else on pkg
                # (a parent package is imported before any of its modules in every case: not an edge)
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                           for alias in node.names]
            else:
                continue
            for target in targets:
                resolved = _resolve(target, modules)
                if resolved and resolved != name:
                    edges.setdefault(resolved, node.lineno)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, dict[str, int]]) -> list[str] | None:
    """One cycle as [a, b, ..., a], or None (depth-first search, colours white/grey/black)."""
    state: dict[str, int] = {}   # 1: on the current path, 2: done
    for start in sorted(graph):
        if state.get(start):
            continue
        path, stack = [start], [iter(sorted(graph[start]))]
        state[start] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph.get(nxt, {}))))
    return None


def describe(graph, cycle: list[str]) -> str:
    return "\n".join(f"  {a} (line {graph[a][b]}) -> {b}" for a, b in zip(cycle, cycle[1:]))


def test_slim_envs_has_no_import_cycle():
    graph = import_graph(PACKAGE)
    assert len(graph) > 100 and "slim_envs.tasks.base" in graph["slim_envs.tasks.carrot_in_bowl"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle in slim_envs:\n" + describe(graph, cycle)


def test_a_cycle_is_found_in_a_synthetic_graph():
    assert find_cycle({"a": {"b": 1}, "b": {"c": 1}, "c": {}}) is None
    assert find_cycle({"a": {"b": 1}, "b": {"c": 1}, "c": {"b": 3}}) == ["b", "c", "b"]


def test_a_cycle_through_a_function_local_relative_import_is_found(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.sub import b\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from .. import a\n    return a\n")
    graph = import_graph(pkg)
    assert graph["pkg.sub.b"] == {"pkg.a": 2}
    cycle = find_cycle(graph)
    assert cycle == ["pkg.a", "pkg.sub.b", "pkg.a"], cycle
    assert "pkg.sub.b (line 2) -> pkg.a" in describe(graph, cycle)


def test_every_function_local_import_says_why():
    """An import inside a function is there for start-up cost or an optional dependency, and says so in
    a comment on its line; any other import belongs at the top of the module."""
    unmarked = []
    for name, path in module_names(PACKAGE).items():
        lines = path.read_text().splitlines()
        for fn in ast.walk(ast.parse("\n".join(lines), str(path))):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, (ast.Import, ast.ImportFrom)) and "#" not in lines[node.lineno - 1]:
                        unmarked.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: "
                                        f"{lines[node.lineno - 1].strip()}")
    assert not unmarked, "function-local imports without a comment saying why:\n" + "\n".join(sorted(set(unmarked)))


def folder_of(module: str) -> str:
    """The unit a mutual import is judged between: the first level under the top package
    (``slim_envs.tasks.base`` -> ``slim_envs.tasks``; a top-level module is a unit of its own)."""
    return ".".join(module.split(".")[:2])


def mutual_folder_imports(graph: dict[str, dict[str, int]]) -> list[str]:
    """Every pair of units that import each other, each direction as ``a (line n) -> b``."""
    edges: dict[tuple[str, str], tuple[str, str, int]] = {}
    for a, targets in sorted(graph.items()):
        for b, line in sorted(targets.items()):
            pair = (folder_of(a), folder_of(b))
            if pair[0] != pair[1] and pair[0] != a.split(".")[0]:   # the package root re-exports: not a unit
                edges.setdefault(pair, (a, b, line))
    out = []
    for (fa, fb), (a, b, line) in sorted(edges.items()):
        if fa < fb and (fb, fa) in edges:
            c, d, back = edges[(fb, fa)]
            out.append(f"{fa} <-> {fb}: {a} (line {line}) -> {b}; {c} (line {back}) -> {d}")
    return out


def test_no_two_folders_import_each_other():
    """A one-way street between packages (tasks use conditions' data, never the reverse; the policy
    interface never imports the experts): a mutual import is a cycle waiting for one more import."""
    mutual = mutual_folder_imports(import_graph(PACKAGE))
    assert not mutual, "folders that import each other:\n" + "\n".join(mutual)


def test_a_mutual_folder_import_is_found_in_a_synthetic_graph():
    graph = {"p.a.x": {"p.b.y": 3}, "p.b.y": {}, "p.b.z": {"p.a": 7}, "p.a": {}}
    assert mutual_folder_imports(graph) == ["p.a <-> p.b: p.a.x (line 3) -> p.b.y; p.b.z (line 7) -> p.a"]
    assert mutual_folder_imports({"p.a.x": {"p.b.y": 3}, "p.b.y": {"p.c": 1}}) == []


def test_episode_seeds_are_built_in_the_protocol_alone():
    """The seed derivation lives in slim_envs/protocol.py: everyone else reads an episode's seeds from its
    Episode (``env.episode.seeds``) or asks ``protocol.episode_seeds`` / ``protocol.layout_seed`` & co."""
    needle = "EpisodeSeeds" + "("
    root = PACKAGE.parent
    protocol_file = PACKAGE / "protocol.py"
    found = []
    for folder in ("slim_envs", "slim_policy", "tests", "benchmarks", "scripts"):
        for path in sorted((root / folder).rglob("*.py")):
            if path == protocol_file:
                continue
            for n, line in enumerate(path.read_text().splitlines(), 1):
                if needle in line:
                    found.append(f"{path.relative_to(root)}:{n}: {line.strip()}")
    assert not found, "EpisodeSeeds built outside slim_envs/protocol.py:\n" + "\n".join(found)
