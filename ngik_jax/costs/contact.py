"""The collision term (the paper's Table I): penetrating declared contact pairs, with a smooth stand-in."""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from ngik_jax import checks
from ngik_jax.costs.core import Term, check_weight
from ngik_jax.errors import InvalidParameterError, unknown_name
from ngik_jax.geometry import _frames as fr

__all__ = ["collision"]


def _pair_mask(robot, ignore: Sequence[str]) -> np.ndarray:
    """1 for declared pairs that involve none of the ignored geoms/bodies."""
    m = robot.mj_model
    bad_geoms: set[int] = set()
    body_names = {m.body(i).name: i for i in range(m.nbody)}
    geom_names = {m.geom(i).name: i for i in range(m.ngeom) if m.geom(i).name}
    for name in ignore:
        if name in geom_names:
            bad_geoms.add(geom_names[name])
        elif name in body_names:
            root = body_names[name]
            for g in range(m.ngeom):
                b = int(m.geom_bodyid[g])
                while b != 0 and b != root:
                    b = int(m.body_parentid[b])
                if b == root:
                    bad_geoms.add(g)
        else:
            raise unknown_name("geom or body", name, list(body_names) + list(geom_names))
    keep = [not (int(a) in bad_geoms or int(b) in bad_geoms) for a, b in zip(robot.pairs.geom1, robot.pairs.geom2)]
    return np.asarray(keep, dtype=np.float32)


def collision(
    robot,
    *,
    depth_weight: float = 0.0,
    margin: float = 0.0,
    ignore: Sequence[str] = (),
    weight: float = 1.0,
    barrier: float = 0.0,
) -> Term:
    """Number of penetrating contact pairs: a hard, discrete term.

    ``#{pairs: dist < margin} + depth_weight * sum(max(0, margin - dist))``
    over the declared pairs.

    The count is not differentiable. For the gradient polish of
    :class:`~ngik_jax.Solver` the term has a smooth surrogate when
    ``depth_weight > 0`` or ``barrier > 0``: the depth part plus, with a
    barrier ``b``, ``sum((max(0, b - (dist - margin)) / b)^2)`` (zero for
    pairs farther than ``b`` beyond the margin, one at contact). Without one
    (the default) the polish does not differentiate through the contacts at
    all (on the CPU that gradient costs some hundred evaluations) and relies
    on its check: no step that adds a contact is ever taken.

    Args:
      robot: the robot.
      depth_weight: weight of the summed penetration depth (1/m), >= 0.
      margin: safety margin (m), >= 0: pairs closer than this count as contacts.
      ignore: names of geoms or bodies (with their subtrees) whose pairs are
        left out, e.g. ``("box",)`` while holding the box (one name may be
        given as a plain string).
      weight: the term's weight.
      barrier: width (m) of the surrogate's barrier, >= 0 (0: none).

    Returns:
      A hard :class:`Term` that reads ``poses.contact_dist``.

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> t, q, world = nj.costs.collision(arm), np.zeros(2), nj.default_world(arm)
      >>> float(t.fn(nj.forward(arm, q, world), q, world, t.params))
      0.0
      >>> world = nj.move(arm, world, "ball", pos=(0.2, 0.0, 0.0))     # onto the upper link
      >>> float(t.fn(nj.forward(arm, q, world), q, world, t.params))
      1.0
      >>> free = nj.costs.collision(arm, ignore="upper")               # its pairs left out
      >>> float(free.fn(nj.forward(arm, q, world), q, world, free.params))
      0.0
    """
    checks.check_robot(robot)
    if robot.npair == 0:
        raise InvalidParameterError(f"robot {robot.name!r} declares no contact pairs")
    ignore = (ignore,) if isinstance(ignore, str) else ignore
    if not isinstance(ignore, Sequence | set | frozenset) or not all(isinstance(n, str) for n in ignore):
        raise InvalidParameterError(f"collision ignore must be a geom or body name or a list of them, got {ignore!r}")
    ignore = tuple(ignore)
    mask = _pair_mask(robot, ignore)
    params = {
        "mask": jnp.asarray(mask),
        "margin": jnp.float32(fr.nonnegative(margin, "collision margin")),
        "depth_weight": jnp.float32(fr.nonnegative(depth_weight, "collision depth_weight")),
    }

    width = fr.nonnegative(barrier, "collision barrier")

    def fn(poses, q, world, p):
        d = poses.contact_dist
        count = jnp.sum(p["mask"] * (d < p["margin"]))
        depth = jnp.sum(p["mask"] * jnp.maximum(p["margin"] - d, 0.0))
        return count + p["depth_weight"] * depth

    def surrogate(poses, q, world, p):
        d = poses.contact_dist
        out = p["depth_weight"] * jnp.sum(p["mask"] * jnp.maximum(p["margin"] - d, 0.0))
        if width > 0:
            out = out + jnp.sum(p["mask"] * (jnp.maximum(width - (d - p["margin"]), 0.0) / width) ** 2)
        return out

    spec = {"kind": "collision", "ignore": list(ignore), "margin": float(margin), "depth_weight": float(depth_weight)}
    if width > 0:
        spec["barrier"] = float(width)
    return Term(
        fn,
        params,
        check_weight(weight, "collision"),
        hard=True,
        needs_contacts=True,
        spec=spec,
        surrogate=surrogate if (width > 0 or float(params["depth_weight"]) > 0) else None,
        # count, depth and barrier are all flat for pairs farther than margin + width
        contact_range=lambda p: p["margin"] + width,
    )
