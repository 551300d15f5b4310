"""The layers import downwards only, and no modules import each other
round a circle (docs/architecture.md): visa and network import no other
package of the project, manna may import visa and network, mannavisa is
the application on top.  Imports inside functions count, and are allowed
for optional third-party dependencies only, never for project modules."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("simtime", "visa", "network", "manna", "mannavisa")
#: what each package may import (besides itself); simtime (virtual time's
#: unit) is below every layer
ALLOWED = {"simtime": set(), "visa": {"simtime"}, "network": {"simtime"}, "manna": {"simtime", "visa", "network"},
           "mannavisa": {"simtime", "visa", "network", "manna"}}


def modules(root: Path) -> dict[str, Path]:
    """Dotted name -> file of every module of the project's packages."""
    out = {}
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def imports(name: str, path: Path, known: dict) -> list[tuple[str, int, bool]]:
    """(imported project module, line, inside a function) of one module;
    `from P import x` counts as P.x where that is a module, else P."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    out = []

    def visit(node, in_func):
        for child in ast.iter_child_nodes(node):
            func = in_func or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                for a in child.names:
                    target = a.name
                    while target and target not in known:
                        target = target.rpartition(".")[0]
                    if target:
                        out.append((target, child.lineno, in_func))
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = name.split(".") if is_pkg else name.split(".")[:-1]
                    base = base[:len(base) - (child.level - 1)]
                    mod = ".".join(base + ([child.module] if child.module else []))
                else:
                    mod = child.module or ""
                for a in child.names:
                    sub = f"{mod}.{a.name}"
                    if sub in known:
                        out.append((sub, child.lineno, in_func))
                    elif mod in known:
                        out.append((mod, child.lineno, in_func))
            visit(child, func)
    visit(tree, False)
    return out


def problems(root: Path) -> list[str]:
    known = modules(root)
    graph = {m: set() for m in known}
    bad = []
    for m, path in known.items():
        top = m.split(".")[0]
        for target, line, in_func in imports(m, path, known):
            where = f"{path.relative_to(root)}:{line}"
            ttop = target.split(".")[0]
            if ttop != top and ttop not in ALLOWED[top]:
                bad.append(f"{where}: {m} imports {target}, against the layers")
            if in_func:
                bad.append(f"{where}: {m} imports {target} inside a function")
            if target != m:
                graph[m].add(target)
    bad += [f"import cycle: {' -> '.join(c)}" for c in cycles(graph)]
    return bad


def cycles(graph: dict[str, set]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan),
    each as a closed path."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strong(w)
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
                out.append(sorted(comp) + [sorted(comp)[0]])

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def test_layers_import_downwards_without_cycles():
    found = problems(ROOT)
    assert found == [], "\n".join(found)


def _tree(tmp_path, files: dict) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    return tmp_path


@pytest.mark.parametrize("files, expect", [
    ({"visa/a.py": "from manna import b\n", "manna/b.py": ""}, "against the layers"),
    ({"network/a.py": "import mannavisa.c\n", "mannavisa/c.py": ""}, "against the layers"),
    ({"manna/a.py": "def f():\n    from visa import k\n", "visa/k.py": ""}, "inside a function"),
    ({"manna/a.py": "from . import b\n", "manna/b.py": "from .a import x\n"}, "import cycle"),
    ({"visa/fast/a.py": "from ..b import y\n", "visa/b.py": "from .c import z\n",
      "visa/c.py": "from visa.fast import a\n", "visa/fast/__init__.py": ""}, "import cycle"),
])
def test_the_check_catches_what_it_guards_against(tmp_path, files, expect):
    """A planted violation of each kind is reported (the check can fail)."""
    found = problems(_tree(tmp_path, files))
    assert any(expect in p for p in found), found


def test_optional_imports_inside_functions_are_allowed(tmp_path):
    root = _tree(tmp_path, {"mannavisa/ch.py": "def f():\n    import matplotlib\n",
                            "manna/ok.py": "from visa import k\nfrom . import mm\n",
                            "visa/k.py": "", "manna/mm.py": ""})
    assert problems(root) == []
