"""The docs' figures are what ``benchmarks/docs_tables.py`` makes of the committed results.

No JAX and no compile: the script reads JSON and asks git. Where the tree has
no ``benchmarks/`` or ``docs/`` (an installed package) the tests skip; where it
has no git history, the staleness half of the check is skipped by the script.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "docs_tables.py"
RESULTS = ROOT / "benchmarks" / "results"

pytestmark = pytest.mark.skipif(
    not SCRIPT.exists() or not (ROOT / "docs").is_dir(), reason="needs the source tree's benchmarks/ and docs/"
)


@pytest.fixture(scope="module")
def dt():
    spec = importlib.util.spec_from_file_location("benchmarks_docs_tables", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        del sys.modules[spec.name]


def test_docs_figures_are_generated_from_the_results(dt):
    problems = dt.run(ROOT, write=False)
    assert not problems, "\n".join(problems)


def test_every_result_records_commit_device_and_command():
    for path in sorted(RESULTS.glob("*.json")):
        prov = json.loads(path.read_text()).get("provenance")
        assert isinstance(prov, dict), f"{path.name} has no provenance"
        assert {"commit", "device", "command"} <= prov.keys(), path.name
        assert prov["commit"] and prov["device"], path.name


def test_every_declared_source_exists_and_measures_real_paths(dt):
    for t in dt.TABLES.values():
        assert (ROOT / t.doc).exists(), t.name
        for name, paths in t.sources.items():
            assert (RESULTS / name).exists(), f"{t.name}: {name}"
            assert paths, f"{t.name}: {name} measures nothing"
            for p in paths:
                assert (ROOT / p).exists(), f"{t.name}: {p} does not exist"


def test_a_moved_folder_keeps_the_history_of_its_files(dt):
    """The geometry modules' commits from before their move still make older results stale."""
    before_the_move = "5b4a9e2eb4978dbf665290cf834739cbe8f2e2a7"  # throughput_cpu.json's commit
    since = dt.changes_since(before_the_move, ("ngik_jax/geometry",))
    if since is None:
        pytest.skip("no history (a shallow clone or a tarball)")
    convex_change = "21e590c"  # a change to ngik_jax/convex.py, before it moved
    assert any(c.startswith(convex_change) for c in since)


def _tree(tmp_path: Path) -> Path:
    """A copy of the docs and results without git history."""
    root = tmp_path / "tree"
    (root / "benchmarks").mkdir(parents=True)
    shutil.copytree(RESULTS, root / "benchmarks" / "results")
    shutil.copytree(ROOT / "docs", root / "docs")
    shutil.copy(ROOT / "README.md", root / "README.md")
    return root


def test_a_changed_figure_fails_and_a_rewrite_restores_it(dt, tmp_path):
    root = _tree(tmp_path)
    assert not dt.has_history(root)
    assert dt.run(root) == []  # without history the stale lines are left as they are
    doc = root / "docs" / "performance.md"
    text = doc.read_text()
    start = text.index("<!-- table: perf-gpu-throughput -->")
    cut = text.index("| full cost (five terms) |", start)
    doc.write_text(text[:cut] + "| full cost (five terms) | 1 | 2 | 3 | 4 |\n" + text[text.index("\n", cut) + 1 :])
    problems = dt.run(root)
    assert len(problems) == 1 and "perf-gpu-throughput" in problems[0] and "differs" in problems[0]
    dt.run(root, write=True)
    assert doc.read_text() == text


def test_a_stale_result_must_be_said(dt, tmp_path, monkeypatch):
    root = _tree(tmp_path)
    doc = root / "docs" / "performance.md"
    doc.write_text(dt._strip_notes(doc.read_text()))  # no stale lines anywhere
    text = doc.read_text()
    assert "*Stale:" not in text
    monkeypatch.setattr(dt, "changes_since", lambda commit, paths, root=None, platform=None, result=None: ["0" * 40])
    problems = dt.run(root)
    assert problems and all("stale" in p for p in problems if "performance.md" in p)
    monkeypatch.setattr(dt, "changes_since", lambda commit, paths, root=None, platform=None, result=None: [])
    dt.run(root, write=True)
    assert "*Stale:" not in doc.read_text()  # current results: no note


def test_the_staleness_rule_reads_git(dt, tmp_path):
    git = shutil.which("git")
    if git is None:
        pytest.skip("no git")
    repo = tmp_path / "repo"
    repo.mkdir()

    def sh(*args):
        return subprocess.run(
            [git, "-c", "user.name=t", "-c", "user.email=t@t", *args],
            cwd=repo,
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()

    sh("init", "-q")
    (repo / "code.py").write_text("a = 1\n")
    (repo / "other.py").write_text("b = 1\n")
    sh("add", ".")
    sh("commit", "-qm", "one")
    measured = sh("rev-parse", "HEAD")
    assert dt.has_history(repo)
    assert dt.changes_since(measured, ("code.py",), repo) == []
    (repo / "other.py").write_text("b = 2\n")
    sh("commit", "-qam", "two: not what was measured")
    assert dt.changes_since(measured, ("code.py",), repo) == []
    (repo / "code.py").write_text("a = 2\n")
    sh("commit", "-qam", "three: the measured code")
    assert dt.changes_since(measured, ("code.py",), repo) == [sh("rev-parse", "HEAD")]
    (repo / "code.py").write_text("a = 3\n")  # not committed yet: stale already, so one commit can say so
    assert dt.changes_since(measured, ("code.py",), repo) == [sh("rev-parse", "HEAD"), "(uncommitted changes)"]
    sh("commit", "-qam", "four")
    (repo / "benchmarks" / "results").mkdir(parents=True)
    neutral = repo / dt.NEUTRAL
    neutral.write_text(f"# moves only\n{sh('rev-parse', 'HEAD')} the measured code, moved\n")
    assert dt.changes_since(measured, ("code.py",), repo) == [sh("rev-parse", "HEAD~1")]  # a declared move: not stale
    neutral.write_text(f"{sh('rev-parse', 'HEAD')} [cpu] the CPU's programs unchanged\n")  # one platform's only
    assert dt.changes_since(measured, ("code.py",), repo, "cpu") == [sh("rev-parse", "HEAD~1")]
    assert dt.changes_since(measured, ("code.py",), repo, "gpu") == [sh("rev-parse", "HEAD"), sh("rev-parse", "HEAD~1")]
    assert dt.changes_since(measured, ("code.py",), repo) == [sh("rev-parse", "HEAD"), sh("rev-parse", "HEAD~1")]
    # one platform's results of some files only (another model's programs changed)
    neutral.write_text(
        f"{sh('rev-parse', 'HEAD')} [cpu a_cpu.json b_cpu.json] the iCub's programs unchanged\n"
        f"{sh('rev-parse', 'HEAD')} [gpu] a CPU default only\n"  # a second scope of the same commit
    )
    assert dt.changes_since(measured, ("code.py",), repo, "cpu", "b_cpu.json") == [sh("rev-parse", "HEAD~1")]
    both = [sh("rev-parse", "HEAD"), sh("rev-parse", "HEAD~1")]
    assert dt.changes_since(measured, ("code.py",), repo, "cpu", "c_cpu.json") == both
    assert dt.changes_since(measured, ("code.py",), repo, "gpu", "c_gpu.json") == [sh("rev-parse", "HEAD~1")]
    neutral.write_text(f"{sh('rev-parse', 'HEAD')} [cpu a_cpu] not a result file\n")
    with pytest.raises(ValueError, match="scope"):
        dt.changes_since(measured, ("code.py",), repo)
    assert dt.result_platform({"provenance": {"device": "cpu: 1 x cpu; host AMD EPYC"}}) == "cpu"
    assert dt.result_platform({"provenance": {"device": "NVIDIA H100 80GB HBM3"}}) == "gpu"
    neutral.write_text(f"{sh('rev-parse', 'HEAD')[:10]} a short hash\n")
    with pytest.raises(ValueError, match="full commit hash"):
        dt.changes_since(measured, ("code.py",), repo)
    neutral.unlink()
    assert dt.changes_since("f" * 40, ("code.py",), repo) is None  # a commit this history lacks: undecided
    assert dt.changes_since(None, ("code.py",), repo) is None
    assert dt.changes_since(measured, ("code.py",), tmp_path) is None  # no repository
