"""Training NN_A, NN_B and NN_C (the explicit controller, :func:`train`) and NN_L (the distilled
level-k drivers, :func:`train_level_k`) on a labelled data set (torch, CPU, seeded).

Samples per net, from the records of :mod:`agents.distill.labels`:

* NN_B: every record with the opponent on the road; label ζ = (opp_type1 != opp_type2).
* NN_A: every record twice, with η = 1 and η = 2; label ``ego_best[η-1]``.
* NN_C: every critical record six times, once per applied opponent action γ_opp; label the type
  whose predicted action is nearest to γ_opp in (a, ω) (:func:`agents.drivers.adaptive.nearest_type`),
  samples with an exact tie dropped. The paper's NN_C samples are the subset γ_opp ∈ {γ^(1), γ^(2)};
  its accuracy is reported separately.

Besides its label, each net regresses auxiliary targets during training (multi-task
distillation; the controller reads the class outputs only): NN_A the ego's advantage of each first
action, Q(a) − max Q, from the same search that gave its label; NN_B and NN_C the opponent's
advantages as type-1 and as type-2. Advantages are clipped to [−ADV_CLIP, 0] and divided by
ADV_SCALE (the reward of 1 m of distance to go).

The split is 8:2 by record (all samples of one traffic state fall on the same side), seeded. The
input normalisation (per-feature mean and standard deviation) is computed on the training records.
Each net keeps the weights of its epoch with the best validation accuracy (the last epoch's when a
tiny data set leaves a net no validation samples).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

import roundabout_env
from agents.distill.dataset import SOURCES, load_dataset, read_meta, road_fingerprint, solver_settings
from agents.distill.labels import adaptive_labels
from agents.distill.settings import NetTrainSettings
from agents.errors import UsageError
from agents.explicit.features import FEATURE_VERSION, FeatureBuilder
from agents.explicit.model_file import LEVEL_K_FORMAT, MODEL_FORMAT, save_model
from agents.explicit.nets import (
    AUX_SIZE,
    DEFAULT_HYPER,
    EXTRA_SIZE,
    LEVEL_NET,
    LEVEL_NET_LEVELS,
    N_CLASSES,
    NETS,
    PAPER_ACCURACY,
    build_torch_net,
)
from roundabout_env import RoundaboutConfig

ADV_CLIP = 25.0
ADV_SCALE = 5.0

TASKS = {
    "A": "(X, η) → γ_ego*",
    "B": "X → ζ (critical)",
    "C": "(X, γ_opp) → η",
    "L": "(X, k) → level-k action",
}


@dataclass
class Samples:
    """Samples of one net: record index, extra one-hot position (-1: none), label, auxiliary
    regression targets (n, AUX_SIZE)."""

    record: np.ndarray
    extra: np.ndarray
    label: np.ndarray
    aux: np.ndarray

    def subset(self, mask: np.ndarray) -> Samples:
        return Samples(self.record[mask], self.extra[mask], self.label[mask], self.aux[mask])


def advantages(q: np.ndarray) -> np.ndarray:
    """Q − max Q per row (last axis), clipped and scaled, float32."""
    adv = q - q.max(axis=-1, keepdims=True)
    return (np.clip(adv, -ADV_CLIP, 0.0) / ADV_SCALE).astype(np.float32)


def eta_labels(applied: np.ndarray, type1: np.ndarray, type2: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """Vectorised nearest_type: 1 or 2 per sample, 0 on an exact tie."""
    d1 = np.sum((controls[applied] - controls[type1]) ** 2, axis=1)
    d2 = np.sum((controls[applied] - controls[type2]) ** 2, axis=1)
    return np.where(d1 == d2, 0, np.where(d1 < d2, 1, 2))


def build_samples(records: dict, controls: np.ndarray) -> dict[str, Samples]:
    """The samples of the three nets (see the module docstring)."""
    count = len(records["ego"])
    index = np.arange(count)
    present = records["opp_type1"] >= 0
    zeta = present & (records["opp_type1"] != records["opp_type2"])
    ego_adv = advantages(records["ego_q"].astype(np.float64))  # (N, 2, 6)
    opp_adv = advantages(records["opp_q"].astype(np.float64)).reshape(count, -1)  # (N, 12)
    samples = {
        "B": Samples(
            index[present], np.full(present.sum(), -1), zeta[present].astype(np.int64), opp_adv[present]
        ),
        "A": Samples(
            np.concatenate([index, index]),
            np.repeat([0, 1], count),
            np.concatenate([records["ego_best"][:, 0], records["ego_best"][:, 1]]).astype(np.int64),
            np.concatenate([ego_adv[:, 0], ego_adv[:, 1]]),
        ),
    }
    critical = index[zeta]
    rec = np.repeat(critical, controls.shape[0])
    applied = np.tile(np.arange(controls.shape[0]), len(critical))
    eta = eta_labels(
        applied, records["opp_type1"][rec].astype(int), records["opp_type2"][rec].astype(int), controls
    )
    keep = eta > 0
    samples["C"] = Samples(rec[keep], applied[keep], (eta[keep] - 1).astype(np.int64), opp_adv[rec[keep]])
    return samples


def split_records(count: int, seed: int, fraction: float = 0.8) -> np.ndarray:
    """Boolean mask (count,): True for training records (8:2 by default), seeded."""
    order = np.random.default_rng(seed).permutation(count)
    train = np.zeros(count, dtype=bool)
    train[order[: round(fraction * count)]] = True
    return train


def _accuracy(module, x, samples: Samples, name: str, batch: int = 8192) -> float:
    import torch

    if len(samples.label) == 0:
        return float("nan")
    correct = 0
    module.eval()
    with torch.inference_mode():
        for start in range(0, len(samples.label), batch):
            rec = torch.from_numpy(samples.record[start : start + batch])
            extra = _one_hot(samples.extra[start : start + batch], EXTRA_SIZE[name])
            pred = module(x[rec], extra)[:, : N_CLASSES[name]].argmax(1).numpy()
            correct += int((pred == samples.label[start : start + batch]).sum())
    return 100.0 * correct / len(samples.label)


def _one_hot(positions: np.ndarray, size: int):
    import torch

    out = torch.zeros((len(positions), size))
    if size:
        out[torch.arange(len(positions)), torch.from_numpy(positions.astype(np.int64))] = 1.0
    return out


def train_net(
    name: str,
    x,
    train: Samples,
    val: Samples,
    arch: str,
    hyper: dict | None,
    epochs: int,
    batch_size: int,
    lr: float,
    weight_decay: float,
    seed: int,
    progress: bool = True,
    aux_weight: float = 1.0,
) -> tuple[object, dict]:
    """Train one net; returns (module with the best validation weights, history dict)."""
    import torch
    from tqdm.auto import tqdm

    torch.manual_seed(seed)
    module = build_torch_net(name, arch, hyper, aux=True)
    optimiser = torch.optim.AdamW(module.parameters(), lr=lr, weight_decay=weight_decay)
    steps_per_epoch = max(1, int(np.ceil(len(train.label) / batch_size)))
    scheduler = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, max_lr=lr, total_steps=epochs * steps_per_epoch, pct_start=0.15
    )
    loss_fn = torch.nn.CrossEntropyLoss()
    aux_fn = torch.nn.SmoothL1Loss()
    classes = N_CLASSES[name]
    generator = np.random.default_rng(seed)
    labels = torch.from_numpy(train.label)
    aux_targets = torch.from_numpy(train.aux)
    best = (-1.0, None, 0)
    history = []
    bar = tqdm(range(epochs), desc=f"NN_{name}", unit="epoch", disable=not progress)
    for epoch in bar:
        module.train()
        order = generator.permutation(len(train.label))
        total = 0.0
        for start in range(0, len(order), batch_size):
            chosen = order[start : start + batch_size]
            rec = torch.from_numpy(train.record[chosen])
            out = module(x[rec], _one_hot(train.extra[chosen], EXTRA_SIZE[name]))
            loss = loss_fn(out[:, :classes], labels[chosen])
            if aux_weight > 0:
                loss = loss + aux_weight * aux_fn(out[:, classes:], aux_targets[chosen])
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            scheduler.step()
            total += loss.item() * len(chosen)
        val_acc = _accuracy(module, x, val, name)
        history.append({"epoch": epoch + 1, "loss": total / len(order), "val_accuracy": val_acc})
        bar.set_postfix(loss=f"{total / len(order):.4f}", val=f"{val_acc:.2f}%")
        if val_acc > best[0] or (
            math.isnan(val_acc) and epoch + 1 == epochs
        ):  # no validation samples: the last epoch
            best = (val_acc, {k: v.detach().clone() for k, v in module.state_dict().items()}, epoch + 1)
    bar.close()
    module.load_state_dict(best[1])
    return module, {"history": history, "best_epoch": best[2]}


@dataclass
class Prepared:
    """A data set ready to train on: its records (with the explicit controller's labels added,
    :func:`agents.distill.labels.adaptive_labels`), their normalised features ``x`` (a torch
    float32 (N, STATE_SIZE)), the normalisation (mean, std) and the 8:2 split (``is_train``)."""

    config: RoundaboutConfig
    model: object
    meta: dict
    records: dict
    x: object
    mean: np.ndarray
    std: np.ndarray
    is_train: np.ndarray


def prepare(data_dir, settings: NetTrainSettings, log=print) -> Prepared:
    """Read ``data_dir``, build and normalise its features and split it (``settings.seed``). A
    UsageError when the auxiliary targets are asked for (``aux_weight`` > 0) but shards were
    labelled without values (``--no-values``)."""
    import torch

    from roundabout_env.model import shared_model

    torch.set_num_threads(settings.threads)
    config = RoundaboutConfig()
    model = shared_model(config)
    meta = read_meta(data_dir)
    records = load_dataset(data_dir, config)
    if settings.aux_weight > 0 and not records["valued"].all():
        raise UsageError(
            f"{data_dir}: {int((~records['valued']).sum())} records were labelled without values "
            "(--no-values), so they have no auxiliary targets; train with --aux-weight 0"
        )
    records.update(adaptive_labels(records))
    if meta.get("road_fingerprint") != road_fingerprint(model):
        log(
            f"warning: {data_dir} was labelled on road fingerprint {meta.get('road_fingerprint')}, the "
            f"installed geometry gives {road_fingerprint(model)}"
        )
    count = len(records["ego"])
    start = time.perf_counter()
    features = FeatureBuilder(model).from_records(
        records["poses"], records["arms"], records["route_index"], records["active"], records["ego"]
    )
    sources = source_counts(records)
    log(
        f"{count} records from {data_dir} ({', '.join(f'{k}: {n}' for k, n in sources.items())}); features "
        f"in {time.perf_counter() - start:.1f} s"
    )
    is_train = split_records(count, settings.seed)
    mean = features[is_train].mean(axis=0)
    std = features[is_train].std(axis=0)
    std = np.where(std < 1e-6, 1.0, std).astype(np.float32)
    x = torch.from_numpy((features - mean) / std)
    return Prepared(config, model, meta, records, x, mean, std, is_train)


def _train_and_score(name, samples: Samples, data: Prepared, settings, hyper, seed, progress, log):
    """Train net ``name`` on the training side of ``samples``; (payload entry, result dict)."""
    train_mask, val_mask = data.is_train[samples.record], ~data.is_train[samples.record]
    t0 = time.perf_counter()
    module, info = train_net(
        name,
        data.x,
        samples.subset(train_mask),
        samples.subset(val_mask),
        settings.arch,
        hyper,
        settings.epochs,
        settings.batch_size,
        settings.lr,
        settings.weight_decay,
        seed,
        progress,
        settings.aux_weight,
    )
    val = samples.subset(val_mask)
    result = {
        "task": TASKS[name],
        "train_accuracy": _accuracy(module, data.x, samples.subset(train_mask), name),
        "val_accuracy": _accuracy(module, data.x, val, name),
        "n_train": int(train_mask.sum()),
        "n_val": int(val_mask.sum()),
        "paper_accuracy": PAPER_ACCURACY.get(name),
        "best_epoch": info["best_epoch"],
        "seconds": time.perf_counter() - t0,
    }
    result.update(_breakdown(name, module, data.x, val, data.records))
    entry = {
        "arch": settings.arch,
        "hyper": dict(DEFAULT_HYPER[settings.arch], **(hyper or {})),
        "state_dict": {k: v.detach().clone().contiguous() for k, v in module.state_dict().items()},
        **result,
        "history": info["history"],
    }
    log(
        f"NN_{name}: validation accuracy {result['val_accuracy']:.2f} % ({result['n_val']} samples), "
        f"best epoch {info['best_epoch']}, {result['seconds']:.0f} s"
    )
    return entry, result


def _payload(file_format: str, data: Prepared, nets: dict, settings: NetTrainSettings, data_dir) -> dict:
    """What a weights file holds besides the nets: what they were made for and from."""
    import torch

    return {
        "format": file_format,
        "config_hash": data.config.config_hash(),
        "package_version": roundabout_env.__version__,
        "feature_version": FEATURE_VERSION,
        "road_fingerprint": road_fingerprint(data.model),
        "solver": solver_settings(data.config),
        "normalisation": {
            "mean": torch.from_numpy(data.mean.astype(np.float32)),
            "std": torch.from_numpy(data.std),
        },
        "nets": nets,
        "data": {
            "directory": str(data_dir),
            "records": len(data.records["ego"]),
            "sources": source_counts(data.records),
            "runs": data.meta.get("runs", []),
        },
        "training": {
            "arch": settings.arch,
            "aux_weight": settings.aux_weight,
            "adv_clip": ADV_CLIP,
            "adv_scale": ADV_SCALE,
            "epochs": settings.epochs,
            "batch_size": settings.batch_size,
            "lr": settings.lr,
            "weight_decay": settings.weight_decay,
            "seed": settings.seed,
            "threads": settings.threads,
            "split": "8:2 by record",
        },
        "created": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def train(
    data_dir,
    out,
    settings: NetTrainSettings | None = None,
    hyper: dict | None = None,
    progress: bool = True,
    log=print,
) -> dict:
    """Train the three nets on ``data_dir`` with ``settings`` (default: :class:`NetTrainSettings`)
    and save them to ``out``; returns the payload saved. ``hyper`` overrides the layer sizes of
    :data:`agents.explicit.nets.DEFAULT_HYPER`."""
    settings = NetTrainSettings() if settings is None else settings
    data = prepare(data_dir, settings, log)
    samples = build_samples(data.records, data.model.controls)
    nets, results = {}, {}
    for name in NETS:
        seed = settings.seed + NETS.index(name)
        nets[name], results[name] = _train_and_score(
            name, samples[name], data, settings, hyper, seed, progress, log
        )
    payload = _payload(MODEL_FORMAT, data, nets, settings, data_dir)
    save_model(out, payload)
    log(accuracy_table(results))
    log(f"wrote {out}")
    return payload


def level_samples(records: dict) -> Samples:
    """NN_L's samples: every record three times, its ego at level k = 0, 1, 2 (extra input k),
    labelled with the ego's level-k action. No auxiliary targets (zeros; :func:`train_level_k`
    trains with aux_weight 0): the data sets search the ego's values at levels 2 and 3 only."""
    count = len(records["ego"])
    record = np.tile(np.arange(count), LEVEL_NET_LEVELS)
    level = np.repeat(np.arange(LEVEL_NET_LEVELS), count)
    ego = records["ego"][record].astype(np.int64)
    labels = records["level_action"][record, ego, level].astype(np.int64)
    return Samples(record, level, labels, np.zeros((len(record), AUX_SIZE[LEVEL_NET]), dtype=np.float32))


def train_level_k(
    data_dir,
    out,
    settings: NetTrainSettings | None = None,
    hyper: dict | None = None,
    progress: bool = True,
    log=print,
) -> dict:
    """Train NN_L, the distilled level-k drivers' net, on ``data_dir`` and save it to ``out``
    (format :data:`agents.explicit.model_file.LEVEL_K_FORMAT`); returns the payload saved."""
    settings = NetTrainSettings() if settings is None else settings
    if settings.aux_weight > 0:
        raise UsageError(
            "NN_L trains on the level-k actions only (the data sets store the values the explicit "
            f"controller's nets read, not the ego's level-0 and level-1 ones); got --aux-weight "
            f"{settings.aux_weight}, train with --aux-weight 0"
        )
    data = prepare(data_dir, settings, log)
    entry, result = _train_and_score(
        LEVEL_NET, level_samples(data.records), data, settings, hyper, settings.seed, progress, log
    )
    payload = _payload(LEVEL_K_FORMAT, data, {LEVEL_NET: entry}, settings, data_dir)
    save_model(out, payload)
    log(
        f"NN_L: validation accuracy {result['val_accuracy']:.2f} %; by level "
        + ", ".join(f"{k}: {result[f'val_accuracy_level{k}']:.2f} %" for k in range(LEVEL_NET_LEVELS))
        + f"; closed-loop states only {result['val_accuracy_closed_loop']:.2f} %"
    )
    log(f"wrote {out}")
    return payload


def source_counts(records) -> dict[str, int]:
    """Records per source ("random", "closed", "dagger1", ...)."""
    keys, counts = np.unique(
        np.stack([records["source"], records["round"]], axis=1), axis=0, return_counts=True
    )
    return {
        SOURCES[int(s)] + (str(int(r)) if SOURCES[int(s)] == "dagger" else ""): int(n)
        for (s, r), n in zip(keys, counts)
    }


def _breakdown(name, module, x, val: Samples, records) -> dict:
    """Validation accuracy on slices: closed-loop states only, critical states (NN_A), the paper's
    pairs γ_opp ∈ {γ^(1), γ^(2)} (NN_C)."""
    out = {}
    closed = records["source"][val.record] > 0
    out["val_accuracy_closed_loop"] = _accuracy(module, x, val.subset(closed), name)
    if name == "A":
        critical = (records["opp_type1"] >= 0) & (records["opp_type1"] != records["opp_type2"])
        out["val_accuracy_critical"] = _accuracy(module, x, val.subset(critical[val.record]), name)
        # how far from optimal the wrong answers are: the regret Q(label) - Q(prediction), on the
        # records labelled with values only (a record of --no-values has none to compare)
        valued = records["valued"][val.record]
        if valued.any():
            regret = _regret(module, x, val.subset(valued), records)
            out["val_optimal_rate"] = float(100.0 * np.mean(regret <= 0.0))
            out["val_regret_below_1"] = float(100.0 * np.mean(regret < 1.0))
            out["val_median_regret_of_errors"] = (
                float(np.median(regret[regret > 0])) if np.any(regret > 0) else 0.0
            )
    if name == "B":
        out["majority_class_accuracy"] = float(100.0 * max(np.mean(val.label == 0), np.mean(val.label == 1)))
    if name == LEVEL_NET:
        for k in range(LEVEL_NET_LEVELS):
            out[f"val_accuracy_level{k}"] = _accuracy(module, x, val.subset(val.extra == k), name)
    if name == "C":
        paper = (val.extra == records["opp_type1"][val.record]) | (
            val.extra == records["opp_type2"][val.record]
        )
        out["val_accuracy_paper_pairs"] = _accuracy(module, x, val.subset(paper), name)
    return out


def _regret(module, x, samples: Samples, records, batch: int = 8192) -> np.ndarray:
    """NN_A's regret per sample: the best first action's value minus the predicted one's (≥ 0;
    0 also when the prediction ties the label exactly)."""
    import torch

    out = []
    module.eval()
    with torch.inference_mode():
        for start in range(0, len(samples.label), batch):
            rec = samples.record[start : start + batch]
            eta = samples.extra[start : start + batch]
            pred = (
                module(x[torch.from_numpy(rec)], _one_hot(eta, EXTRA_SIZE["A"]))[:, : N_CLASSES["A"]]
                .argmax(1)
                .numpy()
            )
            q = records["ego_q"][rec, eta].astype(np.float64)
            out.append(q.max(axis=1) - q[np.arange(len(rec)), pred])
    return np.concatenate(out) if out else np.zeros(0)


def _percent(value: float) -> str:
    """A percentage for the table; "–" where there were no samples (NaN)."""
    return "–" if math.isnan(value) else f"{value:.2f} %"


def accuracy_table(results: dict) -> str:
    """Markdown table of validation accuracies beside the paper's."""
    lines = [
        "| net | task | validation accuracy | paper | validation samples | closed-loop states only |",
        "|---|---|---|---|---|---|",
    ]
    for name in NETS:
        if name not in results:
            continue
        r = results[name]
        note = ""
        if "val_accuracy_critical" in r:
            ties = (
                f"; an optimal action, ties included: {r['val_optimal_rate']:.2f} %"
                if "val_optimal_rate" in r
                else "; no values labelled, so no tie-aware figure"
            )
            note = f" (critical states: {r['val_accuracy_critical']:.2f} %{ties})"
        if "majority_class_accuracy" in r:
            note = f" (always 'not critical': {r['majority_class_accuracy']:.2f} %)"
        if "val_accuracy_paper_pairs" in r:
            note = f" (paper's pairs γ_opp ∈ {{γ^(1), γ^(2)}}: {r['val_accuracy_paper_pairs']:.2f} %)"
        lines.append(
            f"| NN_{name} | {r['task']} | {r['val_accuracy']:.2f} %{note} | {r['paper_accuracy']:.1f} % | "
            f"{r['n_val']} | {_percent(r['val_accuracy_closed_loop'])} |"
        )
    return "\n".join(lines)
