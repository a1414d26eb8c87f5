"""Lazy package attributes (PEP 562), shared by ``ngik_jax`` and ``roadmap``.

A package writes its public names once, as the imports of its
``if TYPE_CHECKING:`` block (what type checkers and IDEs read)::

    __getattr__, __dir__ = attach(__name__, __file__)

    if TYPE_CHECKING:
        from . import maps                      # a public submodule
        from .graph import Roadmap, RoadmapMeta  # public names and the submodule defining each

:func:`attach` returns the package's ``__getattr__`` and ``__dir__``: a
public name imports its submodule on first use, any other submodule loads as
an attribute (``roadmap.grower``), and ``__all__`` is the block's names. The
block is read (parsed from the package's ``__init__.py``) only when the
first of these is asked for, so importing a package or one of its modules
(``import roadmap.graph``) parses nothing.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable


class Exports:
    """What a package's ``if TYPE_CHECKING:`` block declares public (a plain class: a NamedTuple's
    creation would cost the package's import a quarter of a millisecond)."""

    __slots__ = ("names", "submodules", "all")

    def __init__(self, names: dict[str, tuple[str, str]], submodules: tuple[str, ...]) -> None:
        self.names = names  # public name -> (submodule, its name there)
        self.submodules = submodules  # public submodules
        self.all = sorted({*names, *submodules})  # both: the package's __all__


def read_exports(package: str, init_file: str) -> Exports:
    """The public names of ``package``: the imports of the ``if TYPE_CHECKING:`` block of ``init_file``.

    ``from . import a, b`` (or ``from package import a``) names public
    submodules; ``from .mod import x, y as z`` (or ``from package.mod import
    ...``) public names defined in ``mod`` (``z`` for ``y`` there).
    """
    import ast

    with open(init_file, encoding="utf-8") as f:
        tree = ast.parse(f.read(), init_file)
    names: dict[str, tuple[str, str]] = {}
    submodules: list[str] = []
    blocks = [n for n in tree.body if isinstance(n, ast.If) and ast.unparse(n.test) == "TYPE_CHECKING"]
    for node in (stmt for block in blocks for stmt in block.body):
        if not isinstance(node, ast.ImportFrom):
            raise ImportError(f"{init_file}: the TYPE_CHECKING block holds only 'from ... import' lines")
        module = _relative(package, node)
        for alias in node.names:
            public = alias.asname or alias.name
            if module is None:
                submodules.append(public)
            else:
                names[public] = (module, alias.name)
    return Exports(names, tuple(submodules))


def _relative(package: str, node) -> str | None:
    """The submodule an import reads from, relative to ``package`` (None: the package itself)."""
    module = node.module or ""
    if node.level == 0:
        if module != package and not module.startswith(package + "."):
            raise ImportError(f"{package}: the TYPE_CHECKING block imports from another package, {module!r}")
        module = module[len(package) + 1 :]
    elif node.level != 1:
        raise ImportError(f"{package}: the TYPE_CHECKING block imports from a parent package")
    return module or None


def attach(package: str, init_file: str) -> tuple[Callable, Callable]:
    """``(__getattr__, __dir__)`` for ``package``, whose public names are the TYPE_CHECKING imports of ``init_file``."""
    exports: list[Exports] = []

    def read() -> Exports:
        if not exports:
            exports.append(read_exports(package, init_file))
        return exports[0]

    def __getattr__(name: str):
        from importlib.machinery import PathFinder  # here, not at the top: importing the package stays cheap

        module = sys.modules[package]
        if name == "__all__":
            value = read().all
        elif not name.startswith("_") and PathFinder.find_spec(f"{package}.{name}", module.__path__):
            return importlib.import_module(f"{package}.{name}")  # a submodule: no need to read the block
        elif name in read().names:
            submodule, attr = read().names[name]
            parent = importlib.import_module(f"{package}.{submodule}")
            try:
                value = getattr(parent, attr)
            except AttributeError:  # from .folder import module: a module not imported yet
                value = importlib.import_module(f"{package}.{submodule}.{attr}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        vars(module)[name] = value  # later lookups skip this hook
        return value

    def __dir__() -> list[str]:
        import pkgutil

        module = sys.modules[package]
        found = {m.name for m in pkgutil.iter_modules(module.__path__) if not m.name.startswith("_")}
        return sorted(set(vars(module)) | set(read().all) | found)

    return __getattr__, __dir__
