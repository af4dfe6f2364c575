"""The paper's figures as PNG files, drawn with matplotlib's Agg backend (no display needed).

* :func:`plot_filmstrip`: an encounter at chosen times, one row per episode (Fig. 3: the
  adaptive controller against a type-1 and a type-2 opponent from one initial condition, at
  t = 1.75, 2.5, 3.75 and 6.25 s).
* :func:`plot_beliefs`: the controller's belief histories P2(t), one panel per episode (Fig. 4).
* :func:`plot_heatmap`: a results table (for instance the tournament's success rates, rows
  car_0's policy, columns car_1's) as an annotated heatmap.
* :func:`plot_training_curves`: the evaluation success rate of ``roundabout train-rl`` runs
  against the training steps, one line per run (with its 95 % Wilson band).
* :func:`plot_traffic`: continuous traffic's measures (``roundabout traffic``) over time and
  against the flow; :func:`plot_capacity`: entry capacity against the circulating flow beside
  the HCM model (``roundabout capacity``).

Episodes are :class:`~agents.episode.EpisodeResult` objects or their saved JSON (a file written
by :func:`agents.media.episode_file.save_result`, or a play-session folder). The figures are made with
``matplotlib.figure.Figure`` and ``FigureCanvasAgg`` directly, so that importing this module
never switches pyplot's backend in the caller's process.

``python -m agents.experiments.fig3 --out-dir docs`` runs the Fig. 3 scenario and draws
``fig3_filmstrip.png`` and ``fig4_beliefs.png`` with these (running episodes is the experiments'
part; this module only draws them).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

FIG3_TIMES = (1.75, 2.5, 3.75, 6.25)  # the paper's Fig. 3 snapshot times [s]
DPI = 100


def _figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(figure)
    return figure


def _save(figure, path) -> Path:
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"plots are written as PNG; {str(path)!r} does not end in .png")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"the folder {str(path.parent)!r} for {path.name!r} does not exist")
    figure.savefig(path, format="png", dpi=DPI, bbox_inches="tight")
    return path


def _as_list(results) -> list:
    from agents.episode import EpisodeResult
    from agents.media.episode_file import load_result

    if isinstance(results, (EpisodeResult, dict, str, Path)):
        results = [results]
    results = [load_result(r) for r in results]
    if not results:
        raise ValueError("give at least one episode (an EpisodeResult or its saved JSON)")
    return results


def _check_labels(labels, count: int, what: str) -> list[str]:
    if labels is None:
        return [f"({chr(ord('a') + i)})" for i in range(count)]
    labels = [str(label) for label in labels]
    if len(labels) != count:
        raise ValueError(f"{what} must have one entry per episode ({count}), got {len(labels)}")
    return labels


def plot_filmstrip(
    results, path, times=FIG3_TIMES, config=None, names=None, row_labels=None, title=None, size: int = 360
) -> Path:
    """The encounter(s) at chosen times: one row per episode, one column per time.

    Args:
        results: an episode or a list of episodes (EpisodeResult, or its saved JSON).
        path: the PNG to write.
        times: the snapshot times [s]; each is shown at the nearest step (a time after the end of
            an episode shows its last step, marked "(ended)").
        config: the RoundaboutConfig of the episodes (default: the default config).
        names: agent -> label name, one dict for all episodes or a list of one per episode.
        row_labels: a title per row (default "(a)", "(b)", ...); a panel is titled "(a-1) t = 1.75 s".
        title: the figure's title.
        size: the side of one rendered snapshot [px].

    Returns:
        ``path`` as a Path.
    """
    from agents.media.frames import episode_frames
    from roundabout_env import RoundaboutConfig

    results = _as_list(results)
    config = RoundaboutConfig() if config is None else config
    times = [float(t) for t in np.atleast_1d(times)]
    if not times or any(not math.isfinite(t) or t < 0 for t in times):
        raise ValueError(f"times must be one or more finite times >= 0 [s], got {times}")
    if names is None or isinstance(names, dict):
        names = [names] * len(results)
    if len(names) != len(results):
        raise ValueError(f"names must be one dict, or one per episode ({len(results)}), got {len(names)}")
    row_labels = _check_labels(row_labels, len(results), "row_labels")
    figure = _figure(2.6 * len(times), 2.75 * len(results) + (0.4 if title else 0.0))
    axes = figure.subplots(len(results), len(times), squeeze=False)
    for row, (result, label, name) in enumerate(zip(results, row_labels, names)):
        frames = episode_frames(result, config, name, size=(size, size), banner=True)
        for column, t in enumerate(times):
            step = int(round(t / config.dt))
            ax = axes[row, column]
            ax.imshow(frames[min(step, result.steps)])
            ended = " (ended)" if step > result.steps else ""
            panel = (
                f"{label[:-1]}-{column + 1})"
                if label.startswith("(") and label.endswith(")")
                else f"{label},"
            )
            ax.set_title(f"{panel} t = {t:g} s{ended}", fontsize=9)
            ax.set_axis_off()
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return _save(figure, path)


def _belief_histories(results, labels, agent: str | None) -> list[tuple[str, str | None, list]]:
    """(panel title, believing car or None, P2 history) per panel, from any accepted input."""
    import numbers

    if isinstance(results, dict) and "trajectory" not in results:
        # {label: P2 history}: belief lists without their episodes.
        items = list(results.items())
        if labels is not None:
            labels = _check_labels(labels, len(items), "labels")
            items = [(label, values) for label, (_, values) in zip(labels, items)]
        return [(str(label), None, [float(v) for v in values]) for label, values in items]
    if isinstance(results, (list, tuple)) and results and all(isinstance(v, numbers.Real) for v in results):
        results = [list(results)]  # one bare history
    if (
        isinstance(results, (list, tuple))
        and results
        and all(isinstance(v, (list, tuple, np.ndarray)) for v in results)
    ):
        labels = _check_labels(labels, len(results), "labels")
        return [(label, None, [float(v) for v in values]) for label, values in zip(labels, results)]
    episodes = _as_list(results)
    labels = _check_labels(labels, len(episodes), "labels")
    panels = []
    for i, (result, label) in enumerate(zip(episodes, labels)):
        who = agent if agent is not None else next((a for a, v in result.beliefs.items() if v), None)
        values = result.beliefs.get(who) if who is not None else None
        if not values:
            raise ValueError(
                f"episode {i} has no belief history"
                + (f" for {agent}" if agent else "")
                + "; drive a car with the adaptive controller"
            )
        panels.append((label, who, [float(v) for v in values]))
    return panels


def plot_beliefs(
    results, path, labels=None, agent: str | None = None, dt: float | None = None, title=None
) -> Path:
    """Belief histories P2(t), one panel per episode (the paper's Fig. 4).

    Args:
        results: an episode or a list of episodes with a belief history (an adaptive car), as
            EpisodeResults or their saved JSON; or the histories alone: a dict {panel title: P2
            list}, a list of P2 lists, or one P2 list.
        path: the PNG to write.
        labels: a panel title per episode (default: the dict's keys, else "(a)", "(b)", ...).
        agent: the car whose beliefs are drawn (default: the first with a belief history).
        dt: the time step [s] (default: the default config's, 0.25 s); P2 of decision d is drawn at t = d·dt.
        title: the figure's title.

    Returns:
        ``path`` as a Path.

    Raises:
        ValueError: an episode has no belief history (for ``agent``), or a history is empty or
            outside [0, 1].
    """
    from roundabout_env import RoundaboutConfig

    panels = _belief_histories(results, labels, agent)
    if not panels:
        raise ValueError("give at least one belief history")
    for label, _, values in panels:
        if not values or not all(0.0 <= v <= 1.0 for v in values):
            raise ValueError(f"belief history {label!r} must be a non-empty list of probabilities in [0, 1]")
    dt = RoundaboutConfig().dt if dt is None else float(dt)
    figure = _figure(4.2 * len(panels), 3.0 + (0.3 if title else 0.0))
    axes = figure.subplots(1, len(panels), squeeze=False, sharey=True)[0]
    for i, ((label, who, values), ax) in enumerate(zip(panels, axes)):
        t = np.arange(len(values)) * dt
        ax.step(
            t,
            values,
            where="post",
            color="tab:blue",
            linewidth=2,
            label="P2(t)" if who is None else f"{who}: P2(t)",
        )
        ax.axhline(0.5, color="0.5", linestyle="--", linewidth=1)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlim(0.0, max(t[-1], dt))
        ax.set_xlabel("t [s]")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.set_ylabel("P2 (opponent is type-2)")
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return _save(figure, path)


def plot_heatmap(
    matrix,
    row_labels,
    col_labels,
    path,
    title: str,
    *,
    value_format: str = "{:.0%}",
    vmin: float | None = 0.0,
    vmax: float | None = 1.0,
    cmap: str = "RdYlGn",
    colorbar_label: str | None = None,
    xlabel: str | None = "car_1",
    ylabel: str | None = "car_0",
) -> Path:
    """A results table as an annotated heatmap (for instance success rates of every pairing).

    Args:
        matrix: numbers shaped (len(row_labels), len(col_labels)); NaN cells are left grey and
            marked "n/a".
        row_labels, col_labels: the row and column names (for instance car_0's and car_1's policies).
        path: the PNG to write.
        title: the figure's title.
        value_format: the format of each cell's annotation (default a percentage); None: no text.
        vmin, vmax: the colour scale's range (default 0..1; None: the data's range).
        cmap: a matplotlib colour map name.
        colorbar_label: the colour bar's label (default: none).
        xlabel, ylabel: the axis labels.

    Returns:
        ``path`` as a Path.

    Raises:
        ValueError: the matrix is not 2-D, does not match the labels, or has infinite values.
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    row_labels, col_labels = [str(r) for r in row_labels], [str(c) for c in col_labels]
    if matrix.ndim != 2 or matrix.shape != (len(row_labels), len(col_labels)):
        raise ValueError(
            f"matrix must have shape (rows, columns) = ({len(row_labels)}, {len(col_labels)}), got "
            f"{matrix.shape}"
        )
    if np.isinf(matrix).any():
        raise ValueError("matrix has infinite values; use NaN for missing cells")
    rows, cols = matrix.shape
    figure = _figure(max(3.5, 1.0 + 0.9 * cols), max(2.5, 1.0 + 0.6 * rows))
    ax = figure.subplots()
    masked = np.ma.masked_invalid(matrix)
    import matplotlib

    colour_map = matplotlib.colormaps[cmap].with_extremes(bad="0.85")
    image = ax.imshow(masked, cmap=colour_map, vmin=vmin, vmax=vmax, aspect="auto")
    ax.set_xticks(range(cols), col_labels, rotation=30, ha="right")
    ax.set_yticks(range(rows), row_labels)
    if xlabel:
        ax.set_xlabel(xlabel)
    if ylabel:
        ax.set_ylabel(ylabel)
    ax.set_title(title)
    if value_format is not None:
        low, high = image.get_clim()
        for r in range(rows):
            for c in range(cols):
                value = matrix[r, c]
                if np.isnan(value):
                    ax.text(c, r, "n/a", ha="center", va="center", fontsize=9, color="0.3")
                    continue
                fraction = 0.5 if high == low else (value - low) / (high - low)
                colour = "white" if fraction < 0.2 or fraction > 0.85 else "black"
                ax.text(c, r, value_format.format(value), ha="center", va="center", fontsize=9, color=colour)
    bar = figure.colorbar(image, ax=ax)
    if colorbar_label:
        bar.set_label(colorbar_label)
    figure.tight_layout()
    return _save(figure, path)


def read_eval_curve(run) -> tuple[np.ndarray, np.ndarray, int | None]:
    """(timesteps int64 (E,), success rates float64 (E,), episodes per evaluation or None) of a
    ``roundabout train-rl`` run: ``run`` its output folder (``eval.csv``, and ``train.json`` for
    the episode count) or an ``eval.csv`` file. Raises FileNotFoundError or ValueError, naming
    the file (and the row), when there is no curve to read or a value is not a step count or a
    rate in [0, 1]."""
    import csv

    from agents.json_file import read_json

    run = Path(run)
    table = run / "eval.csv" if run.is_dir() else run
    if not table.is_file():
        raise FileNotFoundError(f"no evaluation table {str(table)!r} (train-rl writes OUT/eval.csv)")
    with open(table, newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows or not {"timesteps", "success_rate"} <= set(rows[0]):
        raise ValueError(f"{str(table)!r} has no rows of timesteps,success_rate (a train-rl eval.csv)")
    steps, success = [], []
    for number, row in enumerate(rows, start=2):  # line 1 is the header
        try:
            # float first: runs before eval.csv wrote the step count in full have "1.09965e+06"
            step, rate = float(row["timesteps"]), float(row["success_rate"])
        except (TypeError, ValueError):
            step = rate = math.nan
        if not (math.isfinite(step) and step >= 0 and 0.0 <= rate <= 1.0):
            raise ValueError(
                f"{str(table)!r} line {number}: timesteps must be a step count >= 0 and success_rate a "
                f"rate in [0, 1], got {row.get('timesteps')!r}, {row.get('success_rate')!r}"
            )
        steps.append(round(step))
        success.append(rate)
    steps, success = np.array(steps, dtype=np.int64), np.array(success)
    episodes = None
    settings = table.parent / "train.json"
    if settings.is_file():
        summary = read_json(settings)
        recorded = summary.get("settings") if isinstance(summary, dict) else None
        episodes = recorded.get("eval_episodes") if isinstance(recorded, dict) else None
    return steps, success, episodes


def plot_training_curves(runs: dict, path, title: str, references: dict | None = None) -> Path:
    """Success rate against training steps, one line per run, as PNG.

    Args:
        runs: label → a ``train-rl`` output folder or its ``eval.csv`` (:func:`read_eval_curve`);
            where the folder's ``train.json`` gives the episodes per evaluation, the line has a
            band of the 95 % Wilson interval of each evaluation.
        path: the PNG to write.
        title: the figure's title.
        references: label → a success rate in [0, 1] drawn as a dashed horizontal line (for
            instance the adaptive controller's on the same opponent).

    Returns:
        ``path`` as a Path.
    """
    from agents.binomial import wilson_interval

    if not runs:
        raise ValueError("give at least one run (label -> train-rl output folder)")
    figure = _figure(6.0, 3.6)
    ax = figure.subplots()
    for label, run in runs.items():
        steps, success, episodes = read_eval_curve(run)
        (line,) = ax.plot(steps, success, marker="o", markersize=3, label=str(label))
        if episodes:
            bounds = np.array([wilson_interval(round(rate * episodes), episodes) for rate in success])
            ax.fill_between(steps, bounds[:, 0], bounds[:, 1], color=line.get_color(), alpha=0.15)
    for label, rate in (references or {}).items():
        if not 0.0 <= float(rate) <= 1.0:
            raise ValueError(f"reference {label!r} must be a success rate in [0, 1], got {rate!r}")
        ax.axhline(float(rate), linestyle="--", color="0.35", linewidth=1)
        ax.annotate(
            str(label), (0.01, float(rate)), xycoords=("axes fraction", "data"), va="bottom", fontsize=8
        )
    ax.set_xlabel("training steps")
    ax.set_ylabel("evaluation success rate")
    ax.set_ylim(0.0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(title)
    figure.tight_layout()
    return _save(figure, path)


def plot_traffic(records: list[dict], path) -> Path:
    """The traffic measures of ``roundabout traffic`` runs (records of
    :mod:`agents.experiments.traffic_runs`): cars on the road and cars queued off it over each
    run (one line per flow), and, for two flows or more, throughput, mean delay, mean queue and
    collisions / off-road exits per 1000 vehicles against the flow."""
    if not records:
        raise ValueError("give at least one traffic run record")
    several = len(records) > 1
    figure = _figure(12.0 if several else 8.0, 7.0 if several else 3.5)
    rows = 2 if several else 1
    alive, queued = figure.add_subplot(rows, 2, 1), figure.add_subplot(rows, 2, 2)
    for record in records:
        timeline = np.array(record["timeline"], dtype=float).reshape(-1, 3)
        label = f"{record['flow']:g} veh/h/arm"
        alive.plot(timeline[:, 0] / 60.0, timeline[:, 1], label=label)
        queued.plot(timeline[:, 0] / 60.0, timeline[:, 2], label=label)
    for axis, what in ((alive, "cars on the road"), (queued, "cars queued off the road")):
        axis.set_xlabel("time [min]")
        axis.set_ylabel(what)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    if several:
        flows = [record["flow"] for record in records]
        left, right = figure.add_subplot(2, 2, 3), figure.add_subplot(2, 2, 4)
        left.plot(flows, [record["throughput_veh_h"] for record in records], "o-", label="throughput [veh/h]")
        left.plot(flows, [4 * flow for flow in flows], "k:", label="demand (4 arms) [veh/h]")
        left.set_xlabel("flow per arm [veh/h]")
        left.legend(fontsize=8)
        left.grid(alpha=0.3)
        twin = left.twinx()
        twin.plot(flows, [record["delay_mean_s"] for record in records], "s--", color="tab:red")
        twin.set_ylabel("mean delay [s]", color="tab:red")
        right.plot(flows, [record["collisions_per_1000"] for record in records], "o-", label="collisions")
        right.plot(flows, [record["off_road_per_1000"] for record in records], "s-", label="off road")
        right.plot(flows, [record["removed_per_1000"] for record in records], "^-", label="stuck, removed")
        right.set_xlabel("flow per arm [veh/h]")
        right.set_ylabel("per 1000 vehicles")
        right.legend(fontsize=8)
        right.grid(alpha=0.3)
    figure.tight_layout()
    return _save(figure, path)


def plot_capacity(series: dict, path) -> Path:
    """Entry capacity against the circulating flow, one line per {label: records} (records with
    ``circulating_veh_h`` and ``entry_veh_h``: :mod:`agents.experiments.capacity`'s, or SUMO's
    from benchmarks/sumo_capacity.py), beside the HCM 6th edition's single-lane model
    c = 1380·exp(−1.02·10⁻³·v_c)."""
    if not series or not all(series.values()):
        raise ValueError("give at least one labelled list of capacity records")
    figure = _figure(6.5, 4.5)
    axis = figure.add_subplot(1, 1, 1)
    largest = 0.0
    for label, records in series.items():
        circulating = np.array([record["circulating_veh_h"] for record in records])
        entry = np.array([record["entry_veh_h"] for record in records])
        order = np.argsort(circulating, kind="stable")  # a point per demand, drawn along v_c
        axis.plot(circulating[order], entry[order], "o-", label=label)
        largest = max(largest, float(circulating.max()))
    grid = np.linspace(0.0, max(1200.0, largest * 1.1), 100)
    axis.plot(
        grid, 1380.0 * np.exp(-1.02e-3 * grid), "k--", label="HCM 6th ed.: 1380·exp(−1.02e-3·v_c) [pc/h]"
    )
    axis.set_xlabel("circulating flow in front of the entry v_c [veh/h]")
    axis.set_ylabel("entry capacity [veh/h]")
    axis.set_ylim(bottom=0.0)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    return _save(figure, path)
