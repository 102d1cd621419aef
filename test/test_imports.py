"""The package's layers: no module imports its importer (no import cycle), at module level or inside a
function; ros/ and the engine never import the command line. Read from the source with ast."""
from __future__ import annotations

import ast

from ros_helpers import ROOT

PACKAGE = ROOT / "atom_previz"


def _modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if "node_modules" in path.parts:
            continue
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = (ast.parse(path.read_text()), path.name == "__init__.py")
    return out


def import_graph() -> dict[str, set[str]]:
    """module -> the package's modules it imports anywhere in its body (functions included)."""
    mods = _modules()
    graph = {}
    for name, (tree, is_pkg) in mods.items():
        package = name if is_pkg else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[:len(base) - node.level + 1]
                    base = ".".join(base + ([node.module] if node.module else []))
                else:
                    base = node.module
                # `from pkg import sub` imports the submodule sub; `from mod import name` imports mod
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            edges |= {t for t in targets if t in mods and t != name}
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_imports_inside_functions():
    g = import_graph()
    assert "atom_previz.ros.node" in g["atom_previz.commands.sim"]  # imported inside run()
    assert "atom_previz.study.sweep" in g["atom_previz.study.study"]  # `from . import sweep as sw`
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_its_importer():
    assert cycles(import_graph()) == []


def test_only_entry_points_import_the_command_line():
    g = import_graph()
    # cli imports each command (importlib, by name): a command importing cli back would be a cycle
    assert [name for name, edges in g.items() if "atom_previz.cli" in edges] == ["atom_previz.__main__"]
    for name, edges in g.items():
        if name.startswith(("atom_previz.ros", "atom_previz.record", "atom_previz.engine", "atom_previz.study",
                            "atom_previz.control", "atom_previz.bench")):
            assert not {e for e in edges if e == "atom_previz.cli" or e.startswith("atom_previz.commands")}, name


# the one-way package graph (docs/architecture.md, "Layers"): a package imports only from lower layers
LAYERS = {"engine": 0, "topics": 0, "console": 0, "<root>": 0,
          "control": 1, "study": 1, "bench": 1,
          "record": 2,
          "ros": 3,
          "commands": 4, "cli": 5, "__main__": 6}


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "<root>"


def test_packages_import_one_way_only_at_module_and_function_level():
    wrong = sorted(f"{a} -> {b}" for a, edges in import_graph().items() for b in edges
                   if _package(a) != _package(b) and LAYERS[_package(b)] >= LAYERS[_package(a)])
    assert wrong == []
    assert set(LAYERS) >= {_package(m) for m in import_graph()}  # every package has its layer


def test_no_module_imports_a_private_name_of_another_package():
    wrong = []
    for name, (tree, _) in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").startswith("atom_previz"):
                if _package(node.module) != _package(name):
                    wrong += [f"{name}: {node.module}.{a.name}" for a in node.names
                              if a.name.startswith("_") and not a.name.endswith("__")]
    assert wrong == []


def test_importing_the_engine_changes_nothing_on_disk(tmp_path):
    """Cache housekeeping is an entry point's explicit call (jit.prepare_cache), not an import's side effect."""
    import subprocess
    import sys

    code = ("import atom_previz.engine, atom_previz.engine.world, atom_previz.engine.jit as j; "
            "print(bool(j._PREPARED))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == "False", r.stderr
