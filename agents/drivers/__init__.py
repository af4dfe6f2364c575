"""The drivers: the exact tree searches, the level-k game, and every registered driver.

:mod:`~agents.drivers.tree_search` (the exhaustive reference search and the node builder),
:mod:`~agents.drivers.branch_and_bound` (the exact pruned search drivers use),
:mod:`~agents.drivers.game` (the level-k game of one encounter compiled: the level-k, quantal and
adaptive decisions of any car among N, one copy or B copies in a parallel loop),
:mod:`~agents.drivers.level_k` (level-k and mixed drivers; the game at one state for inspection),
:mod:`~agents.drivers.adaptive` (beliefs over the other cars' levels), and the behavioural
drivers :mod:`~agents.drivers.quantal`, :mod:`~agents.drivers.noisy`,
:mod:`~agents.drivers.switching`, :mod:`~agents.drivers.gap_acceptance`. Each is a batched
:class:`agents.policy.Driver` with a one-copy view, :class:`agents.policy.DriverPolicy`.
"""
