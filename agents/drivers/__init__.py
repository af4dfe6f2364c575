"""The game-theoretic drivers: the exact tree searches, level-k and the adaptive controller.

:mod:`~agents.drivers.tree_search` (the exhaustive reference search and the node builder),
:mod:`~agents.drivers.branch_and_bound` (the exact pruned search policies use),
:mod:`~agents.drivers.game` (the level-k game of one encounter compiled: the level-k and
adaptive decisions of any car among N, looped in parallel over the copies of the vector env),
:mod:`~agents.drivers.level_k` (the game at one state for inspection, level-k drivers) and
:mod:`~agents.drivers.adaptive` (beliefs over the other cars' levels).
"""
