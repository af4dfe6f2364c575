"""``roundabout plot-training``: the training curves (evaluation success vs steps) of train-rl runs."""

from __future__ import annotations

import argparse

from agents.help_format import DefaultsHelpFormatter


def _labelled(text: str) -> tuple[str, str]:
    label, sep, value = text.partition("=")
    if not sep or not label or not value:
        raise argparse.ArgumentTypeError(f"expected LABEL=VALUE, got {text!r}")
    return label, value


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "plot-training",
        help="plot the evaluation success rate of train-rl runs against the training steps (PNG)",
        description="Read OUT/eval.csv (and OUT/train.json for the episodes per evaluation) of each "
        "train-rl run and draw its success rate against the training steps, one line per run, with "
        "the 95 % Wilson band of each evaluation.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument(
        "runs", nargs="+", type=_labelled, metavar="LABEL=RUN", help="a label and a train-rl output folder"
    )
    parser.add_argument("--out", default="training_curves.png", help="the PNG to write")
    parser.add_argument("--title", default="evaluation success during training", help="figure title")
    parser.add_argument(
        "--reference",
        action="append",
        type=_labelled,
        metavar="LABEL=RATE",
        help="a dashed line at a success rate in [0, 1], e.g. adaptive=0.977 (repeatable)",
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    from agents.media.plots import plot_training_curves

    references = {}
    for label, rate in args.reference or []:
        try:
            references[label] = float(rate)
        except ValueError:
            raise SystemExit(
                f"plot-training: --reference {label}={rate}: the rate must be a number"
            ) from None
    path = plot_training_curves(dict(args.runs), args.out, args.title, references)
    print(f"wrote {path}")
    return 0
