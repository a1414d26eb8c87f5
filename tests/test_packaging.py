"""What ``pip install .`` ships: ``ngik_jax`` and ``roadmap`` only, the models inside ``ngik_jax``.

The repository keeps its top-level ``models/`` folder; ``pyproject.toml``
installs it as ``ngik_jax.models``. The package list there is written out, so
this test checks it against the tree: a new subpackage must be added to it.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]


def packages_in(folder: str, name: str) -> set[str]:
    base = ROOT / folder
    return {
        ".".join([name, *p.parent.relative_to(base).parts])
        for p in base.rglob("__init__.py")
        if "__pycache__" not in p.parts
    }


def test_only_ngik_jax_and_roadmap_are_top_level_and_every_package_ships():
    listed = set(CONFIG["packages"])
    assert {p.split(".")[0] for p in listed} == {"ngik_jax", "roadmap"}
    assert CONFIG["package-dir"] == {"ngik_jax.models": "models"}
    tree = packages_in("ngik_jax", "ngik_jax") | packages_in("roadmap", "roadmap")
    tree |= packages_in("models", "ngik_jax.models")
    assert listed == tree


def test_every_model_file_ships_as_package_data():
    data = CONFIG["package-data"]
    shipped = {
        p.relative_to(ROOT / "models")
        for pkg, patterns in data.items()
        for pattern in patterns
        for p in (ROOT / "models" / Path(*pkg.split(".")[2:])).glob(pattern)
    }
    xml = {p for p in shipped if p.suffix == ".xml"}
    assert xml == {p.relative_to(ROOT / "models") for p in (ROOT / "models").rglob("*.xml")}
    assert len(xml) >= 7
    # vendored models ship whole (meshes too), each folder with its license and README
    third_party = ROOT / "models" / "third_party"
    vendored = {p.relative_to(ROOT / "models") for p in third_party.rglob("*") if p.is_file()}
    vendored = {p for p in vendored if "__pycache__" not in p.parts}
    assert vendored <= shipped
    for folder in {p.parts[1] for p in vendored}:
        assert {Path("third_party", folder, "LICENSE"), Path("third_party", folder, "README.md")} <= vendored


def test_the_robots_load_their_models_from_one_package():
    from ngik_jax import robots

    assert robots.models.__name__ in {
        "models",
        "ngik_jax.models",
    }  # source checkout, installed
    assert robots.icub_constants.__name__ == f"{robots.models.__name__}.icub.constants"
    assert Path(robots.models.path(robots.TWO_LINK_ARM)).is_file()
