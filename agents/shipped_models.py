"""The models shipped in ``agents/models/`` (package data), listed once.

Each row names the model's policy (``make_policy(name)``), its file, what kind of file it is and
the success floor its test holds it to. The checksum manifest (:mod:`agents.checksums`), the two
loaders (:mod:`agents.rl.model_file`, :mod:`agents.explicit.model_file`) and the tests read this
table; a model is added or renamed here (and in :mod:`agents.registry`, which maps its policy
name to the code that drives it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

#: Where the shipped models and their checksum manifest live.
MODELS_DIR = Path(__file__).resolve().parent / "models"


@dataclass(frozen=True)
class ShippedModel:
    """One shipped model.

    Attributes:
        name: its policy name.
        file: its file in :data:`MODELS_DIR`.
        kind: "sb3" (a stable-baselines3 zip, :mod:`agents.rl`) or "explicit" (distilled nets,
            :mod:`agents.explicit`: the explicit controller's, or the distilled level-k drivers' of
            ``explicit-level0``, ``-level1``, ``-level2`` and ``explicit-mixed``, listed under the last).
        success_floor: the successes out of 20 that ``tests/test_rl.py`` requires of it as car_0
            against the mixed opponent on encounters 0..19, or None when its own tests hold it
            (the explicit controller: ``tests/test_explicit.py``). Measured with the models of
            this commit (trained on the vector env, 1.5 M and 1 M steps): ppo 20/20, dqn 12/20
            (the models before them: 18/20 and 10/20); the floors sit two encounters below.
            After retraining a shipped model, measure again and update its floor and this line.
    """

    name: str
    file: str
    kind: str
    success_floor: int | None = None


SHIPPED_MODELS = {
    model.name: model
    for model in (
        ShippedModel("explicit", "explicit.pt", "explicit"),
        ShippedModel("explicit-mixed", "explicit_level_k.pt", "explicit"),
        ShippedModel("ppo", "ppo_mixed.zip", "sb3", success_floor=18),
        ShippedModel("dqn", "dqn_mixed.zip", "sb3", success_floor=10),
    )
}
#: The policy names of the shipped stable-baselines3 models.
SB3_MODELS = tuple(name for name, model in SHIPPED_MODELS.items() if model.kind == "sb3")
