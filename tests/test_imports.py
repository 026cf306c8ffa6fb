"""The project's import graph (read with ast, every import: module-level, lazy, TYPE_CHECKING):
no cycle among its modules, and the layers point one way (follow -> experiments -> services -> shared)."""
import ast
import functools
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LAYERS = ("follow", "experiments", "services", "shared")  # each may import only those after it


def _modules(root: Path) -> dict[str, Path]:
    mods = {}
    for layer in LAYERS:
        for path in (root / layer).rglob("*.py"):
            parts = path.relative_to(root).with_suffix("").parts
            mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


@functools.cache  # the repo's graph is read once for the tests below (they only read it)
def import_graph(root: Path = REPO) -> dict[str, set[str]]:
    """Module -> the project modules it imports anywhere in its text (a package's
    ``from p import m`` counts as importing ``p.m`` when that is a module)."""
    mods = _modules(root)

    def known(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(known(alias.name) for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                targets.update(known(f"{base}.{alias.name}") if f"{base}.{alias.name}" in mods else known(base)
                               for alias in node.names)
        graph[name] = {t for t in targets if t and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_cycles_finds_a_cycle_and_only_cycles():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_import_graph_reads_lazy_and_relative_imports(tmp_path):
    (tmp_path / "shared" / "bus").mkdir(parents=True)
    (tmp_path / "shared" / "__init__.py").write_text("")
    (tmp_path / "shared" / "bus" / "__init__.py").write_text("from .frames import x\n")
    (tmp_path / "shared" / "bus" / "frames.py").write_text("def f():\n    from shared.bus import session\n")
    (tmp_path / "shared" / "bus" / "session.py").write_text("import shared.bus.frames\n")
    for layer in LAYERS[:3]:
        (tmp_path / layer).mkdir()
    graph = import_graph(tmp_path)
    assert graph["shared.bus"] == {"shared.bus.frames"}
    assert graph["shared.bus.frames"] == {"shared.bus.session"}
    assert cycles(graph) == [["shared.bus.frames", "shared.bus.session"]]


def test_no_import_cycle_among_the_project_modules():
    graph = import_graph()
    assert len(graph) > 100, "the project's modules were not found"
    assert cycles(graph) == []


def test_layers_point_one_way():
    wrong = [(name, target) for name, targets in import_graph().items() for target in targets
             if LAYERS.index(target.split(".")[0]) < LAYERS.index(name.split(".")[0])]
    assert wrong == []
