"""Pictures of task maps: one map of a roadmap drawn in its task space.

:func:`plot_map` draws a map's nodes (coloured by their cost), its edges
(thin lines), the task-space box it was grown in and a planned path, as a
matplotlib figure on its own Agg canvas (pyplot and the global backend are
untouched) or into the caller's axes, saved as a PNG when a path is given.
Pictures of the robot itself (posture strips, GIFs) are :mod:`roadmap.render`'s.

Like the rest of :mod:`roadmap`'s host side, this module never imports jax
(nor MuJoCo): it reads a saved map's arrays only.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colors as mcolors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from ngik_jax.errors import InvalidParameterError, ShapeError, UnknownNameError

from ..storing.graph import Roadmap

__all__ = ["plot_map"]

_PATH_COLOR = "#d62728"


def plot_map(
    roadmap: Roadmap,
    path: str | os.PathLike[str] | None = None,
    *,
    ax: Any = None,
    map: str | None = None,
    dims: Sequence[int] | None = None,
    path_nodes: Sequence[int] | None = None,
    goal: Any = None,
    start: Any = None,
    title: str | None = None,
) -> Path | Figure:
    """Draw one map of a roadmap in its task space; save it as a PNG or return the figure.

    Nodes are the task vectors ``t`` of the map's postures, coloured by their
    cost (with a colour bar; logarithmic when the costs span more than two
    decades); edges inside the map are thin grey lines; ``path_nodes`` (e.g.
    ``plan.nodes``) is drawn as a thick red polyline from ``start`` (a circle;
    the first path node when None) to the last path node (a square);
    ``goal`` is a star. The task-space box the map was grown in (from its
    description) is a dashed rectangle.

    With ``path`` the figure is written as a PNG and the path returned (what
    scripts and the ``trm`` command use); without it nothing is written and
    the :class:`matplotlib.figure.Figure` is returned, to edit, save or show
    (in Jupyter, ``display(fig)`` once IPython's matplotlib support is on,
    e.g. after ``%matplotlib inline``). With ``ax`` the map is drawn into
    those axes (e.g. one panel of ``plt.subplots``, shown by ``plt.show()``)
    and its colour bar added to their figure.

    Args:
      roadmap: the roadmap.
      path: the PNG file to write (parent folders are created), or None to
        write nothing.
      ax: matplotlib axes to draw into (3-D axes, ``projection="3d"``, for a
        3-D plot); None: a new figure of its own (7.2 x 6 inches).
      map: the map to draw; may be left out when the roadmap has one map.
      dims: task-space coordinates to draw: two (a 2-D plot, a projection
        when the task space has more) or three (a 3-D plot). Default:
        ``(0, 1)`` for 1- or 2-D task spaces, ``(0, 1, 2)`` otherwise.
      path_nodes: roadmap node ids of a path; nodes of other maps are left
        out of the drawing.
      goal: (m,) task-space goal point to mark, or None.
      start: (m,) task point of the path's start posture (e.g. home, which
        is not a node), or None.
      title: the title; default the map's name and size.

    Returns:
      The :class:`~pathlib.Path` of the written file when ``path`` is given,
      else the figure (the one holding ``ax`` when given).

    Raises:
      UnknownNameError: no such map, or a path node id out of range.
      InvalidParameterError: ``map`` left out with several maps; bad dims;
        ``ax`` not matplotlib axes, or 2-D axes for a 3-D plot (or 3-D axes
        for a 2-D one).
      ShapeError: ``goal`` of the wrong size.
    """
    name = _pick_map(roadmap, map)
    m = roadmap.task_dim(name)
    dims = _check_dims(dims, m)
    ids = roadmap.nodes_in_map(name)
    pts = np.asarray(roadmap.tasks[name])
    row = np.full(len(roadmap), -1, np.int64)
    row[ids] = np.arange(len(ids))
    segs = pts[row[_map_edges(roadmap, name)]] if len(ids) else np.zeros((0, 2, m))
    route = _path_points(roadmap, path_nodes, row, pts)
    goal_pt, start_pt = _goal_point(goal, m, "goal"), _goal_point(start, m, "start")
    if ax is None:
        fig = Figure(figsize=(7.2, 6.0), dpi=110, layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(projection="3d" if len(dims) == 3 else None)
    else:
        fig = _check_axes(ax, three=len(dims) == 3)
    desc = roadmap.meta.maps[name]
    box = _task_box(desc, m)
    if box is not None and len(dims) == 2 and dims[0] != dims[1]:
        _draw_box(ax, box, dims)
    _draw_map(fig, ax, pts, roadmap.costs[ids], segs, route, start_pt, goal_pt, dims, equal=_is_position(desc))
    labels = _axis_labels(desc, dims)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    if len(dims) == 3:
        ax.set_zlabel(labels[2])
    ax.set_title(title or _map_title(roadmap, name, len(ids), len(segs), m, dims))
    root = fig.figure  # the whole figure when ``ax`` sits in a subfigure
    return root if path is None else _save_figure(root, path)


def _check_axes(ax: Any, *, three: bool) -> Any:
    """The (sub)figure of the caller's axes, once they suit the plot (2-D or 3-D)."""
    from matplotlib.axes import Axes

    if not isinstance(ax, Axes):
        raise InvalidParameterError(f"ax must be matplotlib axes, got {type(ax).__name__}")
    if (ax.name == "3d") != three:
        want = 'a 3-D plot needs 3-D axes (projection="3d")' if three else "a 2-D plot needs 2-D axes"
        raise InvalidParameterError(f"{want}; got {ax.name!r} axes")
    return ax.figure


def _pick_map(roadmap: Roadmap, map: str | None) -> str:
    if not isinstance(roadmap, Roadmap):
        raise InvalidParameterError(f"expected a roadmap.Roadmap, got {type(roadmap).__name__}")
    return roadmap.pick_map(map)


def _check_dims(dims: Sequence[int] | None, m: int) -> tuple[int, ...]:
    if dims is None:
        return (0, 0) if m == 1 else ((0, 1) if m == 2 else (0, 1, 2))
    out = tuple(int(d) for d in dims)
    if len(out) not in (2, 3) or any(not 0 <= d < m for d in out):
        raise InvalidParameterError(f"dims must be 2 or 3 task coordinates in 0..{m - 1}, got {tuple(dims)}")
    return out


def _map_edges(roadmap: Roadmap, name: str) -> np.ndarray:
    """(E_map, 2) node pairs of the edges inside one map."""
    index = roadmap.map_names.index(name)
    return roadmap.edges[roadmap.edge_map_ids == index]


def _path_points(
    roadmap: Roadmap, path_nodes: Sequence[int] | None, row: np.ndarray, pts: np.ndarray
) -> np.ndarray | None:
    if path_nodes is None:
        return None
    nodes = np.asarray(list(path_nodes), dtype=np.int64).reshape(-1)
    bad = nodes[(nodes < 0) | (nodes >= len(roadmap))]
    if len(bad):
        raise UnknownNameError(f"path node {int(bad[0])} is not in the roadmap (nodes 0..{len(roadmap) - 1})")
    keep = row[nodes]
    return pts[keep[keep >= 0]]


def _goal_point(goal: Any, m: int, what: str) -> np.ndarray | None:
    if goal is None:
        return None
    g = np.asarray(goal, dtype=np.float64).reshape(-1)
    if g.shape != (m,):
        raise ShapeError(f"{what} must be a task point of shape ({m},), got {np.shape(goal)}")
    if not np.all(np.isfinite(g)):
        raise InvalidParameterError(f"{what} holds NaN or infinite values")
    return g


def _cost_norm(costs: np.ndarray) -> mcolors.Normalize:
    if len(costs) and costs.min() > 0 and costs.max() > 100 * costs.min():
        return mcolors.LogNorm(costs.min(), costs.max())
    lo, hi = (costs.min(), costs.max()) if len(costs) else (0.0, 1.0)
    return mcolors.Normalize(lo, hi if hi > lo else lo + 1e-9)


def _draw_map(fig, ax, pts, costs, segs, route, start, goal, dims, *, equal: bool) -> None:
    """Edges, cost-coloured nodes, the path and the goal on ``ax``."""
    d = list(dims)
    three = len(d) == 3
    if len(segs):
        if three:
            from mpl_toolkits.mplot3d.art3d import Line3DCollection

            lines = Line3DCollection(segs[:, :, d], colors="0.55", linewidths=0.5, alpha=0.5)
        else:
            lines = LineCollection(segs[:, :, d], colors="0.55", linewidths=0.6, alpha=0.6)
        ax.add_collection(lines)
    size = float(np.clip(3000.0 / max(len(pts), 1), 6.0, 60.0))
    if len(pts):
        sc = ax.scatter(
            *pts[:, d].T,
            c=costs,
            cmap="viridis",
            norm=_cost_norm(costs),
            s=size,
            edgecolors="k",
            linewidths=0.3,
            zorder=3,
        )
        fig.colorbar(sc, ax=ax, label="node cost", shrink=0.85)
    else:
        text = ax.text2D if three else ax.text
        text(0.5, 0.5, "empty map", ha="center", va="center", transform=ax.transAxes)
    line = [p for p in ([start[None]] if start is not None else []) + [route] if p is not None]
    line = np.vstack(line) if line else np.zeros((0, pts.shape[1]))
    if len(line) > 1:
        ax.plot(*line[:, d].T, color=_PATH_COLOR, lw=2.4, zorder=4, label="planned path")
    if len(line):
        ax.scatter(
            *line[0, d][:, None],
            marker="o",
            s=90,
            color="white",
            edgecolors=_PATH_COLOR,
            linewidths=2,
            zorder=5,
            label="start",
        )
    if route is not None and len(route):
        ax.scatter(
            *route[-1, d][:, None], marker="s", s=90, color=_PATH_COLOR, edgecolors="k", zorder=5, label="goal node"
        )
    if goal is not None:
        ax.scatter(*goal[d][:, None], marker="*", s=260, color="gold", edgecolors="k", zorder=6, label="goal")
    if not three:
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.autoscale_view()
        if equal:
            ax.set_aspect("equal", adjustable="datalim")
    elif equal and len(pts) > 1:
        extent = np.ptp(pts[:, d], axis=0)
        ax.set_box_aspect(np.maximum(extent, 0.05 * extent.max() + 1e-9))
    if ax.get_legend_handles_labels()[0]:
        ax.legend(
            loc="upper center", bbox_to_anchor=(0.5, -0.1 if not three else -0.02), ncols=3, fontsize=8, frameon=False
        )


def _axis_labels(desc: dict[str, Any], dims: tuple[int, ...]) -> list[str]:
    """Axis names from the map description, else ``task[i]``."""
    task = desc.get("task", {}) if isinstance(desc, dict) else {}
    names = None
    for key in ("axes", "axis_names", "labels", "dim_names"):
        v = task.get(key, desc.get(key)) if isinstance(task, dict) else desc.get(key)
        if isinstance(v, (list, tuple)) and len(v) >= desc.get("task_dim", 0):
            names = [str(x) for x in v]
            break
    unit = task.get("unit", task.get("units")) if isinstance(task, dict) else None
    if unit is None and _is_position(desc):
        unit = "m"
    out = []
    for d in dims:
        label = names[d] if names and d < len(names) else f"task[{d}]"
        if isinstance(unit, str):
            label += f" ({unit})"
        elif isinstance(unit, (list, tuple)) and d < len(unit):
            label += f" ({unit[d]})"
        out.append(label)
    return out


def _is_position(desc: dict[str, Any]) -> bool:
    """Whether a map's task is a position (metres on every axis)."""
    task = desc.get("task", {}) if isinstance(desc, dict) else {}
    return isinstance(task, dict) and task.get("kind") == "position"


def _task_box(desc: dict[str, Any], m: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The task-space box the map was grown in, when its description has it."""
    task = desc.get("task", {}) if isinstance(desc, dict) else {}
    try:
        lo = np.asarray(task["lower"], np.float64)
        hi = np.asarray(task["upper"], np.float64)
    except (KeyError, TypeError, ValueError):
        return None
    return (lo, hi) if lo.shape == hi.shape == (m,) else None


def _draw_box(ax, box: tuple[np.ndarray, np.ndarray], dims: tuple[int, ...]) -> None:
    """The grown region as a dashed rectangle (2-D plots only)."""
    from matplotlib.patches import Rectangle

    lo, hi = box[0][list(dims)], box[1][list(dims)]
    ax.add_patch(
        Rectangle(tuple(lo), *(hi - lo), fill=False, ls="--", lw=1.0, ec="0.35", zorder=0, label="task-space bounds")
    )


def _map_title(roadmap: Roadmap, name: str, n: int, e: int, m: int, dims) -> str:
    model = roadmap.meta.model_name or "robot"
    proj = "" if m <= len(set(dims)) else f" (projection on task dims {tuple(dims)})"
    return f"map {name!r} of {model}: {n} nodes, {e} edges{proj}"


def _save_figure(fig: Figure, path: str | os.PathLike[str]) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png")
    return out
