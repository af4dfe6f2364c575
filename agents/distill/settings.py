"""The knobs of making the explicit controller: where and how the exact labels are made, and how
the three nets are trained. Each field with a help text is a flag of ``roundabout distill`` (its
name, default and help are generated from the field by :mod:`agents.dataclass_options`)."""

from __future__ import annotations

from dataclasses import dataclass

from agents.dataclass_options import option
from agents.explicit.nets import ARCHITECTURES

#: Where labelling runs: local worker processes, or Ray tasks.
BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class LabellingSettings:
    """How the shards of a data set are made (``distill dataset``, ``dagger``, ``build``)."""

    shard_size: int = option(2000, "records per shard")
    backend: str = option("local", "where labelling runs: local processes or Ray", choices=BACKENDS)
    address: str | None = option(None, "with --backend ray: the cluster to join (default: start a local Ray)")
    workers: int = option(1, "worker processes for labelling")
    seed: int = option(0, "data seed")
    values: bool = option(
        True,
        "label the actions only, not each (car, level)'s value per first action (the auxiliary training "
        "targets, which cost several times the actions; train such data with --aux-weight 0)",
        flag="--no-values",
    )

    def pool(self) -> dict:
        """The worker settings, as keyword arguments of :func:`agents.distill.dataset.run_jobs`."""
        return {"workers": self.workers, "backend": self.backend, "address": self.address}


@dataclass(frozen=True)
class NetTrainSettings:
    """How NN_A, NN_B and NN_C are trained (:func:`agents.distill.train.train`)."""

    arch: str = option("paper", "paper: 2 conv + 6 FC layers; mlp: plain MLP", choices=ARCHITECTURES)
    epochs: int = option(30, "epochs per net (each keeps its best validation epoch)")
    batch_size: int = option(512, "minibatch size")
    lr: float = option(2e-3, "peak learning rate (AdamW, one-cycle schedule)")
    weight_decay: float = option(1e-4, "AdamW weight decay")
    seed: int = option(0, "seed of the split, the initialisation and the batches")
    threads: int = option(1, "torch CPU threads")
    aux_weight: float = option(1.0, "weight of the auxiliary advantage regression (0: labels only)")
