"""The house: arrows between the package's modules point one way, and no module is a hall.

Every import counts, a lazy one inside a function included: a circle that a lazy import keeps
from failing at import time is a circle all the same.
"""

import ast
from pathlib import Path

HOST = Path(__file__).resolve().parents[2] / "host"
#: a module may be longer than this only if its docstring says why it reads better whole
MAX_LINES = 500
WHOLE = "reads better whole"


def modules() -> dict[str, Path]:
    out = {}
    for f in sorted((HOST / "tensegrity").rglob("*.py")):
        parts = f.relative_to(HOST).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The package's modules that `name` imports anywhere in its code."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            targets = [module] + [f"{module}.{a.name}" for a in node.names]
        else:
            continue
        found |= {t for t in targets if t in known and t != name}
    return found


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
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
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_finder_sees_a_circle_through_a_lazy_import(tmp_path):
    pkg = tmp_path / "tensegrity"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("def f():\n    from .a import x\n")
    known = {"tensegrity": pkg / "__init__.py", "tensegrity.a": pkg / "a.py"}
    known["tensegrity.b"] = pkg / "b.py"
    graph = {m: imports(m, p, known) for m, p in known.items()}
    assert cycles(graph) == [["tensegrity.a", "tensegrity.b"]]


def test_no_import_circle_among_the_package_s_modules():
    known = modules()
    graph = {m: imports(m, p, known) for m, p in known.items()}
    assert cycles(graph) == []


def test_no_module_is_a_hall():
    long = {}
    for name, path in modules().items():
        text = path.read_text(encoding="utf-8")
        n = text.count("\n")
        doc = ast.get_docstring(ast.parse(text)) or ""
        if n > MAX_LINES and WHOLE not in " ".join(doc.split()):
            long[name] = n
    assert long == {}, f"over {MAX_LINES} lines without saying why they {WHOLE}: {long}"
