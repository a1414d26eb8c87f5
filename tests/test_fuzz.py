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
from roadmap.storing import file_format

FUZZ = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)
NAMES = ["tip", "base", "link1", "link2", "ball", "table", "world", "j0", "l2", "table_top"]

# ------------------------------------------------------------------ strategies
floats_any = st.floats(allow_nan=True, allow_infinity=True)  # includes 1e308 (inf in float32)
scalars = st.one_of(
    floats_any,
    st.integers(-(10**40), 10**40),
    st.booleans(),
    st.none(),
    st.text(max_size=4),
    st.complex_numbers(max_magnitude=10),
)
names = st.one_of(st.sampled_from(NAMES), st.text(max_size=8), st.integers(-3, 3), st.none(), st.binary(max_size=4))


def arrays(max_len: int = 5):
    """Vectors/arrays of any small shape: the right shape sometimes, with any floats."""
    shapes = st.one_of(
        st.just((3,)), st.tuples(st.integers(0, max_len)), st.tuples(st.integers(0, 3), st.integers(0, 3))
    )
    return shapes.flatmap(
        lambda s: st.lists(floats_any, min_size=int(np.prod(s)), max_size=int(np.prod(s))).map(
            lambda v, s=s: np.asarray(v, np.float64).reshape(s)
        )
    )


values = st.one_of(scalars, arrays(), st.lists(scalars, max_size=4), st.tuples(names, scalars))


JAX_INTERNALS = (
    "Traced<",
    "Tracer",
    "ConcretizationTypeError",
    "dot_general",
    "jaxlib",
    "XlaRuntimeError",
    "ShapedArray",
    "jax._src",
)


def ours(fn, *args, **kwargs):
    """Call ``fn``: it returns, or raises an NGIKError with a message that names something."""
    try:
        return fn(*args, **kwargs)
    except NGIKError as e:
        msg = str(e)
        assert len(msg) > 10 and not msg.startswith("Traceback"), repr(msg)
        assert not any(m in msg for m in JAX_INTERNALS), msg  # a hint to jax.devices() is fine, a trace is not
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
    xml = TOY_XML[:cut] + insert + TOY_XML[cut + length :]
    r = ours(nj.load_robot, xml)
    assert built_ok(r) and isinstance(r, nj.Robot) or isinstance(r, nj.ModelError | nj.NGIKError)


@FUZZ
@given(
    source=st.one_of(
        st.binary(max_size=64).map(lambda b: b.decode("latin-1")),
        st.text(max_size=40),
        st.integers(),
        st.none(),
        st.just("<mujoco/>"),
        st.just("<mujoco><worldbody/></mujoco>"),
        st.just("/nonexistent/model.xml"),
        st.just(os.devnull),
    )
)
def test_random_model_sources_are_refused_by_name(source):
    r = ours(nj.load_robot, source)
    assert isinstance(r, nj.ModelError), r


@FUZZ
@given(
    lower=st.one_of(st.none(), arrays()),
    upper=st.one_of(st.none(), arrays()),
    home=st.one_of(st.none(), arrays()),
    weights=st.one_of(st.none(), arrays()),
    vel=st.one_of(st.none(), arrays(), scalars),
    contacts=st.one_of(st.sampled_from(["auto", "primitive", "mjx"]), names, values),
    kinematics=st.one_of(st.sampled_from(["auto", "tree", "mjx"]), names, values),
)
def test_load_robot_options(lower, upper, home, weights, vel, contacts, kinematics):
    r = ours(
        nj.load_robot,
        TOY_XML,
        lower=lower,
        upper=upper,
        home=home,
        home_weights=weights,
        velocity_limits=vel,
        contacts=contacts,
        kinematics=kinematics,
    )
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
    "compose": lambda toy, a, b, c, d: costs.compose(
        {a if isinstance(a, str) else "x": costs.home_posture(toy)}, weights=b
    ),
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
    return nj.compose(
        home=costs.home_posture(toy),
        pos=costs.position(toy, "tip", (0.5, 0.0, 0.5)),
        aim=costs.pointing(toy, "tip", "ball"),
        near=costs.repel(toy, "tip", "ball", min_distance=0.1),
        up=costs.orientation(toy, "tip", axis=(1, 0, 0), target=(0, 0, 1)),
        hit=costs.collision(toy),
    )


@FUZZ
@given(
    term=st.one_of(st.sampled_from(["home", "pos", "aim", "near", "up", "hit"]), names),
    key=st.sampled_from(["target", "axis", "point", "d", "home", "weights", "mask", "nope"]),
    value=values,
    weight=st.one_of(scalars, values),
)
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
@given(
    q0=values,
    popsize=st.one_of(st.integers(-2, 10**9), scalars),
    max_evals=st.one_of(st.integers(-2, 10**12), scalars),
    optimizer=st.one_of(st.sampled_from(["xnes", "sir", "mh", "nelder_mead"]), names),
)
def test_solver_settings_and_start_postures_are_checked_before_any_compile(
    toy, cost, q0, popsize, max_evals, optimizer
):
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
    hdr = file_format.HEADER
    magic, version, flags, n_doc, _n_pay = hdr.unpack_from(data)
    body = data[file_format.PREFIX :]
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
        return obj[:i] + [mutate_json(obj[i], rng, junk)] + obj[i + 1 :]
    return junk


def load_either(path):
    """A map file loads completely, or is refused as a RoadmapFileError (or a model mismatch)."""
    try:
        rm = load(path)
    except (nj.RoadmapFileError, nj.ModelMismatchError) as e:
        assert str(e)
        return None
    rm.validate_against(rm.meta.model_name, rm.meta.model_hash, rm.meta.motor_names)
    assert rm.postures.shape == (len(rm), rm.n_dof)  # whole: every node and edge is readable
    assert np.all(np.isfinite(rm.postures)) and len(rm.edges) == rm.num_edges
    return rm


json_junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False),
    st.text(max_size=6),
    st.lists(st.integers(-3, 3), max_size=3),
    st.just({}),
    st.just({"schema_version": 0}),
)


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), junk=json_junk)
def test_rechecksummed_json_edits_load_whole_or_are_refused(good_file, tmp_path, seed, junk):
    n_doc = file_format.HEADER.unpack_from(good_file)[3]
    doc = json.loads(good_file[file_format.PREFIX : file_format.PREFIX + n_doc])
    bad = mutate_json(doc, np.random.default_rng(seed), junk)
    p = tmp_path / "edited.trm"
    p.write_bytes(repack(good_file, doc=json.dumps(bad).encode()))
    load_either(p)


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8), cut=st.booleans())
def test_rechecksummed_payload_edits_load_whole_or_are_refused(good_file, tmp_path, seed, n, cut):
    n_doc = file_format.HEADER.unpack_from(good_file)[3]
    payload = bytearray(good_file[file_format.PREFIX + n_doc :])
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
        magic, _, flags, n_doc, n_pay = file_format.HEADER.unpack_from(good_file)
        header = file_format.HEADER.pack(magic, version, flags, n_doc, n_pay)
        body = good_file[file_format.PREFIX :]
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
@given(
    start=st.one_of(values, st.sampled_from([[0.0, 0.0], [50.0, -50.0], [1e300, 0.0]])),
    goal=goals,
    map=st.one_of(st.none(), st.sampled_from(["reach", "empty"]), names),
    world=st.one_of(st.none(), st.integers(), st.text(max_size=3), st.just(np.zeros(2)), st.just([1, 2])),
)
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


def test_a_goal_posture_beyond_the_limits_is_named_when_every_path_is_blocked():
    """Issue 26: it said "every path is blocked" only; the edge checker's robot gives the limits to name."""

    class Checker:  # an edge checker whose robot has motor limits [-2, 2]; it blocks what touches the far goal
        robot = type("Limits", (), {"lower": np.full(2, -2.0), "upper": np.full(2, 2.0)})()

        def __call__(self, qa, qb, world_key):
            return ~(np.any(np.abs(qa) > 2, axis=1) | np.any(np.abs(qb) > 2, axis=1))

    rm = Roadmap(("j0", "j1"))
    rm.add_map("m", task_dim=1)
    rm.add_nodes([[0.0, 0.0], [0.5, 0.5], [1.0, 1.0], [0.5, 1.5]], np.zeros((4, 1)), np.zeros(4))
    rm.connect_knn(3, lambda qa, qb: np.ones(len(qa), bool))
    planner = Planner(rm, Checker(), k_connect=2)
    with pytest.raises(
        nj.PlanningError,
        match=r"every path is blocked .*the goal posture is outside the robot's motor limits: "
        r"motor 'j1' = 5, beyond \[-2, 2\]",
    ):
        planner.plan([0.0, 0.0], [0.5, 5.0])
    with pytest.raises(nj.PlanningError, match=r"the start posture is outside .* motor 'j0' = -3"):
        planner.plan([-3.0, 0.0], [0.5, 0.5])
    assert planner.plan([0.0, 0.0], [0.5, 0.5]).path.shape[1] == 2


@FUZZ
@given(
    q=st.one_of(values, st.just([0.1, 0.2])),
    t=st.one_of(values, st.just([0.3, 0.4])),
    c=st.one_of(scalars, values, st.just(0.5)),
    map=st.one_of(st.sampled_from(["reach", "empty"]), names),
)
def test_roadmap_additions_and_queries(q, t, c, map):
    rm = small_roadmap()
    rm.add_map("empty", task_dim=3)
    n = len(rm)
    r = ours(rm.add_node, q, t, c, map=map)
    assert len(rm) == n + (1 if built_ok(r) else 0)  # a refused node leaves the roadmap as it was
    ours(rm.nearest_task, t, 2, map=map)
    assert np.all(np.isfinite(rm.postures)) and np.all(np.isfinite(rm.costs))


# ------------------------------------------------------------------ what fuzzing found (fixed)
def test_values_finite_in_float64_but_not_in_float32_are_refused(toy, cost):
    """1e39 is a finite float64 but inf on the device: it used to slip through as an inf target."""
    big = 1e39
    for bad in (
        lambda: costs.position(toy, "tip", (big, 0.0, 0.0)),
        lambda: costs.pointing(toy, "tip", "ball", distance=big),
        lambda: costs.home_posture(toy, weight=big),
        lambda: cost.with_weights(home=big),
        lambda: cost.with_params(pos={**cost.params["pos"], "target": np.array([0.0, big, 0.0])}),
        lambda: nj.move(toy, nj.default_world(toy), "ball", pos=(0.0, 0.0, big)),
        lambda: toy.check_posture([0.0, big, 0.0]),
    ):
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
    for fn, what in (
        (lambda: costs.collision(toy, ignore=0), "ignore"),
        (lambda: tasks.motor(toy, 3), "motor"),
        (lambda: costs.compose([1, 2]), "terms"),
        (lambda: costs.position(toy, "tip", (0, 0, 0), shape=np.zeros(2)), "shape"),
        (lambda: nj.load_robot(TOY_XML, kinematics=np.zeros(2)), "kinematics"),
        (lambda: nj.load_robot("bad\x00name.xml"), "model"),
        (lambda: nj.load_robot(TOY_XML, velocity_limits=""), "velocity_limits"),
        (lambda: toy.check_posture(["a", "b", "c"]), "posture"),
    ):
        with pytest.raises(nj.NGIKError, match=what):
            fn()


# ------------------------------------------------------------------ every public entry point (issue 16, item 5)
# Random wrong input at every entry point of ngik_jax and at the roadmap constructors: the only exceptions
# are the library's. Where valid input would compile and run a solve, the compiled function is replaced by a
# stub that raises Reached with what it was given: the test then checks what got through the checks (finite,
# of the right shapes), and no example compiles anything.
class Reached(Exception):
    """Raised by a stub standing in for a compiled function: the arguments got through the checks."""

    def __init__(self, *args):
        super().__init__("reached the compiled function")
        self.payload = args


def stub(*args, **kwargs):
    raise Reached(*args, *kwargs.values())


def checked(fn, *args, **kwargs):
    """Like :func:`ours`, and a :class:`Reached` (the checks passed) is returned too."""
    try:
        return ours(fn, *args, **kwargs)
    except Reached as r:
        return r


def assert_clean(tree):
    """Every numeric leaf of what reached a compiled function is finite in float32 (PRNG keys aside)."""
    for leaf in jax.tree_util.tree_leaves(tree):
        dtype = getattr(leaf, "dtype", None)
        if dtype is None or jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key):
            continue
        a = np.asarray(leaf)
        if a.dtype.kind == "f":
            assert np.all(np.isfinite(a.astype(np.float32))), a


def safe_shape(v):
    try:
        return np.shape(v)
    except ValueError:  # ragged
        return None


def shaped(shape, elements=floats_any):
    """Arrays of exactly ``shape`` with any floats."""
    n = int(np.prod(shape))
    return st.lists(elements, min_size=n, max_size=n).map(lambda v: np.asarray(v, np.float64).reshape(shape))


ragged = st.lists(st.one_of(st.floats(-1, 1), st.lists(st.floats(-1, 1), max_size=3)), min_size=1, max_size=4)
seeds = st.one_of(st.integers(0, 2**32 - 1), st.integers(-(2**70), 2**70), scalars, st.just(-1), st.just(2**32))


def postures(n=3, lead=()):
    """Postures of shape ``lead + (n,)``: valid ones, NaN/inf/huge ones, wrong shapes, ragged lists, junk."""
    good = shaped(lead + (n,), st.floats(-2.0, 2.0))
    return st.one_of(good, shaped(lead + (n,)), values, ragged)


def worlds(toy):
    w0 = nj.default_world(toy)
    k = len(toy.mocap_names)
    return st.one_of(
        st.none(),
        st.just(w0),
        st.just({}),
        st.just("table"),
        st.integers(),
        values,
        st.just(tuple(w0)),
        st.builds(nj.World, shaped((k, 3)), st.just(w0.mocap_quat)),
        st.builds(nj.World, st.just(w0.mocap_pos), shaped((k, 4), st.floats(-1, 1))),
        st.builds(nj.World, values, values),
        st.just(nj.World(np.asarray(w0.mocap_pos) * np.nan, w0.mocap_quat)),
        st.just(nj.World(w0.mocap_pos, np.asarray(w0.mocap_quat) * 2.0)),
    )


def solved_world_is_valid(toy, world):
    assert world.mocap_pos.shape == (len(toy.mocap_names), 3)
    q = np.asarray(world.mocap_quat)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-3)


@FUZZ
@given(data=st.data(), contacts=st.one_of(st.booleans(), scalars))
def test_forward_checks_posture_world_and_flags(toy, data, contacts):
    """One posture: a valid one runs (op by op, always the same shapes), anything else is refused by name."""
    q = data.draw(postures())
    world = data.draw(worlds(toy))
    r = ours(nj.forward, toy, q, world, contacts=contacts)
    if built_ok(r):
        assert isinstance(r, nj.Poses) and np.all(np.isfinite(np.asarray(r.frame_pos)))
        assert safe_shape(q) == (3,) and np.all(np.isfinite(np.asarray(q, np.float64)))


@pytest.fixture(scope="module")
def fk(toy):
    return nj.make_forward(toy)


@FUZZ
@given(data=st.data())
def test_make_forward_checks_postures_and_world_before_its_compiled_call(toy, fk, data):
    """Only one batch shape, (4, 3), can pass: one compile for the whole test."""
    other_batch = lambda v: (
        safe_shape(v) is not None and len(safe_shape(v)) == 2 and safe_shape(v) != (4, 3) and safe_shape(v)[1] == 3
    )
    Q = data.draw(st.one_of(postures(lead=(4,))).filter(lambda v: not other_batch(v)))
    world = data.draw(worlds(toy))
    r = ours(fk, Q, world)
    if built_ok(r):
        assert np.shape(Q) == (4, 3) and r.frame_pos.shape[0] == 4
    assert ours(nj.make_forward, None).__class__ is nj.InvalidParameterError


@pytest.fixture(scope="module")
def stubbed(toy, cost):
    """A solver whose compiled functions are stubs: every call stops at them."""
    s = nj.Solver(toy, cost, popsize=8, max_evals=64, polish="lbfgs", polish_steps=2)
    s._one = s._many = s._eval = s._polish_many = stub
    return s


param_edits = st.one_of(
    st.none(),
    st.just({}),
    st.just([1, 2]),
    st.text(max_size=3),
    st.builds(lambda t, v: {t: v}, st.one_of(st.sampled_from(["home", "pos", "aim"]), names), values),
)


@FUZZ
@given(
    data=st.data(),
    seed=seeds,
    key=st.one_of(st.none(), st.just(jax.random.key(1)), values, st.just(jax.random.split(jax.random.key(0), 3))),
)
def test_solve_checks_start_seed_key_and_problem_before_compiling(toy, stubbed, data, seed, key):
    q0 = data.draw(st.one_of(st.none(), postures()))
    world, params, weights = data.draw(worlds(toy)), data.draw(param_edits), data.draw(param_edits)
    r = checked(stubbed.solve, q0, seed=seed, key=key, world=world, params=params, weights=weights)
    if isinstance(r, Reached):
        q, k, problem, _ = r.payload
        assert q.shape == (3,) and jax.dtypes.issubdtype(k.dtype, jax.dtypes.prng_key) and k.shape == ()
        assert_clean((q, problem))
        solved_world_is_valid(toy, problem.world)
    else:
        assert isinstance(r, NGIKError)


def batched_problems(toy, solver, n):
    one = solver.problem()
    good = solver.stack([one] * n)
    nan_world = good._replace(world=nj.World(np.full((n, 2, 3), np.nan), good.world.mocap_quat))
    bad_weight = good._replace(weights={**good.weights, "home": -np.ones(n)})
    return st.one_of(
        st.none(),
        st.just(good),
        st.just(solver.stack([one] * (n + 1))),
        st.just(one),
        st.just(nan_world),
        st.just(bad_weight),
        st.just({}),
        values,
        st.just(good._replace(params={})),
        st.just(good._replace(world=None)),
    )


@FUZZ
@given(data=st.data(), seed=seeds, method=st.sampled_from(["solve_batch", "polish", "evaluate"]))
def test_batched_calls_check_starts_keys_and_problems_before_compiling(toy, stubbed, data, seed, method):
    q0 = data.draw(st.one_of(postures(lead=(2,)), postures()))
    if method == "evaluate":
        problem = data.draw(
            st.one_of(
                st.none(),
                st.just(stubbed.problem()),
                st.just({}),
                values,
                st.just(stubbed.problem()._replace(weights={"home": np.nan})),
                st.just(stubbed.stack([stubbed.problem()] * 2)),
            )
        )
        r = checked(stubbed.evaluate, q0, problem)
    else:
        problems = data.draw(batched_problems(toy, stubbed, 2))
        if method == "solve_batch":
            keys = data.draw(st.one_of(st.none(), st.just(jax.random.split(jax.random.key(0), 2)), values))
            r = checked(stubbed.solve_batch, q0, seed=seed, keys=keys, problems=problems)
        else:
            r = checked(stubbed.polish, q0, problems=problems)
    if isinstance(r, Reached):
        assert_clean(r.payload)
    else:
        assert isinstance(r, NGIKError)


@FUZZ
@given(
    items=st.one_of(st.just([]), values, st.lists(st.one_of(st.none(), st.integers()), min_size=1, max_size=2)),
    world=st.data(),
)
def test_problem_and_stack_check_their_input(toy, stubbed, items, world):
    w = world.draw(worlds(toy))
    p = ours(stubbed.problem, w)
    if built_ok(p):
        solved_world_is_valid(toy, p.world)
    assert isinstance(ours(stubbed.stack, items), NGIKError)


@FUZZ
@given(
    kw=st.dictionaries(
        st.sampled_from(
            [
                "popsize",
                "max_evals",
                "patience_evals",
                "sigma_tol",
                "noise_std",
                "limit_penalty",
                "polish",
                "polish_steps",
                "polish_trials",
                "polish_shrink",
                "polish_lr",
                "polish_memory",
                "polish_gradient",
                "devices",
                "optimizer_params",
                "sigma0",
                "eta",
            ]
        ),
        st.one_of(scalars, values, names, st.integers(-3, 400)),
        max_size=4,
    ),
    robot=st.sampled_from(["toy", None, "arm", 3]),
)
def test_every_solver_setting_is_checked(toy, cost, kw, robot):
    r = ours(nj.Solver, toy if robot == "toy" else robot, cost, **kw)
    if built_ok(r):
        s = r.settings
        assert isinstance(s["max_evals"], int) and s["max_evals"] >= r.optimizer.popsize
        for k in ("sigma_tol", "noise_std", "limit_penalty"):
            assert isinstance(s[k], float) and np.isfinite(np.float32(s[k])) and s[k] >= 0


@FUZZ
@given(
    names_=st.one_of(st.just(["a", "b", "c"]), st.lists(names, max_size=3), st.text(max_size=3), scalars),
    A=st.one_of(shaped((3, 3)), values),
    b=st.one_of(shaped((3,)), values),
    home=st.one_of(st.none(), shaped((3,), st.floats(-4, 4)), values),
    hold=st.one_of(st.none(), values, names),
    name=st.one_of(st.none(), names, scalars),
    motors=st.one_of(st.none(), st.just(["j0", "j2"]), st.lists(names, max_size=3), names),
)
def test_load_robot_coupling_home_hold_and_names(toy, names_, A, b, home, hold, name, motors):
    kw = dict(coupling=(names_, A, b)) if motors is None else dict(motors=motors)
    r = ours(nj.load_robot, toy.mj_model, home=home, hold=hold, name=name, **kw)
    if built_ok(r):
        assert np.all(np.isfinite(r.coupling.A)) and np.all(np.isfinite(r.coupling.b))
        assert np.all((r.lower <= r.home) & (r.home <= r.upper)) and isinstance(r.name, str)


@FUZZ
@given(
    name=st.one_of(st.sampled_from(sorted(nj.OPTIMIZERS)), names),
    dim=st.one_of(st.integers(-2, 50), scalars),
    popsize=st.one_of(st.none(), st.integers(-2, 10**9), scalars),
    polish=st.one_of(st.sampled_from(["none", "lbfgs", "adam", "newton"]), names),
    pkw=st.dictionaries(st.sampled_from(["steps", "trials", "shrink", "lr", "memory"]), scalars, max_size=2),
    devices=st.one_of(st.just("auto"), st.integers(-2, 4), scalars, names, st.lists(st.integers(), max_size=2)),
)
def test_optimizer_polish_and_device_settings(name, dim, popsize, polish, pkw, devices):
    opt = ours(nj.make_optimizer, name, dim, **({} if popsize is None else {"popsize": popsize}))
    if built_ok(opt):
        assert opt.dim == dim and opt.popsize >= 1
    ours(nj.polish.polish_settings, polish, **pkw)
    p = ours(nj.BatchPlacement, devices)
    if built_ok(p):
        assert p.n_devices >= 1


# ------------------------------------------------------------------ roadmap constructors
from roadmap import EdgeChecker, Grower, GrowSettings, MapSpec  # noqa: E402

GROW_FIELDS = [f.name for f in __import__("dataclasses").fields(GrowSettings)]


@FUZZ
@given(
    kw=st.dictionaries(
        st.sampled_from(GROW_FIELDS), st.one_of(scalars, values, names, st.integers(-3, 10**8)), max_size=4
    )
)
def test_grow_settings_fields_are_checked(kw):
    s = ours(GrowSettings, **kw)
    if built_ok(s):
        for f in GROW_FIELDS:
            v = getattr(s, f)
            assert v is None or isinstance(v, bool | int | float | str), (f, v)
            if isinstance(v, float):
                assert np.isfinite(v) and v >= 0, (f, v)
        s.fingerprint()  # JSON-able


@pytest.fixture(scope="module")
def task2(toy):
    return tasks.position(toy, "tip", mask=(1, 1, 0))


@FUZZ
@given(
    data=st.data(),
    lower=st.one_of(st.just((0.2, -0.3)), values),
    upper=st.one_of(st.just((0.8, 0.3)), values),
    spacing=st.one_of(st.just(0.1), scalars, values),
    smooth=st.one_of(st.just(0.3), scalars),
    weight=st.one_of(st.just(1.0), scalars),
    scene=st.one_of(st.just(""), names),
    free=st.one_of(st.just(()), st.just(["j0"]), names, st.lists(names, max_size=2)),
    pairs=st.one_of(st.booleans(), scalars),
    robot=st.sampled_from(["toy", None, "toy_arm"]),
    name=st.one_of(st.just("m"), names),
)
def test_map_spec_arguments_are_checked(
    toy, cost, task2, data, lower, upper, spacing, smooth, weight, scene, free, pairs, robot, name
):
    world = data.draw(worlds(toy))
    start = data.draw(st.one_of(st.none(), postures()))
    spec = ours(
        MapSpec,
        name,
        toy if robot == "toy" else robot,
        cost,
        task2,
        lower,
        upper,
        spacing,
        smoothness=smooth,
        build_weight=weight,
        world=world,
        start=start,
        scene=scene,
        free_motors=free,
        check_pairs=pairs,
    )
    if built_ok(spec):
        assert np.all(np.isfinite(spec.lower)) and np.all(spec.lower < spec.upper) and spec.spacing > 0
        assert spec.world is None or isinstance(spec.world, nj.World)
        assert np.all(np.isfinite(spec.start)) and isinstance(spec.check_pairs, bool)


@pytest.fixture(scope="module")
def spec(toy, cost, task2):
    return MapSpec("m", toy, cost, task2, (0.2, -0.3), (0.8, 0.3), 0.1)


@FUZZ
@given(
    per_round=st.one_of(st.integers(1, 4), st.just(10**7), st.just(10**9)),
    popsize=st.one_of(st.integers(2, 16), st.just(10**5)),
    seed=seeds,
    resume=st.one_of(st.booleans(), scalars),
    checkpoint=st.one_of(st.none(), st.integers(), st.just(3.5)),
    roadmap=st.one_of(st.none(), st.just("map"), st.integers()),
)
def test_grower_refuses_rounds_beyond_the_machine_and_bad_grow_arguments(
    spec, per_round, popsize, seed, resume, checkpoint, roadmap
):
    settings = GrowSettings(
        problems_per_round=per_round, popsize=popsize, max_evals=max(popsize, 64), patience_evals=None, polish="none"
    )
    g = ours(Grower, spec, settings)
    if not built_ok(g):
        assert per_round * popsize >= 10**7 and "needs about" in str(g), g  # the memory estimate
        return
    g._solve_round = stub  # the first round would compile the solver
    r = checked(g.grow, seed=seed, resume=resume, checkpoint=checkpoint, roadmap=roadmap)
    if isinstance(r, Reached):
        _, seed_used, rnd = r.payload
        assert isinstance(seed_used, int) and 0 <= seed_used < 2**32 and rnd == 0


@FUZZ
@given(
    kw=st.dictionaries(
        st.sampled_from(["max_step", "check_pairs", "margin", "point_buckets", "devices", "max_points", "world"]),
        st.one_of(scalars, values, names, st.integers(-3, 10**6)),
        max_size=3,
    ),
    qa=postures(lead=(2,)),
    qb=postures(lead=(2,)),
    data=st.data(),
)
def test_edge_checker_settings_and_segments(toy, kw, qa, qb, data):
    c = ours(EdgeChecker, toy, **kw)
    if not built_ok(c):
        return
    c._run = stub
    r = checked(c.check, qa, qb, data.draw(worlds(toy)))
    if isinstance(r, Reached):
        assert_clean(r.payload[:3])


@FUZZ
@given(
    kw=st.dictionaries(
        st.sampled_from(
            ["k_connect", "join_slack", "velocity_limits", "max_step", "accel_limits", "max_worlds", "max_points"]
        ),
        st.one_of(scalars, values, st.integers(-3, 10**6)),
        max_size=3,
    ),
    roadmap=st.sampled_from(["map", None, 0]),
    checker=st.sampled_from(["free", None, 1]),
)
def test_planner_settings(kw, roadmap, checker):
    rm = small_roadmap() if roadmap == "map" else roadmap
    ours(Planner, rm, free if checker == "free" else checker, **kw)


def test_seeds_beyond_the_generators_are_refused_before_anything_runs(toy, cost, stubbed, spec):
    """-1 used to pass Solver.solve (a key) and fail NumPy's generator after round 1 of a build; 2**40 gave the
    key of seed 0 (JAX keeps 32 bits); 2**64 was an OverflowError."""
    solve_function = nj.solve  # the function (the module is ngik_jax.solver, so nothing shadows it)
    assert callable(solve_function)

    for seed in (-1, 2**32, 2**40, 2**64, 1.5, "0", True):
        with pytest.raises(nj.InvalidParameterError, match="seed"):
            stubbed.solve(seed=seed)
        with pytest.raises(nj.InvalidParameterError, match="seed"):
            solve_function(toy, cost, seed=seed)
        g = Grower(spec, GrowSettings(problems_per_round=2, popsize=8, max_evals=64, polish="none"))
        with pytest.raises(nj.InvalidParameterError, match="seed"):
            g.grow(seed=seed)


robots_ = st.one_of(st.just("toy"), st.none(), st.integers(), st.text(max_size=3), st.just({}))


@FUZZ
@given(
    robot=robots_,
    kind=st.sampled_from(
        sorted(COST_BUILDERS)
        + [
            "joint_inequalities",
            "object_position",
            "object_pointing",
            "cables",
            "table3",
            "default_world",
            "move",
            "forward",
            "solver",
            "task_position",
            "task_motor",
        ]
    ),
    a=st.one_of(names, values),
    b=values,
)
def test_every_constructor_refuses_what_is_not_a_robot(toy, cost, robot, kind, a, b):
    r = toy if robot == "toy" else robot
    calls = {
        "joint_inequalities": lambda: costs.joint_inequalities(r, ["j0", "j1"] if isinstance(a, str) else a, b),
        "object_position": lambda: nj.collection.object_point_position(r, "tip", "ball", b),
        "object_pointing": lambda: nj.collection.object_point_pointing(r, "tip", "ball", (0, 0, 0.1), axis=b),
        "cables": lambda: nj.robots.icub_shoulder_cables(r),
        "table3": lambda: nj.collection.table3_posture1(r) if r is not None else None,
        "default_world": lambda: nj.default_world(r),
        "move": lambda: nj.move(r, nj.default_world(toy), "ball", pos=b),
        "forward": lambda: nj.forward(r, np.zeros(3)) if robot != "toy" else None,
        "solver": lambda: nj.Solver(r, cost),
        "task_position": lambda: tasks.position(r, a),
        "task_motor": lambda: tasks.motor(r, a),
    }
    fn = calls.get(kind) or (lambda: COST_BUILDERS[kind](r, a, b, (1, 1, 1), 1.0))
    out = ours(fn)
    if robot != "toy":
        assert isinstance(out, NGIKError) or out is None, (kind, out)


@FUZZ
@given(
    n=st.one_of(st.integers(-3, 5), st.just(10**13), scalars),
    rng=st.sampled_from(["rng", 0, None]),
    lookup=st.sampled_from(["frame", "motor", "geom", "mocap"]),
    name=names,
    optimizer=st.one_of(names, st.lists(st.text(max_size=2), max_size=2)),
)
def test_robot_helpers_and_registries(toy, n, rng, lookup, name, optimizer):
    r = ours(toy.random_postures, np.random.default_rng(0) if rng == "rng" else rng, n)
    if built_ok(r):
        assert r.shape == (n, 3) and np.all((toy.lower <= r) & (r <= toy.upper))
    i = ours(getattr(toy, lookup), name)
    assert built_ok(i) and isinstance(i, int) or isinstance(i, nj.UnknownNameError)
    ours(nj.make_optimizer, optimizer, 3)
    assert isinstance(ours(nj.enable_compilation_cache, 3), nj.InvalidParameterError)


@FUZZ
@given(
    data=st.data(),
    kw=st.dictionaries(
        st.sampled_from(
            [
                "max_evals",
                "patience_evals",
                "sigma_tol",
                "noise_std",
                "limit_penalty",
                "history_len",
                "improve_rtol",
                "has_aux",
                "lower",
                "upper",
                "params",
            ]
        ),
        st.one_of(scalars, values, st.integers(-3, 10**10)),
        max_size=3,
    ),
    key=st.one_of(st.just(jax.random.key(0)), st.just(jax.random.PRNGKey(0)), values),
    objective=st.sampled_from(["sphere", None, 3]),
    optimizer=st.sampled_from(["xnes", None, "x"]),
)
def test_minimize_checks_everything_before_its_compiled_run(monkeypatch, data, kw, key, objective, optimizer):
    from ngik_jax.optimizers import driver

    monkeypatch.setattr(driver, "_run", stub)
    opt = nj.make_optimizer("xnes", 2, popsize=8) if optimizer == "xnes" else optimizer
    fn = (lambda X, d: jnp.sum(X**2, -1)) if objective == "sphere" else objective
    x0 = data.draw(postures(n=2))
    r = checked(nj.minimize, opt, fn, x0, key, **kw)
    assert isinstance(r, Reached | NGIKError), r
    if isinstance(r, Reached):
        assert np.all(np.isfinite(np.asarray(x0, np.float64)))


def test_what_issue_16_found_is_refused_by_name(toy, cost, fk, stubbed, spec):
    """The failures the issue lists, each once (they reached NumPy, JAX or a later round before)."""
    w0 = nj.default_world(toy)
    cases = [
        (lambda: nj.forward(toy, np.zeros(2)), nj.ShapeError, r"shape \(3,\)"),  # was dot_general's TypeError
        (lambda: fk(np.zeros((4, 2)), w0), nj.ShapeError, r"\(\.\.\., 3\)"),
        (lambda: nj.forward(toy, [np.nan, 0, 0]), nj.InvalidParameterError, "NaN"),  # was NaN poses
        (lambda: toy.check_posture([[0, 0, 0], [0, 0]]), nj.InvalidParameterError, "ragged"),  # NumPy's ValueError
        (lambda: stubbed.solve(world={}), nj.InvalidParameterError, "World"),
        (
            lambda: stubbed.solve(world=nj.World(w0.mocap_pos * np.nan, w0.mocap_quat)),
            nj.InvalidParameterError,
            "mocap_pos contains NaN",
        ),  # was solved silently
        (
            lambda: MapSpec("m", toy, cost, spec.task, (0, 0), (1, 1), 0.1, world="table"),
            nj.InvalidParameterError,
            "World",
        ),  # was accepted, failing inside a round
        (lambda: GrowSettings(noise_std="x"), nj.InvalidParameterError, "noise_std"),  # was a TypeError
        (lambda: GrowSettings(target_coverage="x"), nj.InvalidParameterError, "target_coverage"),
        (lambda: GrowSettings(predict="no"), nj.InvalidParameterError, "predict"),  # was accepted
        (lambda: nj.load_robot(TOY_XML, home=[5.0, 0, 0]), nj.InvalidParameterError, "within the motor limits"),
        (
            lambda: nj.load_robot(toy.mj_model, coupling=(["a", "b", "c"], np.full((3, 3), np.nan), np.zeros(3))),
            nj.InvalidParameterError,
            "coupling A must be finite",
        ),
        (lambda: nj.load_robot(TOY_XML, motors=0), nj.InvalidParameterError, "motors"),  # found here: a TypeError
        (
            lambda: Grower(spec, GrowSettings(problems_per_round=10**8, popsize=8, max_evals=64, polish="none")),
            nj.InvalidParameterError,
            "problems_per_round=100000000 .* needs about",
        ),  # 10**7 was an OOM kill
        (lambda: Planner(small_roadmap(), free, velocity_limits=""), nj.InvalidParameterError, "velocity_limits"),
        (lambda: tasks.angle(toy, "tip", "ball", axes=(np.inf, 1)), nj.InvalidParameterError, "axes"),  # Overflow
        (lambda: toy.random_postures(np.random.default_rng(0), -1), nj.InvalidParameterError, "n must be"),
        (lambda: nj.make_optimizer(["xnes"], 3), nj.UnknownNameError, "optimizer"),  # unhashable: a TypeError
    ]
    for fn, kind, pattern in cases:
        with pytest.raises(kind, match=pattern):
            fn()


def test_strings_and_booleans_are_no_numbers(toy, cost, stubbed):
    """Issue 26: strings and booleans where a number goes were taken as 1.0, 3.0..."""
    good = stubbed.stack([stubbed.problem()] * 2)
    weight = r"weight of term '{}' must be a number, got {}"
    cases = [
        (lambda: costs.position(toy, "tip", (0, 0, 0), weight="1.0"), weight.format("position", "'1.0'")),
        (lambda: costs.position(toy, "tip", (0, 0, 0), weight=True), weight.format("position", "True")),
        (lambda: costs.home_posture(toy, weight=np.True_), weight.format("home_posture", "")),
        (lambda: cost.with_weights(pos="3"), weight.format("pos", "'3'")),
        (lambda: nj.compose(a=costs.home_posture(toy), weights={"a": "2"}), weight.format("a", "'2'")),
        (lambda: stubbed.solve(np.zeros(3), weights={"pos": "10"}), weight.format("pos", "'10'")),
        (
            lambda: stubbed.solve_batch(
                np.zeros((2, 3)), problems=good._replace(weights={**good.weights, "pos": np.array(["1", "2"])})
            ),
            r"problems.weights\['pos'\] holds NaN, infinite or non-numeric",
        ),
        (
            lambda: stubbed.solve_batch(
                np.zeros((2, 3)), problems=good._replace(weights={**good.weights, "pos": np.ones(2, bool)})
            ),
            r"problems.weights\['pos'\] must be numbers, not booleans",
        ),
        (
            lambda: toy.check_posture([True, False, True]),
            r"posture for 'toy_arm' must be numeric \(numbers, not booleans\)",
        ),
        (lambda: nj.forward(toy, np.ones(3, bool)), "not booleans"),
    ]
    for fn, pattern in cases:
        with pytest.raises(nj.InvalidParameterError, match=pattern):
            fn()
    assert toy.check_posture([1, 0, 1]).tolist() == [1.0, 0.0, 1.0]  # integers are numbers
    assert float(cost.with_weights(pos=np.float32(3))["pos"]) == 3.0


def test_booleans_inside_lists_and_parameters_are_no_numbers(toy, cost, stubbed):
    """Issue 26, left over: a list mixing booleans and numbers converted silently ([True, 1.0] -> [1.0, 1.0]),
    and bool arrays were taken as a term's parameters (True -> 1.0)."""
    posture = r"posture for 'toy_arm' must be numeric \(numbers, not booleans\)"
    param = r"parameter \['target'\] of term 'pos' must be numbers \(float32\), not booleans"
    cases = [
        (lambda: toy.check_posture([True, 1.0, 0.0]), posture),
        (lambda: toy.check_posture([0.0, 1.0, np.False_]), posture),
        (lambda: toy.check_posture([[0.0, 1.0, 2.0], [0.5, 0.5, True]]), posture),  # a batch, deep inside
        (lambda: toy.check_posture((np.zeros(1), np.ones(1, bool), np.zeros(1))), posture),
        (lambda: nj.forward(toy, [1.0, True, 0.0]), "not booleans"),
        (lambda: cost.with_params(pos={"target": np.ones(3, bool)}), param),
        (lambda: cost.with_params(pos={"target": jnp.array([True, False, True])}), param),
        (lambda: stubbed.solve(np.zeros(3), params={"pos": {"target": np.ones(3, bool)}}), param),
        (lambda: cost.with_weights(pos=np.ones((), bool)), r"weight of term 'pos' must be a number"),
        (lambda: cost.with_weights(pos=jnp.array(True)), r"weight of term 'pos' must be a number"),
    ]
    for fn, pattern in cases:
        with pytest.raises(nj.InvalidParameterError, match=pattern):
            fn()
    assert toy.check_posture([1, 0.5, np.float32(2)]).tolist() == [1.0, 0.5, 2.0]  # numbers of any kind pass
    assert np.asarray(cost.with_params(pos={"target": np.array([1, 0, 1])})["pos"]["target"]).tolist() == [1, 0, 1]

    def masked(poses, q, world, p):  # a term of one's own may take booleans: where its defaults are booleans
        return jnp.sum(jnp.where(p["on"], q, 0.0) ** 2)

    own = nj.compose(m=costs.term(masked, {"on": jnp.ones(3, bool)}))
    assert np.asarray(own.with_params(m={"on": np.array([True, False, True])})["m"]["on"]).tolist() == [1, 0, 1]


def test_a_task_returning_another_dimension_than_it_declares_is_named():
    """Issue 26: declared 3, returning 2 was a reshape TypeError from inside JAX."""

    def two(poses, q, world, p):
        return q[:2]

    wrong = tasks.task(two, 3, labels=["a", "b", "c"])
    message = r"task function custom '.*two' \(a, b, c\) declares dimension 3 but returned shape \(2,\)"
    with pytest.raises(nj.ShapeError, match=message):
        wrong(None, jnp.zeros(3), None)
    with pytest.raises(nj.ShapeError, match=message):  # at trace time, inside jit and vmap
        jax.jit(jax.vmap(lambda q: wrong(None, q, None)))(jnp.zeros((4, 3)))
    with pytest.raises(nj.ShapeError, match=r"returned a dict"):
        tasks.task(lambda *a: {"x": 1.0}, 1)(None, jnp.zeros(3), None)
    assert tasks.task(two, 2)(None, jnp.arange(3.0), None).tolist() == [0.0, 1.0]


URDF_ONE_JOINT = """<robot name="one"><link name="base"/>
<link name="arm"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
<visual><geometry><sphere radius="0.1"/></geometry></visual></link>
<joint name="swing" type="{kind}"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
<limit lower="{lower}" upper="{upper}" effort="1" velocity="1"/></joint></robot>"""


@pytest.mark.parametrize(
    "source, message",
    [
        (TOY_XML.replace('range="-2.5 2.5"/>', 'range="2 -2"/>', 1), r"joint 'j1' has an inverted range \[2, -2\]"),
        (TOY_XML.replace('range="-3 3"', 'range="1 1"'), r"joint 'j0' has an empty range \[1, 1\]"),
        (URDF_ONE_JOINT.format(kind="revolute", lower=1, upper=-1), r"joint 'swing' has an inverted range \[1, -1\]"),
        (URDF_ONE_JOINT.format(kind="prismatic", lower=0.5, upper=-0.5), r"joint 'swing' has an inverted range"),
    ],
    ids=["mjcf inverted", "mjcf empty", "urdf revolute", "urdf prismatic"],
)
def test_inverted_and_empty_joint_ranges_are_refused_naming_the_joint(source, message):
    """MuJoCo compiles such a joint as unlimited (the robot had [-pi, pi], silently)."""
    with pytest.raises(nj.ModelError, match=message):
        nj.load_robot(source)
    model = nj.load_robot(URDF_ONE_JOINT.format(kind="revolute", lower=-1, upper=1))  # the right way round
    assert model.lower.tolist() == [-1.0] and model.upper.tolist() == [1.0]


@FUZZ
@given(lo=st.floats(-4, 4, allow_subnormal=False), hi=st.floats(-4, 4, allow_subnormal=False))
def test_random_joint_ranges_load_as_declared_or_are_refused_by_name(lo, hi):
    """Any declared range of j1: a robot with exactly that range, or (inverted, empty) a ModelError naming j1."""
    r = ours(nj.load_robot, TOY_XML.replace('range="-2.5 2.5"/>', f'range="{lo!r} {hi!r}"/>', 1))
    if lo < hi:
        if built_ok(r):
            assert (r.lower[1], r.upper[1]) == (lo, hi)
        else:
            assert "range" not in str(r), r  # refused for another reason (the home posture outside it)
    elif lo == hi == 0.0:  # MuJoCo's "no range": an unlimited hinge
        assert built_ok(r) and (r.lower[1], r.upper[1]) == (-np.pi, np.pi)
    else:
        assert isinstance(r, nj.ModelError) and "joint 'j1'" in str(r) and "range" in str(r), r
