"""Batches spread over several devices give the same answers as one device.

JAX fixes its device count at start-up, so the multi-device checks run in a
subprocess with ``--xla_force_host_platform_device_count=4`` (four CPU
"devices"), where one process can compare 1 and 4 devices side by side.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

import ngik_jax as nj
from ngik_jax.sharding import BatchPlacement, batch_mesh, resolve_devices

ROOT = Path(__file__).resolve().parents[1]

# The toy map both scripts grow (the same spec, settings and seed).
MAP = textwrap.dedent(
    """
    import hashlib
    import ngik_jax as nj
    from ngik_jax import costs, tasks
    from conftest import TOY_XML
    from roadmap.grower import Grower
    from roadmap.settings import GrowSettings
    from roadmap.spec import MapSpec

    def digest(rm):
        return hashlib.sha256(rm.postures.tobytes() + rm.edges.tobytes()).hexdigest()

    toy = nj.load_robot(TOY_XML)
    world = nj.move(toy, nj.default_world(toy), "ball", pos=(0.55, 0.1, 0.5))
    h = nj.compose(home=costs.home_posture(toy, weight=0.01), collision=costs.collision(toy),
                   level=costs.position(toy, "tip", (0, 0, 0.5), mask=(0, 0, 1), weight=100.0))
    spec = MapSpec("reach", toy, h, tasks.position(toy, "tip", mask=(1, 1, 0)), (0.3, -0.3), (0.8, 0.3), 0.1,
                   smoothness=0.01, world=world)
    # 6 problems per round: padded to 8 on four devices; the default first_nodes=1 (one seed). This map
    # differed by 6e-5 rad between 1 and 4 devices while the map-building term divided by the spacing: XLA
    # compiled one of its divisions as a product by the reciprocal in the 1-device program only (spec.py)
    st = GrowSettings(problems_per_round=6, popsize=16, max_evals=1120, patience_evals=240, sigma0=0.3,
                      max_rounds=6, connect_k=4)
    """
)

SCRIPT = textwrap.dedent(
    """
    import json, os, sys
    sys.path[:0] = [{root!r}, {tests!r}]
    import jax, numpy as np
    {map}
    assert len(jax.devices()) == 4, jax.devices()
    # threads of XLA's CPU intra-op pool (Linux names them tf_XLAEigen)
    pool = sum(open(os.path.join("/proc/self/task", t, "comm")).read().strip() == "tf_XLAEigen"
               for t in os.listdir("/proc/self/task"))
    out = {{"pjrt_nproc": os.environ.get("PJRT_NPROC"), "pool": pool}}
    four, one = Grower(spec, st, devices=4), Grower(spec, st, devices=1)
    out["devices"] = [four.solver.placement.n_devices, one.solver.placement.n_devices]
    maps = {{}}
    for name, g in (("four", four), ("one", one)):
        rm, stats = g.grow(seed=1)
        maps[name] = rm
    a, b = maps["four"], maps["one"]
    out["nodes"] = [len(a), len(b)]
    out["same_postures"] = bool(np.array_equal(a.postures, b.postures))
    out["same_edges"] = bool(np.array_equal(a.edges, b.edges))
    out["digest"] = digest(b)
    # a checkpoint written on four devices resumes on one: the same map again
    ck = os.path.join({tmp!r}, "ck.npz")
    four.with_stops(max_rounds=2).grow(seed=1, checkpoint=ck)
    c, _ = one.grow(seed=1, checkpoint=ck, resume=True)
    out["resumed_same"] = bool(np.array_equal(c.postures, b.postures) and np.array_equal(c.edges, b.edges))
    # evaluate() splits its batch too
    Q = np.random.default_rng(0).uniform(-1, 1, (10, 3))
    out["same_eval"] = bool(np.array_equal(four.solver.evaluate(Q).total, one.solver.evaluate(Q).total))
    print("RESULT" + json.dumps(out))
    """
)


# Two processes on this host joined by jax.distributed (CPU collectives over
# gloo), one CPU device each: the several-host code path, run locally.
PROCESS_SCRIPT = textwrap.dedent(
    """
    import json, os, sys
    sys.path[:0] = [{root!r}, {tests!r}]
    pid = int(sys.argv[1])
    import jax
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address="localhost:{port}", num_processes=2, process_id=pid)
    import numpy as np
    {map}
    g = Grower(spec, st)  # devices="auto": both processes' devices
    ck = os.path.join({tmp!r}, f"ck{{pid}}.npz")
    rm, stats = g.grow(seed=1, checkpoint=ck)
    out = {{"pid": pid, "processes": jax.process_count(), "devices": g.solver.placement.n_devices,
            "digest": digest(rm), "nodes": len(rm), "wrote_checkpoint": os.path.exists(ck)}}
    print("RESULT" + json.dumps(out), flush=True)
    """
)


def _result(stdout: str) -> dict:
    line = [x for x in stdout.splitlines() if x.startswith("RESULT")][-1]
    return json.loads(line[len("RESULT") :])


@pytest.fixture(scope="module")
def four_devices(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sharding")
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    for var in ("PJRT_NPROC", "NPROC"):  # let ngik_jax size the CPU thread pool
        env.pop(var, None)
    code = SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"), tmp=str(tmp), map=MAP)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return _result(proc.stdout)


def test_two_processes_grow_the_one_device_map_and_only_process_0_writes(four_devices, tmp_path):
    import socket

    with socket.socket() as sock:  # a free port for the coordinator
        sock.bind(("localhost", 0))
        port = sock.getsockname()[1]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    for var in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES"):
        env.pop(var, None)
    code = PROCESS_SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"), tmp=str(tmp_path), port=port, map=MAP)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, str(i)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for i in range(2)
    ]
    outs = []
    for p in procs:
        try:
            stdout, stderr = p.communicate(timeout=600)
        finally:
            for q in procs:
                if q.poll() is None and p.returncode is None:
                    q.kill()
        assert p.returncode == 0, stderr[-4000:]
        outs.append(_result(stdout))
    for i, r in enumerate(outs):
        assert r["pid"] == i and r["processes"] == 2 and r["devices"] == 2
        # the same map as one device in one process, seen by both processes
        assert r["digest"] == four_devices["digest"] and r["nodes"] == four_devices["nodes"][1]
    assert [r["wrote_checkpoint"] for r in outs] == [True, False]


def test_grower_gives_the_same_map_on_one_and_four_devices(four_devices):
    r = four_devices
    assert r["devices"] == [4, 1]
    assert r["nodes"][0] == r["nodes"][1] > 3
    assert r["same_postures"] and r["same_edges"]


def test_checkpoint_from_four_devices_resumes_on_one(four_devices):
    assert four_devices["resumed_same"]


def test_evaluate_is_split_without_changing_results(four_devices):
    assert four_devices["same_eval"]


def test_forced_devices_get_a_thread_pool_with_a_free_thread(four_devices):
    # jaxlib 0.10's batched LAPACK kernels block a pool thread each; with one per
    # device running, a pool of <= 4 threads can deadlock (see ngik_jax/_cpu_pool.py)
    assert four_devices["pool"] > 4
    assert four_devices["pjrt_nproc"] == ("5" if len(os.sched_getaffinity(0)) <= 4 else None)


def test_cpu_pool_is_only_resized_for_forced_devices():
    from ngik_jax._cpu_pool import forced_host_devices, size_for_forced_devices

    flags = "--xla_cpu_foo=1 --xla_force_host_platform_device_count=2"
    assert forced_host_devices({"XLA_FLAGS": flags}) == 2
    assert forced_host_devices({"JAX_NUM_CPU_DEVICES": "3"}) == 3
    env = {"XLA_FLAGS": flags}
    assert size_for_forced_devices(env, cores=2) == 3 and env["PJRT_NPROC"] == "3"
    for env, cores in (
        ({}, 2),
        ({"XLA_FLAGS": flags}, 8),
        ({"XLA_FLAGS": flags, "NPROC": "2"}, 2),
        ({"XLA_FLAGS": flags, "PJRT_NPROC": "7"}, 2),
    ):
        before = dict(env)
        assert size_for_forced_devices(env, cores=cores) is None and env == before


def test_placement_pads_and_drops_the_padding():
    place = BatchPlacement(1)
    assert place.n_devices == 1 and place.padded(5) == 5
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(0), i))(np.arange(3))
    x, k = place.put((np.arange(6.0).reshape(3, 2), keys), 3)
    assert jax.dtypes.issubdtype(k.dtype, jax.dtypes.prng_key) and k.shape == (3,)
    np.testing.assert_array_equal(place.gather(x + 1, 3), np.arange(1.0, 7.0).reshape(3, 2))
    assert batch_mesh(1).axis_names == ("batch",)


@pytest.mark.parametrize("bad", ["gpu0", 0, 99, [], ["cpu"], True, 2.5])
def test_bad_device_choices_are_named(bad):
    with pytest.raises(nj.InvalidParameterError, match="device"):
        resolve_devices(bad)


def test_a_device_count_is_split_evenly_over_processes():
    from types import SimpleNamespace

    from ngik_jax.sharding import _check_every_process, _first_of_each_process

    devs = [SimpleNamespace(process_index=p, id=10 * p + i) for p in range(2) for i in range(3)]
    assert [d.id for d in _first_of_each_process(devs, 4, 2)] == [0, 1, 10, 11]
    assert [d.id for d in _first_of_each_process(devs, 2, 1)] == [0, 1]
    with pytest.raises(nj.InvalidParameterError, match="multiple of 2"):
        _first_of_each_process(devs, 3, 2)
    with pytest.raises(nj.InvalidParameterError, match="on each of 2 processes"):
        _first_of_each_process(devs[:4], 4, 2)  # process 1 has only one
    with pytest.raises(nj.InvalidParameterError, match=r"none of process\(es\) \[1\]"):
        _check_every_process(devs[:3], 2)
    _check_every_process(devs[:3], 1)


def test_put_refuses_a_wrong_batch_axis():
    with pytest.raises(nj.InvalidParameterError, match="leading axis of 4"):
        BatchPlacement(1).put(np.zeros((3, 2)), 4)
