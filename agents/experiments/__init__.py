"""Running encounters: the episode runner (:mod:`~agents.experiments.runner`), the parallel map
(:mod:`~agents.experiments.parallel`), the paper's experiment and its tables
(:mod:`~agents.experiments.encounters`), the opponents given by spec
(:mod:`~agents.experiments.opponents`), tournaments, the recovery sample, the saved records, the
paper's Fig. 3/4 and Fig. 6 (:mod:`~agents.experiments.fig3`, :mod:`~agents.experiments.fig6`) and
the scores of play sessions (:mod:`~agents.experiments.session_scores`)."""
