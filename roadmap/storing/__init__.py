"""The graph and its files.

``graph`` (:class:`~roadmap.Roadmap`: postures, task vectors, edges, KD-tree
queries, merging) and its connect strategies (``connect``); the checks of
roadmap data and the format's limits (``validate``); files (``io``:
:func:`~roadmap.save`, :func:`~roadmap.load`, checkpoints) over the byte
format (``file_format``), a roadmap's state and its content rules
(``state``, shared by map loading and checkpoint resume) and file safety
(``file_safety``: paths, locks, atomic writes). Pure NumPy, SciPy and
networkx: nothing here imports JAX. Import the names from :mod:`roadmap`
or the modules by their short paths (``roadmap.graph``, ``roadmap.io``).
"""
