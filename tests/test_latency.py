"""Compile-time guards: a new batch size within a bucket reuses the compiled solve, and the solve program stays small."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import ngik_jax as nj
from ngik_jax.sharding import bucket_size


def test_bucket_sizes_cover_every_batch_with_little_padding():
    sizes = np.arange(1, 5000)
    got = np.array([bucket_size(n) for n in sizes])
    assert np.all(got >= sizes)
    assert np.all(got[:8] == sizes[:8])
    assert np.all(got <= np.ceil(1.25 * sizes))  # at most a quarter padding
    assert len(set(got[(sizes > 64) & (sizes <= 128)])) == 4  # four programs per doubling
    assert np.all(np.diff(got) >= 0)


@pytest.fixture(scope="module")
def arm_solver():
    robot = nj.robots.two_link_arm()
    cost = nj.compose(reach=nj.costs.position(robot, "tip", (0.3, 0.4, 0.0)))
    return robot, nj.Solver(robot, cost, popsize=16, max_evals=320)


def _compiles(fn) -> int:
    """How many XLA compilations ``fn()`` triggers (JAX's compile-time monitoring events)."""
    count = [0]

    def listener(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            count[0] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        fn()
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    return count[0]


def test_a_new_batch_size_within_a_bucket_does_not_recompile(arm_solver):
    robot, solver = arm_solver
    rng = np.random.default_rng(0)
    q = lambda n: rng.uniform(robot.lower, robot.upper, (n, robot.n_motors))  # noqa: E731
    first = solver.solve_batch(q(9), seed=1)  # bucket 10: compiles
    assert first.q.shape == (9, robot.n_motors)
    assert bucket_size(9) == bucket_size(10) == 10
    again = _compiles(lambda: solver.solve_batch(q(10), seed=2))
    assert again == 0, f"a batch of 10 after one of 9 (one bucket) compiled {again} program(s)"
    # the padding changes no result: the 9 problems alone give what they give in a batch of 10
    Q = q(10)
    whole = solver.solve_batch(Q, seed=3)
    part = solver.solve_batch(Q[:9], seed=3)
    np.testing.assert_array_equal(part.q, whole.q[:9])
    np.testing.assert_array_equal(part.cost, whole.cost[:9])


def test_the_memory_estimate_counts_the_padded_batch(arm_solver):
    _, solver = arm_solver
    per_problem = solver.batch_bytes(1)
    assert solver.batch_bytes(8) == 8 * per_problem  # up to 8: no padding
    assert solver.batch_bytes(9) == solver.batch_bytes(10) == 10 * per_problem  # 9 runs as a batch of 10


def test_the_solve_program_stays_small():
    """The iCub's reach solve lowers to at most a recorded size: a regression here is a compile-time regression.

    Measured 2026-12-24 (xNES, population 300, the README's reach cost):
    6 356 lines of StableHLO, 5 990 at 1b7f69b; 4 128 once the tree
    kinematics' depths ran as loops (``treefk``'s ``loop="auto"``). The bound
    leaves some 6 % headroom: growth fails here.
    """
    robot = nj.robots.icub()
    cost = nj.compose(
        home=nj.costs.home_posture(robot),
        collision=nj.costs.collision(robot, weight=10.0),
        reach=nj.costs.position(robot, "l_palm", (0.25, 0.2, 0.15), weight=1e4),
    )
    lines = nj.Solver(robot, cost, max_evals=3000).lower_solve().as_text().count("\n")
    assert lines < 4_400, f"the solve program grew to {lines} lines of StableHLO (bound 4 400)"
