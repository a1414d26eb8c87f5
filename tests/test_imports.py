"""Importing the library has no side effects, and its host-only modules need no JAX.

Each check runs in a fresh interpreter (this one has JAX loaded already), with
the compilation-cache variables the test suite exports removed, so that what
is seen is what a user's ``import`` does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import ngik_jax
import roadmap

ROOT = Path(__file__).resolve().parents[1]
_VARS = ("MUJOCO_GL", "PJRT_NPROC", "NPROC", "XLA_FLAGS", "JAX_NUM_CPU_DEVICES")


def fresh(code: str) -> dict:
    """Run ``code`` in a new interpreter; it prints one JSON line, returned."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") and k not in _VARS}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_host_only_modules_import_without_jax():
    out = fresh(
        "import json, sys\n"
        "import roadmap.graph, roadmap.validate, roadmap.io, roadmap.planner, roadmap.trajectory\n"
        "import roadmap.plot, roadmap.render\n"
        "import ngik_jax.errors\n"
        "print(json.dumps(sorted(m for m in ('jax', 'jaxlib', 'mujoco.mjx') if m in sys.modules)))"
    )
    assert out == []


def test_import_changes_no_process_wide_setting():
    out = fresh(
        "import json, os, sys\n"
        "before = dict(os.environ)\n"
        "import ngik_jax, roadmap, roadmap.cli, roadmap.render\n"
        "jax_loaded = 'jax' in sys.modules\n"
        "ngik_jax.costs, ngik_jax.Solver, roadmap.Planner  # the lazy names resolve\n"
        "import jax\n"
        "print(json.dumps(dict(jax_loaded=jax_loaded, env=dict(os.environ) == before,\n"
        "    cache=jax.config.jax_compilation_cache_dir)))"
    )
    assert out == {"jax_loaded": False, "env": True, "cache": None}


def test_trm_help_imports_no_jax():
    out = fresh(
        "import contextlib, io, json, sys\n"
        "from roadmap.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as buf:\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(json.dumps(dict(jax='jax' in sys.modules, usage='usage' in buf.getvalue())))"
    )
    assert out == {"jax": False, "usage": True}


def test_enable_compilation_cache_is_explicit(tmp_path):
    out = fresh(
        "import json, ngik_jax, jax\n"
        f"folder = ngik_jax.enable_compilation_cache({str(tmp_path)!r})\n"
        "print(json.dumps([str(folder), jax.config.jax_compilation_cache_dir]))"
    )
    assert out == [str(tmp_path), str(tmp_path)]


def test_every_public_name_resolves():
    for package in (ngik_jax, roadmap):
        for name in package.__all__:
            assert getattr(package, name) is not None, name
        assert set(package.__all__) <= set(dir(package))


def test_moved_modules_keep_their_short_paths():
    """``ngik_jax.contacts`` and ``roadmap.grower`` (before the folders) are the moved modules themselves."""
    import importlib

    moved = {
        "ngik_jax": ("geometry", ["broadphase", "contacts", "convex", "kinematics", "treefk", "_frames", "_mjx"]),
        "roadmap": ("growing", ["grower", "maps", "spec", "settings", "predict", "build", "spec_file"]),
    }
    for package, (folder, names) in moved.items():
        for name in names:
            short = importlib.import_module(f"{package}.{name}")
            assert short is importlib.import_module(f"{package}.{folder}.{name}"), name
            assert short.__name__ == f"{package}.{folder}.{name}"
    out = fresh(
        "import json, sys, ngik_jax.geometry, roadmap.growing; "
        "print(json.dumps(sorted(m for m in ('jax', 'ngik_jax.geometry.contacts', 'roadmap.growing.grower') "
        "if m in sys.modules)))"
    )
    assert out == []  # importing a folder imports none of its modules (nor JAX)
