"""The shape of the package (docs/architecture.md): what the agent stack may import from the
simulator, how large a module or a function may grow, and no pointers to documents a reader of
the repository does not have."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "dipp"
AGENT_STACK = ("mapping", "graph", "planning", "agents", "model")
# the simulator types the agent stack may name: the scene it is in (and its rooms), the episode it runs
SIM_TYPES = {"dipp.sim.scene", "dipp.sim.rooms", "dipp.sim.episodes"}
MAX_MODULE_LINES = 700
MAX_FUNCTION_LINES = 80


def _modules(folder: Path = PACKAGE):
    return sorted(folder.rglob("*.py"))


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in the file, at any depth (deferred imports count too)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def sim_imports_of_the_agent_stack() -> list[str]:
    bad = []
    for stage in AGENT_STACK:
        for path in _modules(PACKAGE / stage):
            for line, mod in _imports(path):
                if (mod == "dipp.sim" or mod.startswith("dipp.sim.")) and mod not in SIM_TYPES:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    return bad


def size_offenders() -> list[str]:
    bad = []
    for path in _modules():
        text = path.read_text()
        n = text.count("\n")
        if n > MAX_MODULE_LINES:
            bad.append(f"{path.relative_to(ROOT)}: {n} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {length} lines")
    return bad


def test_the_agent_stack_sees_the_simulator_only_through_scenes_and_episodes():
    assert sim_imports_of_the_agent_stack() == []


def test_geometry_imports_nothing_above_it():
    for path in _modules(PACKAGE / "geometry"):
        assert [m for _, m in _imports(path) if m.startswith("dipp.")] == [], path


def test_no_module_or_function_too_long():
    assert size_offenders() == []


def test_the_walk_finds_what_it_looks_for(tmp_path):
    """The checks above could pass by finding nothing: they do find a deferred import and a long function."""
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from dipp.sim.world import load_world\n" + "    x = 1\n" * 90)
    assert (3, "dipp.sim.world") not in _imports(f) and (2, "dipp.sim.world") in _imports(f)
    node = ast.parse(f.read_text()).body[0]
    assert node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES


def test_no_pointer_to_documents_outside_the_repository():
    pattern = re.compile(r"issue [0-9]|DESIGN\.md")
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "docs").rglob("*.md"), ROOT / "README.md"]
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in files for i, line in enumerate(p.read_text().splitlines(), 1)
            if pattern.search(line)]
    assert hits == []


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    """Module -> the package's modules it imports, at any depth: an import deferred into a function
    is still a dependency of the design, so it counts. ``from a import b`` is an edge to module a.b
    where that is a module, else to a."""
    paths = {_module_name(p, root): p for p in _modules(root)}

    def known(name: str) -> str | None:
        while name and name not in paths:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets |= {known(a.name) for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                targets |= {known(f"{base}.{a.name}") for a in node.names}
        graph[name] = targets - {None, name}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The cycles (a -> ... -> a) a depth-first walk of the graph closes."""
    cycles, finished, path = [], set(), []

    def visit(node: str) -> None:
        path.append(node)
        for nxt in sorted(graph[node]):
            if nxt in path:
                cycles.append(path[path.index(nxt):] + [nxt])
            elif nxt not in finished:
                visit(nxt)
        path.pop()
        finished.add(node)

    for node in sorted(graph):
        if node not in finished:
            visit(node)
    return cycles


def test_imports_run_one_way():
    assert import_cycles(import_graph()) == []


def test_the_cycle_check_finds_a_deferred_import_back(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.sub import b\n")
    (pkg / "sub" / "b.py").write_text("from . import c\n")
    (pkg / "sub" / "c.py").write_text("def f():\n    import pkg.a\n")
    graph = import_graph(pkg)
    assert graph["pkg.a"] == {"pkg.sub.b"} and graph["pkg.sub.b"] == {"pkg.sub.c"}
    assert import_cycles(graph) == [["pkg.a", "pkg.sub.b", "pkg.sub.c", "pkg.a"]]
    (pkg / "sub" / "c.py").write_text("import pkg.sub\n")
    assert import_cycles(import_graph(pkg)) == []
