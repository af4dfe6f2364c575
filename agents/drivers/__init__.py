"""The game-theoretic drivers: the exact tree searches, level-k and the adaptive controller.

:mod:`~agents.drivers.tree_search` (the exhaustive reference search and the node builder),
:mod:`~agents.drivers.branch_and_bound` (the exact pruned search policies use),
:mod:`~agents.drivers.level_k` (the game at one state, level-k drivers) and
:mod:`~agents.drivers.adaptive` (beliefs over the other car's level).
"""
