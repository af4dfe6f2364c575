"""What holds NN_C (the explicit controller's type estimate η) below the paper: a diagnosis on the
critical records of a labelled data set (issue 23 item 2).

NN_C maps (X, γ_opp) to η, the opponent type whose predicted first action is nearest to the
applied one. On the paper's pairs (γ_opp = γ^(1) or γ^(2)) it must tell which of the two
differing actions is the type-1 one. Per source of records (random states, closed-loop and DAgger
states), on the critical records (the opponent's level-1 and level-2 first actions differ), this
prints:

1. the most common (γ^(1), γ^(2)) pairs, and what the applied action alone gives (the majority
   η per applied action): the floor a net that does not read X would reach;
2. the weights' NN_C on the paper's pairs;
3. η from the nearest rule on NN_L's predicted level-1 and level-2 actions of the opponent (the
   distilled level-k net, from the opponent's own view): whether predicting both actions first
   does better than NN_C;
4. with ``--values N``, N of those records labelled again with the values per first action of the
   opponent's level-1 and level-2 searches (the data set's labels must come back the same), and
   NN_C's accuracy by the smaller of the two labels' margins (best minus second-best value): whether
   the misses are near-ties.

    python benchmarks/eta_diagnosis.py --data DATA                # a data set of `roundabout distill`
    python benchmarks/eta_diagnosis.py --data DATA --values 1500  # and the margins (about 70 s per
                                                                  # 1500 random states, one core)
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

ACTION_NAMES = ("maintain", "accelerate", "decelerate", "hard brake", "left", "right")
MARGIN_BINS = ((0.0, 0.01), (0.01, 1.0), (1.0, 5.0), (5.0, 25.0), (25.0, float("inf")))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--data", required=True, help="a labelled data set (roundabout distill dataset/dagger)"
    )
    parser.add_argument("--explicit", default=None, help="NN_A/B/C weights (default: the shipped ones)")
    parser.add_argument("--level-k", default=None, help="NN_L weights (default: the shipped ones)")
    parser.add_argument("--values", type=int, default=0, help="records per source labelled again with values")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sample labelled again")
    args = parser.parse_args(argv)

    import numpy as np

    from agents.distill.dataset import SOURCES, load_dataset
    from agents.distill.labels import Labeller, adaptive_labels
    from agents.distill.train import eta_labels
    from agents.explicit.features import FeatureBuilder
    from agents.explicit.model_file import LEVEL_K_FORMAT, load_model
    from roundabout_env import RoundaboutConfig
    from roundabout_env.model import shared_model

    config = RoundaboutConfig()
    model = shared_model(config)
    records = load_dataset(args.data, config)
    records.update(adaptive_labels(records))
    controls = model.controls
    nets_c = load_model(args.explicit, config)
    nets_l = load_model(args.level_k, config, kind=LEVEL_K_FORMAT)
    builder = FeatureBuilder(model)
    critical = (records["opp_type1"] >= 0) & (records["opp_type1"] != records["opp_type2"])

    def features(idx, car):
        r = records
        return builder.from_records(
            r["poses"][idx], r["arms"][idx], r["route_index"][idx], r["active"][idx], car
        )

    def nn_c_paper_pairs(idx, t1, t2):
        """Per record, the share of its paper pairs NN_C gets right (NaN: none)."""
        x = nets_c.normalise(features(idx, records["ego"][idx].astype(np.int64)))
        right, count = np.zeros(len(idx)), np.zeros(len(idx))
        for a in range(controls.shape[0]):
            keep = (t1 == a) | (t2 == a)
            logits = nets_c.nets["C"].logits_batch(x[keep], np.full(keep.sum(), a))
            right[keep] += np.where(logits[:, 1] > logits[:, 0], 2, 1) == np.where(t1[keep] == a, 1, 2)
            count[keep] += 1
        return right / np.maximum(count, 1)

    for code, source in enumerate(SOURCES):
        idx = np.nonzero(critical & (records["source"] == code))[0]
        if not len(idx):
            continue
        t1, t2 = records["opp_type1"][idx].astype(np.int64), records["opp_type2"][idx].astype(np.int64)
        pairs = np.zeros((6, 6), dtype=np.int64)
        np.add.at(pairs, (t1, t2), 1)
        top = np.argsort(-pairs, axis=None)[:6]
        common = ", ".join(
            f"({ACTION_NAMES[i]}, {ACTION_NAMES[j]}) {pairs[i, j]}"
            for i, j in zip(*np.unravel_index(top, pairs.shape))
        )
        floor_right = sum(max(np.sum(t1 == a), np.sum(t2 == a)) for a in range(6))
        print(f"\n[{source}] {len(idx)} critical records of {int(np.sum(records['source'] == code))}")
        print(f"  most common (type-1, type-2) actions: {common}")
        print(
            f"  the applied action alone (majority η per action): {100 * floor_right / (2 * len(idx)):.1f} %"
        )
        print(f"  NN_C on the paper pairs: {100 * np.mean(nn_c_paper_pairs(idx, t1, t2)):.1f} %")
        opponent = 1 - records["ego"][idx].astype(np.int64)
        x_opp = nets_l.normalise(features(idx, opponent))
        p1, p2 = (nets_l.level_actions(x_opp, np.full(len(idx), k)) for k in (1, 2))
        rule = [eta_labels(np.full(len(idx), a), p1, p2, controls) for a in range(6)]
        rule_right = sum(
            np.sum((rule[a] == np.where(t1 == a, 1, 2))[(t1 == a) | (t2 == a)]) for a in range(6)
        )
        print(
            f"  NN_L from the opponent's view: level-1 action {100 * np.mean(p1 == t1):.1f} %, level-2 "
            f"{100 * np.mean(p2 == t2):.1f} %, both {100 * np.mean((p1 == t1) & (p2 == t2)):.1f} %; the "
            f"nearest rule on them: {100 * rule_right / (2 * len(idx)):.1f} % on the paper pairs (ties wrong)"
        )
        if args.values <= 0:
            continue
        sample = np.sort(
            np.random.default_rng(args.seed).choice(idx, min(args.values, len(idx)), replace=False)
        )
        opp = 1 - records["ego"][sample].astype(np.int64)
        mask = np.zeros((len(sample), 2, 4), dtype=bool)
        mask[np.arange(len(sample)), opp, 1] = mask[np.arange(len(sample)), opp, 2] = True
        start = time.perf_counter()
        actions, q = Labeller(model).label(
            records["poses"][sample], records["arms"][sample], records["route_index"][sample],
            records["active"][sample], mask,
        )  # fmt: skip
        if not np.array_equal(actions, records["level_action"][sample]):
            raise SystemExit(f"{args.data}: the labels computed again differ from the data set's")
        values = np.sort(q[np.arange(len(sample)), opp], axis=2)  # (M, 4, 6)
        margin = np.minimum(*(values[:, k, -1] - values[:, k, -2] for k in (1, 2)))
        accuracy = nn_c_paper_pairs(
            sample,
            records["opp_type1"][sample].astype(np.int64),
            records["opp_type2"][sample].astype(np.int64),
        )
        print(
            f"  {len(sample)} records labelled again with values in {time.perf_counter() - start:.0f} s; "
            "the smaller label margin, quantiles 10/25/50/75/90 %: "
            + " / ".join(f"{m:.3g}" for m in np.quantile(margin, [0.1, 0.25, 0.5, 0.75, 0.9]))
        )
        for low, high in MARGIN_BINS:
            inside = (margin >= low) & (margin < high)
            if inside.any():
                print(
                    f"    margin in [{low:g}, {high:g}): {inside.sum()} records "
                    f"({100 * inside.mean():.1f} %), NN_C {100 * accuracy[inside].mean():.1f} %"
                )


if __name__ == "__main__":
    main()
