"""Growing a map: what to grow, how, and the build end to end.

``spec`` (:class:`~roadmap.MapSpec`: the robot, the cost, the task and its
box) and the paper's maps (``maps``) or a map file (``spec_file``) say what
map to grow; ``settings`` (:class:`~roadmap.GrowSettings`,
:class:`~roadmap.GrowStats`) how; ``predict`` makes the start postures of
each round's solves and ``grower`` (:class:`~roadmap.Grower`,
:func:`~roadmap.grow`) grows the map round by round, checkpointed; ``build``
(:func:`~roadmap.build_map`, :func:`~roadmap.open_map`) grows, connects,
records, saves and draws a map file end to end. The maps go to
:mod:`roadmap.storing`. Import the names from :mod:`roadmap`
(``roadmap.grow``) or the modules by their short paths (``roadmap.grower``).
"""
