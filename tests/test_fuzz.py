"""Property-based fuzzing of the library's entry points with random and malformed input.

Every call either works or raises one of the library's own exceptions (a
subclass of :class:`ngik_jax.NGIKError`) whose message names the problem:
never a bare ``ValueError``/``TypeError``/``IndexError`` from NumPy, MuJoCo
or JAX, never a JAX trace. Inputs: wrong shapes and types, unknown names,
NaN, inf and values that overflow float32, empty maps, unreachable goals,
goals outside the map, random bytes and re-checksummed garbage as map files.

Nothing here compiles a solver except one batched cost evaluation (the
invariant test), so the file runs in seconds; ``max_examples`` is modest.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TOY_XML
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ngik_jax as nj
from ngik_jax import costs, tasks
from ngik_jax.errors import NGIKError
from roadmap import Planner, Roadmap, load, load_checkpoint, save
from roadmap import io as rio

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                        HealthCheck.too_slow])
NAMES = ["tip", "base", "link1", "link2", "ball", "table", "world", "j0", "l2", "table_top"]

# ------------------------------------------------------------------ strategies
floats_any = st.floats(allow_nan=True, allow_infinity=True)  # includes 1e308 (inf in float32)
scalars = st.one_of(floats_any, st.integers(-10**40, 10**40), st.booleans(), st.none(), st.text(max_size=4),
                    st.complex_numbers(max_magnitude=10))
names = st.one_of(st.sampled_from(NAMES), st.text(max_size=8), st.integers(-3, 3), st.none(), st.binary(max_size=4))


def arrays(max_len: int = 5):
    """Vectors/arrays of any small shape: the right shape sometimes, with any floats."""
    shapes = st.one_of(st.just((3,)), st.tuples(st.integers(0, max_len)),
                       st.tuples(st.integers(0, 3), st.integers(0, 3)))
    return shapes.flatmap(lambda s: st.lists(floats_any, min_size=int(np.prod(s)), max_size=int(np.prod(s)))
                          .map(lambda v, s=s: np.asarray(v, np.float64).reshape(s)))


values = st.one_of(scalars, arrays(), st.lists(scalars, max_size=4), st.tuples(names, scalars))


def ours(fn, *args, **kwargs):
    """Call ``fn``: it returns, or raises an NGIKError with a message that names something."""
    try:
        return fn(*args, **kwargs)
    except NGIKError as e:
        msg = str(e)
        assert len(msg) > 10 and not msg.startswith("Traceback"), repr(msg)
        assert "jax" not in msg.lower() or "ngik" in msg.lower() or "float32" in msg, msg  # no JAX internals
        return e
    # anything else propagates and fails the test with its traceback


def built_ok(x) -> bool:
    return not isinstance(x, BaseException)


@pytest.fixture(scope="module")
def toy():
    return nj.load_robot(TOY_XML)


# ------------------------------------------------------------------ model loading
@FUZZ
@given(cut=st.integers(0, len(TOY_XML)), length=st.integers(0, 40), insert=st.text(max_size=12))
def test_mangled_model_xml_is_a_model_error_or_a_robot(cut, length, insert):
    xml = TOY_XML[:cut] + insert + TOY_XML[cut + length:]
    r = ours(nj.load_robot, xml)
    assert built_ok(r) and isinstance(r, nj.Robot) or isinstance(r, nj.ModelError | nj.NGIKError)


@FUZZ
@given(source=st.one_of(st.binary(max_size=64).map(lambda b: b.decode("latin-1")), st.text(max_size=40),
                        st.integers(), st.none(), st.just("<mujoco/>"), st.just("<mujoco><worldbody/></mujoco>"),
                        st.just("/nonexistent/model.xml"), st.just(os.devnull)))
def test_random_model_sources_are_refused_by_name(source):
    r = ours(nj.load_robot, source)
    assert isinstance(r, nj.ModelError), r


@FUZZ
@given(lower=st.one_of(st.none(), arrays()), upper=st.one_of(st.none(), arrays()), home=st.one_of(st.none(), arrays()),
       weights=st.one_of(st.none(), arrays()), vel=st.one_of(st.none(), arrays(), scalars),
       contacts=st.one_of(st.sampled_from(["auto", "primitive", "mjx"]), names, values),
       kinematics=st.one_of(st.sampled_from(["auto", "tree", "mjx"]), names, values))
def test_load_robot_options(lower, upper, home, weights, vel, contacts, kinematics):
    r = ours(nj.load_robot, TOY_XML, lower=lower, upper=upper, home=home, home_weights=weights,
             velocity_limits=vel, contacts=contacts, kinematics=kinematics)
    if built_ok(r):
        assert np.all(np.isfinite(r.lower)) and np.all(r.lower <= r.upper) and np.all(np.isfinite(r.home))


# ------------------------------------------------------------------ costs and tasks
COST_BUILDERS = {
    "position": lambda toy, a, b, c, d: costs.position(toy, a, b, mask=c, weight=d),
    "position_shape": lambda toy, a, b, c, d: costs.position(toy, "tip", (0.5, 0, 0.5), shape=a, size=b),
    "orientation": lambda toy, a, b, c, d: costs.orientation(toy, a, axis=b, target=c, weight=d),
    "pointing": lambda toy, a, b, c, d: costs.pointing(toy, a, b, axis=c, distance=d),
    "home": lambda toy, a, b, c, d: costs.home_posture(toy, home=b, weights=c, weight=d),
    "collision": lambda toy, a, b, c, d: costs.collision(toy, depth_weight=b, margin=d, ignore=a),
    "repel": lambda toy, a, b, c, d: costs.repel(toy, a, b, min_distance=d, mask=c),
    "term": lambda toy, a, b, c, d: costs.term(a, b, weight=d),
    "compose": lambda toy, a, b, c, d: costs.compose({a if isinstance(a, str) else "x": costs.home_posture(toy)},
                                                     weights=b),
}
TASK_BUILDERS = {
    "position": lambda toy, a, b, c: tasks.position(toy, a, mask=b, relative_to=c),
    "rotation": lambda toy, a, b, c: tasks.rotation(toy, a, axis=b, relative_to=c),
    "distance": lambda toy, a, b, c: tasks.distance(toy, a, b),
    "angle": lambda toy, a, b, c: tasks.angle(toy, a, c, axes=b),
    "motor": lambda toy, a, b, c: tasks.motor(toy, a),
    "task": lambda toy, a, b, c: tasks.task(a, b),
}


@FUZZ
@given(kind=st.sampled_from(sorted(COST_BUILDERS)), a=st.one_of(names, values), b=values, c=values, d=values)
def test_cost_term_construction(toy, kind, a, b, c, d):
    t = ours(COST_BUILDERS[kind], toy, a, b, c, d)
    if built_ok(t) and isinstance(t, nj.Term):  # what it holds is device data: finite float32
        w = np.float32(t.weight)
        assert np.isfinite(w) and w >= 0
        for leaf in jax.tree_util.tree_leaves(t.params):
            if hasattr(leaf, "dtype") and jnp.issubdtype(leaf.dtype, jnp.floating):
                assert np.all(np.isfinite(np.asarray(leaf))), (kind, t.params)


@FUZZ
@given(kind=st.sampled_from(sorted(TASK_BUILDERS)), a=st.one_of(names, values), b=values, c=st.one_of(names, values))
def test_task_construction(toy, kind, a, b, c):
    t = ours(TASK_BUILDERS[kind], toy, a, b, c)
    if built_ok(t) and kind != "task":
        assert isinstance(t, nj.TaskFn) and t.dim >= 1


@pytest.fixture(scope="module")
def cost(toy):
    return nj.compose(home=costs.home_posture(toy), pos=costs.position(toy, "tip", (0.5, 0.0, 0.5)),
                      aim=costs.pointing(toy, "tip", "ball"), near=costs.repel(toy, "tip", "ball", min_distance=0.1),
                      up=costs.orientation(toy, "tip", axis=(1, 0, 0), target=(0, 0, 1)),
                      hit=costs.collision(toy))


@FUZZ
@given(term=st.one_of(st.sampled_from(["home", "pos", "aim", "near", "up", "hit"]), names),
       key=st.sampled_from(["target", "axis", "point", "d", "home", "weights", "mask", "nope"]), value=values,
       weight=st.one_of(scalars, values))
def test_cost_weights_and_params_are_validated(cost, term, key, value, weight):
    ours(cost.with_weights, {term: weight})
    p = cost.params.get(term) if isinstance(term, str) else None
    if isinstance(p, dict):
        out = ours(cost.with_params, {term: {**p, key: value}})
    else:
        out = ours(cost.with_params, {term: value})
    if built_ok(out):
        for leaf in jax.tree_util.tree_leaves(out):
            assert np.all(np.isfinite(np.asarray(leaf, np.float64)))


@FUZZ
@given(obj=names, pos=st.one_of(st.none(), values), quat=st.one_of(st.none(), values))
def test_moving_world_objects(toy, obj, pos, quat):
    w = ours(nj.move, toy, nj.default_world(toy), obj, pos=pos, quat=quat)
    if built_ok(w):
        assert np.all(np.isfinite(np.asarray(w.mocap_pos))) and np.all(np.isfinite(np.asarray(w.mocap_quat)))
        np.testing.assert_allclose(np.linalg.norm(np.asarray(w.mocap_quat), axis=1), 1.0, rtol=1e-5)


@FUZZ
@given(q0=values, popsize=st.one_of(st.integers(-2, 10**9), scalars), max_evals=st.one_of(st.integers(-2, 10**12),
                                                                                           scalars),
       optimizer=st.one_of(st.sampled_from(["xnes", "sir", "mh", "nelder_mead"]), names))
def test_solver_settings_and_start_postures_are_checked_before_any_compile(toy, cost, q0, popsize, max_evals,
                                                                            optimizer):
    """Only validation runs: a valid combination is not solved (that would compile)."""
    s = ours(nj.Solver, toy, cost, optimizer, popsize=popsize, max_evals=max_evals)
    r = ours(toy.check_posture, q0, batch=False)
    if built_ok(r):
        assert r.shape == (3,) and np.all(np.isfinite(r.astype(np.float32)))
    if built_ok(s):
        assert s.optimizer.dim == 3


# ------------------------------------------------------------------ invariants on valid postures
@pytest.fixture(scope="module")
def evaluate_all(toy, cost):
    def one(q):
        return cost.evaluate(nj.forward(toy, q, nj.default_world(toy)), q, nj.default_world(toy))

    return jax.jit(jax.vmap(one))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_cost_terms_are_nonnegative_and_finite_on_valid_postures(toy, evaluate_all, seed):
    rng = np.random.default_rng(seed)
    Q = rng.uniform(toy.lower, toy.upper, size=(16, 3))
    Q[0] = toy.lower  # the corners of the box of limits too
    Q[1] = toy.upper
    v = evaluate_all(jnp.asarray(Q, jnp.float32))
    for name, raw in v.raw.items():
        raw = np.asarray(raw)
        assert np.all(np.isfinite(raw)) and np.all(raw >= 0), name
    assert np.all(np.isfinite(np.asarray(v.total))) and np.all(np.asarray(v.total) >= 0)
    np.testing.assert_allclose(np.asarray(v.total), sum(np.asarray(t) for t in v.terms.values()), rtol=1e-5)


# ------------------------------------------------------------------ map files
def small_roadmap(seed: int = 0) -> Roadmap:
    rng = np.random.default_rng(seed)
    rm = Roadmap(("j0", "j1"), model_name="toy", model_hash="h")
    rm.add_map("reach", task_dim=2, spacing=0.1)
    rm.add_nodes(rng.normal(size=(6, 2)), rng.normal(size=(6, 2)), rng.exponential(size=6), map="reach")
    rm.connect_knn(2, lambda qa, qb: np.ones(len(qa), bool))
    return rm


@pytest.fixture(scope="module")
def good_file():
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "m.trm")
        save(small_roadmap(), p)
        with open(p, "rb") as f:
            return f.read()


def repack(data: bytes, doc: bytes | None = None, payload: bytes | None = None) -> bytes:
    """A file with new content and a *valid* checksum: only the content checks can refuse it."""
    hdr = rio._HEADER
    magic, version, flags, n_doc, _n_pay = hdr.unpack_from(data)
    body = data[rio._PREFIX:]
    doc = body[:n_doc] if doc is None else doc
    payload = body[n_doc:] if payload is None else payload
    header = hdr.pack(magic, version, flags, len(doc), len(payload))
    return header + hashlib.sha256(header + doc + payload).digest() + doc + payload


def mutate_json(obj, rng: np.random.Generator, junk):
    """Replace, delete or retype one random node of a JSON tree."""
    if isinstance(obj, dict) and obj and rng.random() < 0.8:
        k = list(obj)[rng.integers(len(obj))]
        if rng.random() < 0.25:
            return {kk: v for kk, v in obj.items() if kk != k}
        return {**obj, k: mutate_json(obj[k], rng, junk)}
    if isinstance(obj, list) and obj and rng.random() < 0.8:
        i = int(rng.integers(len(obj)))
        return obj[:i] + [mutate_json(obj[i], rng, junk)] + obj[i + 1:]
    return junk


def load_either(path):
    """A map file loads completely, or is refused as a RoadmapFileError (or a model mismatch)."""
    try:
        rm = load(path)
    except (nj.RoadmapFileError, nj.ModelMismatchError) as e:
        assert str(e)
        return None
    rm.validate_against(rm.meta.model_name, rm.meta.model_hash, rm.meta.motor_names)
    assert rm.postures().shape == (len(rm), rm.n_dof)  # whole: every node and edge is readable
    assert np.all(np.isfinite(rm.postures())) and len(rm.edges()) == rm.num_edges
    return rm


json_junk = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=False),
                      st.text(max_size=6), st.lists(st.integers(-3, 3), max_size=3), st.just({}),
                      st.just({"schema_version": 0}))


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), junk=json_junk)
def test_rechecksummed_json_edits_load_whole_or_are_refused(good_file, tmp_path, seed, junk):
    n_doc = rio._HEADER.unpack_from(good_file)[3]
    doc = json.loads(good_file[rio._PREFIX:rio._PREFIX + n_doc])
    bad = mutate_json(doc, np.random.default_rng(seed), junk)
    p = tmp_path / "edited.trm"
    p.write_bytes(repack(good_file, doc=json.dumps(bad).encode()))
    load_either(p)


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8), cut=st.booleans())
def test_rechecksummed_payload_edits_load_whole_or_are_refused(good_file, tmp_path, seed, n, cut):
    n_doc = rio._HEADER.unpack_from(good_file)[3]
    payload = bytearray(good_file[rio._PREFIX + n_doc:])
    rng = np.random.default_rng(seed)
    if cut:
        payload = payload[: int(rng.integers(len(payload)))]
    for i in rng.integers(0, len(payload), n) if len(payload) else []:
        payload[i] = int(rng.integers(256))
    p = tmp_path / "edited.trm"
    p.write_bytes(repack(good_file, payload=bytes(payload)))
    load_either(p)


@FUZZ
@given(data=st.binary(max_size=300), prefix=st.sampled_from([b"", rio.ROADMAP_MAGIC, rio.CHECKPOINT_MAGIC]))
def test_random_bytes_are_never_a_map_or_a_checkpoint(tmp_path, data, prefix):
    p = tmp_path / "random.bin"
    p.write_bytes(prefix + data)
    for fn in (load, load_checkpoint):
        with pytest.raises(nj.RoadmapFileError, match=re.escape(str(p))):
            fn(p)


def test_a_file_of_an_older_schema_says_which_version_it_is(good_file, tmp_path):
    for version in (0, rio.SCHEMA_VERSION + 1):
        p = tmp_path / "old.trm"
        magic, _, flags, n_doc, n_pay = rio._HEADER.unpack_from(good_file)
        header = rio._HEADER.pack(magic, version, flags, n_doc, n_pay)
        body = good_file[rio._PREFIX:]
        p.write_bytes(header + hashlib.sha256(header + body).digest() + body)
        with pytest.raises(nj.RoadmapFileError, match=f"schema version {version} is not supported"):
            load(p)


# ------------------------------------------------------------------ planner queries
def free(qa, qb, world_key):
    return np.ones(len(qa), bool)


@pytest.fixture(scope="module")
def planner():
    rm = small_roadmap()
    rm.add_map("empty", task_dim=3)
    rm.add_node([9.0, 9.0], [9.0, 9.0], 0.0, map="reach")  # an island: unreachable
    return Planner(rm, free, k_connect=2)


goals = st.one_of(st.integers(-3, 12), values, st.sampled_from([[0.1, 0.2], [1e6, -1e6], [np.nan, 0.0]]))


@FUZZ
@given(start=st.one_of(values, st.sampled_from([[0.0, 0.0], [50.0, -50.0], [1e300, 0.0]])), goal=goals,
       map=st.one_of(st.none(), st.sampled_from(["reach", "empty"]), names),
       world=st.one_of(st.none(), st.integers(), st.text(max_size=3), st.just(np.zeros(2)), st.just([1, 2])))
def test_planner_queries(planner, start, goal, map, world):
    plan = ours(planner.plan, start, goal, map=map, world_key=world)
    if built_ok(plan):
        assert np.all(np.isfinite(plan.path)) and np.all(np.isfinite(plan.times))  # nodes may be () (start to goal)
        np.testing.assert_allclose(plan.path[0], np.asarray(start, np.float64))


def test_empty_and_unreachable_maps_are_planning_errors(planner):
    with pytest.raises(nj.PlanningError, match="empty"):
        planner.plan([0.0, 0.0], [0.0, 0.0, 0.0], map="empty")
    with pytest.raises(nj.PlanningError, match="not connected"):
        planner.plan([0.0, 0.0], len(planner.roadmap) - 1)
    with pytest.raises(nj.PlanningError, match="empty"):
        Planner(Roadmap(("a",)), free).plan([0.0], [1.0])


@FUZZ
@given(q=st.one_of(values, st.just([0.1, 0.2])), t=st.one_of(values, st.just([0.3, 0.4])),
       c=st.one_of(scalars, values, st.just(0.5)), map=st.one_of(st.sampled_from(["reach", "empty"]), names))
def test_roadmap_additions_and_queries(q, t, c, map):
    rm = small_roadmap()
    rm.add_map("empty", task_dim=3)
    n = len(rm)
    r = ours(rm.add_node, q, t, c, map=map)
    assert len(rm) == n + (1 if built_ok(r) else 0)  # a refused node leaves the roadmap as it was
    ours(rm.nearest_task, t, 2, map=map)
    assert np.all(np.isfinite(rm.postures())) and np.all(np.isfinite(rm.costs()))


# ------------------------------------------------------------------ what fuzzing found (fixed)
def test_values_finite_in_float64_but_not_in_float32_are_refused(toy, cost):
    """1e39 is a finite float64 but inf on the device: it used to slip through as an inf target."""
    big = 1e39
    for bad in (lambda: costs.position(toy, "tip", (big, 0.0, 0.0)), lambda: costs.pointing(toy, "tip", "ball",
                                                                                             distance=big),
                lambda: costs.home_posture(toy, weight=big), lambda: cost.with_weights(home=big),
                lambda: cost.with_params(pos={**cost.params["pos"], "target": np.array([0.0, big, 0.0])}),
                lambda: nj.move(toy, nj.default_world(toy), "ball", pos=(0.0, 0.0, big)),
                lambda: toy.check_posture([0.0, big, 0.0])):
        with pytest.raises(nj.InvalidParameterError, match="float32|NaN or inf"):
            bad()
    with pytest.raises(nj.InvalidParameterError, match="orientation"):  # its norm overflows: it was a zero quaternion
        nj.move(toy, nj.default_world(toy), "ball", quat=(1e200, 1e200, 0.0, 0.0))


def test_oversized_budgets_and_populations_are_refused_not_allocated(toy, cost):
    opt = nj.make_optimizer("xnes", 2, popsize=8)
    with pytest.raises(nj.InvalidParameterError, match="int32"):
        nj.minimize(opt, lambda X, d: jnp.sum(X**2, -1), jnp.zeros(2), jax.random.key(0), max_evals=2**40)
    with pytest.raises(nj.InvalidParameterError, match="popsize must be <="):
        nj.Solver(toy, cost, popsize=10**9)  # used to hang allocating, or raise NumPy's ValueError
    with pytest.raises(nj.InvalidParameterError, match="dim must be <="):
        nj.make_optimizer("xnes", 10**6)
    with pytest.raises(nj.InvalidParameterError, match="optimizer must be"):
        nj.Solver(toy, cost, optimizer=None)


def test_wrong_types_are_named(toy):
    for fn, what in ((lambda: costs.collision(toy, ignore=0), "ignore"), (lambda: tasks.motor(toy, 3), "motor"),
                     (lambda: costs.compose([1, 2]), "terms"), (lambda: costs.position(toy, "tip", (0, 0, 0),
                                                                                      shape=np.zeros(2)), "shape"),
                     (lambda: nj.load_robot(TOY_XML, kinematics=np.zeros(2)), "kinematics"),
                     (lambda: nj.load_robot("bad\x00name.xml"), "model"),
                     (lambda: nj.load_robot(TOY_XML, velocity_limits=""), "velocity_limits"),
                     (lambda: toy.check_posture(["a", "b", "c"]), "posture")):
        with pytest.raises(nj.NGIKError, match=what):
            fn()
