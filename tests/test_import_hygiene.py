"""Import hygiene of liptorch/, read from the source (AST), nothing imported:

* no private name crosses a module boundary: ``from x import _y`` (or ``x._y`` on an imported
  liptorch module) where x is another module — a name used outside its module is public and
  documented, or the code lives where it is used; nor ``obj._y`` on another object than
  ``self``/``cls`` where ``_y`` is an attribute some *other* liptorch module sets on ``self``
  (another module's private state, e.g. a model's cache written from outside).  Private
  attributes of third-party objects (pyrender's buffers) are not liptorch's to name;
* no import cycle among liptorch modules.  Module-level imports are edges, and so are the imports
  inside functions: a lazy import only moves the circle's cost to run time (the two modules still
  need each other, and which one may change without the other is no longer clear), so a cycle
  through a function-level import fails too.  Not edges: imports under ``if TYPE_CHECKING:`` and
  a package's implicit import when one of its submodules is imported (Python runs
  ``pkg/__init__`` first; an ``__init__`` that re-exports its submodules is not a circle).

The scanner is probed below on small synthetic trees (a private import, a lazy cycle) so that
these tests can fail.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "liptorch"

#: Known offenders in files other sessions own at the time of writing (the stimulus-set files,
#: being moved to liptorch.stimuli, and liptorch/animation).  Each entry is (importing module,
#: imported module, name) for private names and a frozenset of modules for a cycle.  The lead
#: empties these at merge; nothing may be added.
ALLOWED_PRIVATE: set[tuple[str, str, str]] = set()
ALLOWED_CYCLES: set[frozenset[str]] = set()


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.Module):
    """Every import statement outside ``if TYPE_CHECKING:`` blocks, with whether it is at module level."""
    out = []

    def walk(node, top):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for sub in child.orelse:
                    walk(ast.Module(body=[sub], type_ignores=[]), top)
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                out.append((child, top))
            inner = top and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda,
                                                    ast.ClassDef))
            walk(child, inner if not isinstance(child, ast.ClassDef) else top)

    walk(tree, True)
    return out


def scan(root: Path):
    """(modules, edges {module: {imported module}}, private uses [(module, target, name, line)])."""
    files = {_module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    edges: dict[str, set[str]] = {m: set() for m in files}
    private: list[tuple[str, str, str, int]] = []
    for mod, path in files.items():
        pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        aliases: dict[str, str] = {}  # local name -> liptorch module it is bound to
        for node, _top in _imports(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in files:
                        edges[mod].add(a.name)
                        if a.asname:
                            aliases[a.asname] = a.name
                continue
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target not in files:
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                if sub in files:  # a submodule
                    edges[mod].add(sub)
                    aliases[a.asname or a.name] = sub
                    continue
                edges[mod].add(target)
                if a.name.startswith("_") and not a.name.startswith("__") and target != mod:
                    private.append((mod, target, a.name, node.lineno))
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__") and aliases[node.value.id] != mod):
                private.append((mod, aliases[node.value.id], node.attr, node.lineno))
    private += _foreign_attributes(files)
    for mod in edges:
        edges[mod].discard(mod)
    return files, edges, private


def _foreign_attributes(files: dict[str, Path]) -> list[tuple[str, str, str, int]]:
    """``obj._y`` (obj not self/cls) in a module that never sets ``self._y`` itself, where another
    module does: (module, the module that owns ``_y``, name, line)."""
    trees = {m: ast.parse(p.read_text(encoding="utf-8")) for m, p in files.items()}
    owners: dict[str, set[str]] = {}
    for mod, tree in trees.items():
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
                    and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")
                    and node.attr.startswith("_") and not node.attr.startswith("__")):
                owners.setdefault(node.attr, set()).add(mod)
    out = []
    for mod, tree in trees.items():
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr in owners
                    and mod not in owners[node.attr]
                    and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))):
                out.append((mod, "|".join(sorted(owners[node.attr])), node.attr, node.lineno))
    return out


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:  # recursion depth is bounded by the ~150 modules
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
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

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_no_private_name_crosses_a_module():
    _files, _edges, private = scan(ROOT)
    bad = [f"{m}:{line} uses {t}.{n}" for m, t, n, line in private if (m, t, n) not in ALLOWED_PRIVATE]
    assert not bad, "private names imported from another module:\n" + "\n".join(bad)


def test_no_import_cycle():
    _files, edges, _private = scan(ROOT)
    bad = [c for c in cycles(edges) if frozenset(c) not in ALLOWED_CYCLES]
    assert not bad, "import cycles among liptorch modules:\n" + "\n".join(" <-> ".join(c) for c in bad)


def test_allow_lists_name_real_offenders():
    """An allow-list entry that no longer offends must go (the lists only shrink)."""
    _files, edges, private = scan(ROOT)
    found = {(m, t, n) for m, t, n, _ in private}
    assert ALLOWED_PRIVATE <= found, ALLOWED_PRIVATE - found
    assert ALLOWED_CYCLES <= {frozenset(c) for c in cycles(edges)}


# ---- the scanner itself can fail ------------------------------------------------------------

def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


def test_scanner_finds_private_imports_and_attributes(tmp_path):
    root = _tree(tmp_path, {
        "__init__.py": "",
        "a/__init__.py": "",
        "a/x.py": "_hidden = 1\nPUBLIC = 2\n",
        "a/y.py": "from .x import _hidden, PUBLIC\n",
        "b.py": "def f():\n    from .a import x\n    return x._hidden\n",
        "c.py": "from .a.x import PUBLIC\nfrom . import b\nb.__name__\n",
        "model.py": "class M:\n    def __init__(self):\n        self._cache = {}\n",
        "user.py": "def f(m, other):\n    m._cache['k'] = 1\n    return other._buffers\n",
    })
    _files, _edges, private = scan(root)
    assert sorted((m, t, n) for m, t, n, _ in private) == [
        ("pkg.a.y", "pkg.a.x", "_hidden"), ("pkg.b", "pkg.a.x", "_hidden"),
        ("pkg.user", "pkg.model", "_cache")]


@pytest.mark.parametrize("lazy", [False, True])
def test_scanner_finds_cycles_module_level_and_lazy(tmp_path, lazy):
    second = "def g():\n    from .a import f\n" if lazy else "from .a import f\n"
    root = _tree(tmp_path, {
        "__init__.py": "from . import a\n",           # a package re-exporting: not a cycle
        "a.py": "from .b import g\ndef f():\n    pass\n",
        "b.py": second,
        "c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .d import h\n",
        "d.py": "from .c import TYPE_CHECKING\n",      # c -> d only under TYPE_CHECKING
    })
    _files, edges, _private = scan(root)
    assert cycles(edges) == [["pkg.a", "pkg.b"]]
