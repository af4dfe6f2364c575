"""Distilled level-k drivers: NN_L in place of the level-0, level-1 and level-2 tree searches.

NN_L (:mod:`agents.explicit.nets`) maps the car's own view of the state X (the explicit
controller's features, :mod:`agents.explicit.features`) and a level k ∈ {0, 1, 2} (one-hot) to the
level-k driver's first action, as distilled from the exact labels (:mod:`agents.distill.labels`,
``roundabout distill level-k``). The drivers:

* ``explicit-level0``, ``explicit-level1``, ``explicit-level2``: one level for every car;
* ``explicit-mixed``: the paper's test opponent on top of them, each car's level drawn from its
  policy seed exactly as the exact ``mixed`` driver draws it (:func:`agents.drivers.level_k.mixed_level`),
  so the same seed gives the same level for both.

A step of B copies is one compiled call that builds the feature vectors of every deciding
(copy, car) (:func:`agents.explicit.features.traffic_features`) and one forward pass for all
of them; no search. Two-car encounters only (the features are two tokens).
"""

from __future__ import annotations

import numba
import numpy as np

from agents.drivers.game import check_threads
from agents.drivers.level_k import CarLevels
from agents.explicit.features import STATE_SIZE, FeatureBuilder
from agents.explicit.model_file import LEVEL_K_FORMAT, load_model
from agents.explicit.nets import LEVEL_NET_LEVELS
from agents.explicit.safety import SafetyCheck
from agents.policy import DriverPolicy, check_bind, check_cars, check_flag
from roundabout_env import RoundaboutConfig
from roundabout_env.model import shared_model
from roundabout_env.vector_env import VectorTraffic


class ExplicitLevelKDriver(CarLevels):
    """The distilled level-k drivers of car 0 or 1 of two-car encounters in B copies
    (:class:`agents.policy.Driver`; the levels of the cars kept as the exact level-k driver
    keeps them, :class:`agents.drivers.level_k.CarLevels`).

    Args:
        k: the level, 0, 1 or 2; ignored with ``mixed``.
        mixed: draw each car's level (1 or 2) from its policy seed at every reset, as ``mixed``.
        path: NN_L weights file (default: the shipped ``agents/models/explicit_level_k.pt``).
        threads: numba threads that build the feature vectors of a step (1 .. NUMBA_NUM_THREADS;
            the forward pass runs on numpy's own BLAS threads). The actions do not depend on it.
        safety_check: true to take NN_L's best action that passes the look-ahead of
            :mod:`agents.explicit.safety` (not in the exact drivers), false (the default) for NN_L's own.
    """

    def __init__(
        self, k: int = 1, mixed: bool = False, path=None, threads: int = 1, safety_check: bool = False
    ):
        check_flag("mixed", mixed, "explicit level-k policy")
        check_flag("safety_check", safety_check, "explicit level-k policy")
        self.safety_check = safety_check
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < LEVEL_NET_LEVELS:
            raise ValueError(
                f"explicit level-k policy: k must be 0, 1 or 2 (the levels NN_L was trained on), got {k!r}"
            )
        self.k, self.mixed = int(k), mixed
        self.level_label = "explicit-level"
        self.name = "explicit-mixed" if mixed else f"explicit-level{self.k}"
        self.nets = load_model(path, kind=LEVEL_K_FORMAT)
        self.path = self.nets.path
        #: the weights' checksum (agents.policy.model_fingerprint)
        self.fingerprint = self.nets.payload["sha256"]
        #: what a scalar view reads per car: a mixed driver's k and the name it checks input under
        self.view_attributes = ("k", "label") if mixed else ()
        self.threads = check_threads(threads)
        self.num_envs = 0

    def set_threads(self, threads: int) -> None:
        """Build the feature vectors on ``threads`` numba threads (1 .. NUMBA_NUM_THREADS)."""
        self.threads = check_threads(threads)

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        self.num_envs = check_bind(config, num_envs, self.name)
        check_cars(config, self.name, why="NN_L was trained on two-car states; use the exact level-k drivers")
        self.nets.check_config(config)
        model = shared_model(config)
        self._builder = FeatureBuilder(model)
        self._safety = SafetyCheck(model) if self.safety_check else None
        self._levels = np.full((self.num_envs, config.n_cars), self.k, dtype=np.int64)

    def check_bound(self) -> None:
        if not self.num_envs:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        """NN_L's action of every masked (copy, car) at its level, one forward pass for all."""
        self.check_bound()
        copies, cars = np.nonzero(mask)
        if not len(copies):
            return
        features = np.empty((len(copies), STATE_SIZE))
        calling = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        try:
            self._builder.from_traffic_batch(traffic, copies, cars, features)
        finally:
            numba.set_num_threads(calling)
        logits = self.nets.level_logits(self.nets.normalise(features), self._levels[copies, cars])
        if self._safety is None:
            out[copies, cars] = logits.argmax(axis=1)
        else:
            out[copies, cars] = self._safety.actions(logits, traffic, copies, cars)


class ExplicitLevelKPolicy(DriverPolicy):
    """A distilled level-k driver of one car (``k`` 0, 1 or 2; ``path`` as for
    :class:`ExplicitLevelKDriver`), the scalar view of :class:`ExplicitLevelKDriver`."""

    def __init__(self, k: int, path=None, threads: int = 1, safety_check: bool = False):
        super().__init__(ExplicitLevelKDriver(k, path=path, threads=threads, safety_check=safety_check))


class ExplicitMixedPolicy(DriverPolicy):
    """The paper's test opponent on the distilled level-k drivers: level 1 or 2 (probability 1/2
    each) drawn from the reset seed as ``mixed`` draws it; ``k`` tells the level of the episode."""

    def __init__(self, path=None, threads: int = 1, safety_check: bool = False):
        super().__init__(
            ExplicitLevelKDriver(mixed=True, path=path, threads=threads, safety_check=safety_check)
        )
