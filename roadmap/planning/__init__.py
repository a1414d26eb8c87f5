"""Planning on a map: edge checks in the current world, A*, timing the path.

``checker`` (:class:`~roadmap.EdgeChecker`: batched collision checks along
edges, on the device) and its world keys (``world_keys``); ``planner``
(:class:`~roadmap.Planner`: A* through the nodes the edge checks leave,
from a start posture to a task-space goal) and ``trajectory`` (a dense
joint-space path, timed with velocity limits). Import the names from
:mod:`roadmap` or the modules by their short paths (``roadmap.planner``).
"""
