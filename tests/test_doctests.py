"""The docstring examples of the public combinators run and say what they show.

Cost terms and :func:`ngik_jax.compose` (``ngik_jax.costs``), task functions
(``ngik_jax.tasks``), the world helpers (``ngik_jax.world``), robot loading
(``ngik_jax.robot``, ``ngik_jax.loading``), the shipped example arm (``ngik_jax.robots``), and the
roadmap and planner basics (``roadmap.graph``, ``roadmap.planner``). The
examples use the shipped two-link arm (``nj.robots.two_link_arm()``), so the
whole module runs in seconds (no iCub compile).
"""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = {  # module: the fewest examples it must hold (so a lost docstring shows)
    "ngik_jax.costs": 9,
    "ngik_jax.tasks": 7,
    "ngik_jax.world": 2,
    "ngik_jax.robot": 2,
    "ngik_jax.loading": 1,
    "ngik_jax.robots": 1,
    "ngik_jax.polish": 1,
    "roadmap.graph": 6,
    "roadmap.planner": 1,
    "roadmap.world_keys": 1,
    "roadmap.quality": 2,
}
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


@pytest.mark.parametrize("name", list(MODULES))
def test_docstring_examples(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    report: list[str] = []
    examples = 0
    for test in finder.find(module, name):
        if not test.examples:
            continue
        examples += 1
        runner.run(test, out=report.append)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, "".join(report)
    assert examples >= MODULES[name], f"{name}: {examples} docstrings with examples, expected {MODULES[name]}"


COMBINATORS = [
    (
        "ngik_jax.costs",
        ["term", "compose", "Cost", "home_posture", "collision", "position", "orientation", "pointing", "repel"],
    ),
    ("ngik_jax.tasks", ["task", "position", "rotation", "distance", "angle", "motor", "concat"]),
    ("ngik_jax.world", ["default_world", "move"]),
    ("ngik_jax.robot", ["load_robot", "Robot"]),
    ("ngik_jax.robots", ["two_link_arm"]),
    ("roadmap.graph", ["Roadmap"]),
    ("roadmap.planner", ["Planner"]),
    ("roadmap.world_keys", ["world_key_from_arrays"]),
]


@pytest.mark.parametrize("name,public", COMBINATORS, ids=[m for m, _ in COMBINATORS])
def test_every_public_combinator_has_an_example(name, public):
    module = importlib.import_module(name)
    missing = [p for p in public if ">>>" not in (getattr(module, p).__doc__ or "")]
    assert not missing, f"{name}: no example in {missing}"
