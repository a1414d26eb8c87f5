"""Grow a small map on the toy arm in its own process (for tests/test_reliability.py).

    python tests/_grow_script.py CHECKPOINT OUT.trm [--rounds N] [--seed S]
                                 [--resume] [--pause-round R]

Checkpoints every round and saves the connected map to OUT.trm. With
``--pause-round R`` the solve of round R (0-based, counted from the first
round this process runs) prints ``in-flight R`` and then hangs, so a test can
kill or interrupt the build with a round in flight. An interrupted build
(Ctrl-C / SIGTERM) prints one line to stderr and exits with 128 + the signal
number, like a shell; any other exception is left to Python (a traceback).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import ngik_jax as nj
from ngik_jax import costs, tasks
from roadmap import io as rio
from roadmap.grower import Grower, GrowInterrupted
from roadmap.settings import GrowSettings
from roadmap.spec import MapSpec

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from conftest import TOY_XML

SETTINGS = {
    "problems_per_round": 4,
    "popsize": 16,
    "max_evals": 1120,
    "patience_evals": 240,
    "sigma0": 0.3,
    "target_coverage": 1.0,
    "patience_rounds": 100,
    "connect_k": 3,
}


def grower(rounds: int, **settings) -> Grower:
    toy = nj.load_robot(TOY_XML)
    world = nj.move(toy, nj.default_world(toy), "ball", pos=(0.55, 0.1, 0.5))
    h = nj.compose(
        home=costs.home_posture(toy, weight=0.01),
        level=costs.position(toy, "tip", (0, 0, 0.5), mask=(0, 0, 1), weight=100.0),
        collision=costs.collision(toy),
    )
    spec = MapSpec(
        "reach", toy, h, tasks.position(toy, "tip", mask=(1, 1, 0)), (0.3, -0.3), (0.8, 0.3), 0.1, world=world
    )
    return Grower(spec, GrowSettings(max_rounds=rounds, **{**SETTINGS, **settings}))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("out")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--pause-round", type=int, default=None)
    args = ap.parse_args()
    g = grower(args.rounds)
    if args.pause_round is not None:
        solve, calls = g.solver.solve_batch, [0]

        def paused(*a, **k):
            if calls[0] == args.pause_round:
                print(f"in-flight {calls[0]}", flush=True)
                time.sleep(300)
            calls[0] += 1
            return solve(*a, **k)

        g.solver.solve_batch = paused
    try:
        rm, stats = g.grow(seed=args.seed, checkpoint=args.checkpoint, resume=args.resume)
    except GrowInterrupted as e:
        print(f"grow: {e}", file=sys.stderr)
        return 128 + signal.Signals[e.signal].value
    rio.save(rm, args.out)
    print(f"done rounds={stats.rounds} nodes={stats.nodes} edges={stats.edges} stop={stats.stop_reason}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
