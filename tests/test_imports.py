"""The package's layering, read from its source: no import circle, no core module importing the
pictures, no kernel importing the host, no module taking another's private names. Every import
counts, at the top of a module or inside a function."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# installed name -> folder (pyproject.toml's package-dir)
FOLDERS = {"oclwarp": ROOT / "oclwarp", "oclwarp.kernels": ROOT / "kernels", "oclwarp.viz": ROOT / "viz"}


def _modules() -> dict:
    """{module name: its source file} of every module of the package."""
    out = {}
    for pkg, folder in FOLDERS.items():
        for f in folder.rglob("*.py"):
            rel = f.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([pkg] + parts)] = f
    return out


def _imports(name: str, path: Path, modules: dict) -> list:
    """(imported module, names taken from it) of each import statement of the module."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, ()) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names = tuple(a.name for a in node.names)
            # `from pkg import module` imports the module
            subs = [f"{base}.{n}" for n in names if f"{base}.{n}" in modules]
            out += [(s, ()) for s in subs] or [(base, names)]
    return [(m, n) for m, n in out if m in modules]


def import_graph() -> tuple[dict, list]:
    modules = _modules()
    graph, private = {}, []
    for name, path in modules.items():
        deps = _imports(name, path, modules)
        graph[name] = {m for m, _ in deps if m != name}
        private += [(name, m, n) for m, names in deps for n in names if n.startswith("_") and not n.startswith("__")]
    return graph, private


def circles(graph: dict) -> list:
    """Every strongly connected set of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle_anywhere():
    graph, _ = import_graph()
    assert len(graph) > 40  # the walk found the package
    assert circles(graph) == []


def test_the_walk_finds_a_circle_where_there_is_one():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_layers_point_one_way():
    graph, _ = import_graph()
    viz = {m for m in graph if m.startswith("oclwarp.viz")}
    kernels = {m for m in graph if m.startswith("oclwarp.kernels")}
    cli = {m for m in graph if m.startswith("oclwarp.cli")} | {"oclwarp.__main__"}
    core = set(graph) - viz - kernels - cli
    assert not [(m, d) for m in core for d in graph[m] if d in viz | cli]  # the core draws nothing, parses no flags
    assert not [(m, d) for m in kernels for d in graph[m] if d not in kernels]  # kernels: Warp only
    reference = {m for m in core if m.startswith("oclwarp.reference")}
    engine_side = {"oclwarp.engine", "oclwarp.simulate", "oclwarp.layouts", "oclwarp.prepare"}
    assert not [(m, d) for m in reference for d in graph[m] if d in engine_side or d in kernels]


def test_no_module_takes_another_modules_private_names():
    _, private = import_graph()
    assert private == []
