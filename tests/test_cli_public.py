"""``trm`` is argparse and printing: its commands call only the library's public functions (issue 25).

Read from ``roadmap/cli.py``'s syntax tree, without running it: every name it
imports from ``roadmap`` or ``ngik_jax`` is public (in its module's
``__all__``, or a public module of the package), every attribute it reads of
such a module is in that module's ``__all__``, and it reads no ``_private``
attribute of anything.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import roadmap.cli

OURS = ("roadmap", "ngik_jax")


def _tree() -> ast.Module:
    return ast.parse(Path(roadmap.cli.__file__).read_text())


def _public(module: str, name: str) -> bool:
    """``from module import name`` takes a public name: in ``__all__``, or a public submodule."""
    if name.startswith("_"):
        return False
    mod = importlib.import_module(module)
    if name in getattr(mod, "__all__", ()):
        return True
    if hasattr(mod, "__path__"):  # a package: its public modules
        try:
            importlib.import_module(f"{module}.{name}")
        except ImportError:
            return False
        return True
    return False


def _imports(tree: ast.Module) -> tuple[list[tuple[str, str, int]], dict[str, str]]:
    """Every ``(module, name, line)`` cli.py imports from the library, and the names bound to library modules."""
    found, modules = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in OURS:
            assert node.level == 0, f"line {node.lineno}: a relative import"
            for alias in node.names:
                found.append((node.module, alias.name, node.lineno))
                full = f"{node.module}.{alias.name}"
                try:
                    importlib.import_module(full)
                    modules[alias.asname or alias.name] = full
                except ImportError:
                    pass
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in OURS:
                    found.append((alias.name, "", node.lineno))
                    bound = alias.asname or alias.name.split(".")[0]
                    modules[bound] = alias.name if alias.asname else bound
    return found, modules


def test_cli_imports_only_public_library_names():
    found, _ = _imports(_tree())
    assert found, "cli.py imports nothing from the library?"
    bad = [f"line {line}: from {mod} import {name}" for mod, name, line in found if name and not _public(mod, name)]
    bad += [
        f"line {line}: import {mod}"
        for mod, name, line in found
        if not name and any(part.startswith("_") for part in mod.split("."))
    ]
    assert not bad, "cli.py uses private library names:\n" + "\n".join(bad)


def test_cli_reads_only_public_attributes_of_library_modules():
    tree = _tree()
    _, modules = _imports(tree)
    bad = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        if node.attr.startswith("_") and not (node.attr.startswith("__") and node.attr.endswith("__")):
            bad.append(f"line {node.lineno}: .{node.attr}")
        if isinstance(node.value, ast.Name) and node.value.id in modules:
            mod = importlib.import_module(modules[node.value.id])
            if node.attr not in getattr(mod, "__all__", ()) and not _public(modules[node.value.id], node.attr):
                bad.append(
                    f"line {node.lineno}: {node.value.id}.{node.attr} is not in {modules[node.value.id]}.__all__"
                )
    assert not bad, "cli.py reads private names:\n" + "\n".join(bad)


def test_cli_defines_no_library_work():
    """The commands are argparse and printing: cli.py stays small (the issue's bound)."""
    lines = Path(roadmap.cli.__file__).read_text().count("\n")
    assert lines < 400, f"cli.py has {lines} lines"
