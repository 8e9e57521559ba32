"""What code a stage runs: the package's import graph, read from the source, and a code
version derived from it (docs/design.md, "Artifacts and cache").

A stage's cache key holds ``code_version(stage_module)``: the SHA-256 of the source bytes of
every package module that the stage's module imports, transitively. Imports inside
functions count (the stages import lazily to start fast); imports under
``if TYPE_CHECKING:`` do not (they never run). Importing ``a.b.c`` runs the ``__init__``
of ``a`` and ``a.b`` too, so those count as well. Nothing is listed by hand: a change to
any module a stage can run invalidates its entries, and a change elsewhere does not.
"""

from __future__ import annotations

import ast
import hashlib
from functools import cache
from pathlib import Path

PACKAGE = "robust_irl_cli"
ROOT = Path(__file__).resolve().parent.parent


def module_path(name: str) -> Path:
    """The source file of package module ``name`` (``robust_irl_cli.x.y``)."""
    parts = name.split(".")[1:]
    base = ROOT.joinpath(*parts)
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


@cache
def package_modules() -> frozenset[str]:
    """Every module of the package, dotted (packages by their own name)."""
    names = set()
    for p in ROOT.rglob("*.py"):
        rel = p.relative_to(ROOT).with_suffix("").parts
        if rel[-1] == "__init__":
            rel = rel[:-1]
        names.add(".".join((PACKAGE, *rel)))
    return frozenset(names)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.AST):
    """Import statements anywhere in ``tree`` except the bodies of ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _with_parents(name: str) -> set[str]:
    """``a.b.c`` -> {``a``, ``a.b``, ``a.b.c``} (importing a module runs its packages' init)."""
    parts = name.split(".")
    return {".".join(parts[:i]) for i in range(1, len(parts) + 1)}


def _resolve(module: str, node: ast.ImportFrom) -> str:
    """The absolute module an ``ImportFrom`` in ``module`` names."""
    if not node.level:
        return node.module or ""
    is_package = module_path(module).name == "__init__.py"
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


@cache
def imports_of(module: str) -> frozenset[str]:
    """The package modules ``module`` imports directly (see the module docstring).

    A module named in an import statement counts, and so do the packages above it, except
    ``module``'s own packages: they are already running when it is imported (an edge to them
    would make every package that re-exports its submodules a cycle). A module that names
    its own package explicitly (``from . import name``) does get that edge."""
    tree = ast.parse(module_path(module).read_bytes(), filename=str(module_path(module)))
    known = package_modules()
    own = _with_parents(module)
    found: set[str] = set()
    for node in _import_nodes(tree):
        if isinstance(node, ast.Import):
            named = [alias.name for alias in node.names]
        else:
            target = _resolve(module, node)
            named = [target] + [f"{target}.{alias.name}" for alias in node.names]
            named = [target] + [n for n in named[1:] if n in known]
        for name in named:
            found |= {name} & known
            found |= (_with_parents(name) - own - {name}) & known
    found.discard(module)
    return frozenset(found)


def import_graph() -> dict[str, frozenset[str]]:
    """``{module: the package modules it imports}`` over the whole package."""
    return {m: imports_of(m) for m in sorted(package_modules())}


def dependencies(module: str) -> list[str]:
    """``module`` and every package module that importing it runs, transitively: what it
    imports and the packages above each of those (sorted)."""
    known = package_modules()
    seen = _with_parents(module) & known
    todo = list(seen)
    while todo:
        current = todo.pop()
        for dep in imports_of(current):
            for m in _with_parents(dep) & known:
                if m not in seen:
                    seen.add(m)
                    todo.append(m)
    return sorted(seen)


@cache
def code_version(module: str) -> str:
    """A version of the code ``module`` runs: a hash of its dependencies' names and bytes."""
    h = hashlib.sha256()
    for dep in dependencies(module):
        h.update(dep.encode() + b"\0" + module_path(dep).read_bytes() + b"\0")
    return h.hexdigest()[:16]
