"""Looking at maps and plans: quality figures, task-space plots, robot pictures.

``quality`` (:func:`~roadmap.map_quality`, :func:`~roadmap.plan_quality`:
smoothness, neighbour distances, a plan's steps), ``plot``
(:func:`~roadmap.plot_map`: the map in task space, with a path) and
``render`` (the robot at the nodes and along a plan, an animation). Import
the names from :mod:`roadmap` or the modules by their short paths
(``roadmap.render``).
"""
