"""The lone car's cost-to-go: what a car can still earn beyond the search horizon (issue 21).

The receding-horizon search sees n steps; a car that parks where it can never leave (docs/road.md:
at rest facing a kerb, on the wrong side of a marking near its exit) pays for it only beyond
them. With ``RoundaboutConfig.terminal_value = "lone_car"`` the cumulative reward of a sequence
gets a terminal term λ^n·V(X(t+n)), where V estimates the discounted reward Σ_{j≥0} λ^j R(X(t+n+j+1))
a lone car can still earn from its state along its route.

V is the value of the lone car's problem, by value iteration on a grid, for each of the twelve
routes, built once per road config (:func:`cost_to_go_tables`, cached on disk under the config
hash and the road fingerprint):

* the state is (x, y) on a square grid of ``CELL`` metres over the whole road, the heading on
  H = 2π / (ω·Δt) slices (32 for the paper's π/4 rad/s turn: a turn moves exactly one slice) and
  the speed on the multiples of the smallest speed change of an action (9 values, 0..5 m/s at
  0.625 m/s), so the dynamics of eq. (1) move a grid state to a grid heading and speed exactly
  and only the position is interpolated (bilinear);
* the stage reward is the env's own part of R (φ2, φ3, φ5, φ6, as the search scores it) at the
  state reached; φ3 with the route index of a car placed there by hand
  (:func:`roundabout_env.core.start_route_index`);
* a state whose c-zone is off the road ends the lone car's encounter: it keeps its stage reward
  forever (R / (1 − λ)); a state past the objective's gate earns φ6 at v_max forever (the most a
  car that left can be credited).

The branch and bound stays exact with the terminal term: below a node, every leaf position lies
in a disc the search knows (:func:`agents.drivers.bounds.leaf_disc_radius`), and an interpolated
value is a convex combination of its cell's node values, so the largest node value of the cells
the disc touches, of the headings and speeds the leaves can have, bounds every leaf's
(:func:`region_maximum`).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from roundabout_env.core import start_route_index
from roundabout_env.features import Feature, own_features
from roundabout_env.geometry import N_ARMS
from roundabout_env.model import RoundaboutModel, road_fingerprint

#: Grid cell [m] of the position; 1 m keeps a route's table at 92 × 92 nodes × 288 (heading, speed) slices.
CELL = 1.0

#: Value-iteration sweeps: the error falls as λ^sweeps (0.8^40 ≈ 1.3e-4 of the first one).
SWEEPS = 40

#: The format of the cached tables; a cache of another version is rebuilt.
TABLE_VERSION = 2


class CostToGoGrid(NamedTuple):
    """The grid of every route's table: origin (x0, y0) [m] of cell (0, 0), cell size [m], nx, ny
    nodes, headings H (slice h is heading −π + h·2π/H, :func:`heading_of`), speeds S (speed
    s·speed_step [m/s])."""

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int
    headings: int
    speeds: int
    speed_step: float


def grid_of(model: RoundaboutModel) -> CostToGoGrid:
    """The :class:`CostToGoGrid` of a model, or a ValueError when its actions do not move a grid
    heading and speed onto the grid (turn steps and speed changes must be whole slices)."""
    cfg = model.config
    turn_steps = sorted({abs(w) * cfg.dt for _, w in cfg.actions if w != 0.0})
    speed_steps = sorted({abs(a) * cfg.dt for a, _ in cfg.actions if a != 0.0})
    if not turn_steps or not speed_steps:
        raise ValueError("terminal_value='lone_car' needs actions that turn and actions that change speed")
    headings = round(2.0 * math.pi / turn_steps[0])
    speed_step = speed_steps[0]
    speeds = round(cfg.v_max / speed_step) + 1
    exact = all(abs(s / turn_steps[0] - round(s / turn_steps[0])) < 1e-9 for s in turn_steps) and all(
        abs(s / speed_step - round(s / speed_step)) < 1e-9 for s in speed_steps
    )
    if (
        not exact
        or abs(headings * turn_steps[0] - 2.0 * math.pi) > 1e-9
        or abs((speeds - 1) * speed_step - cfg.v_max) > 1e-9
    ):
        raise ValueError(
            "terminal_value='lone_car' needs turn steps ω·Δt that divide 2π and are multiples of the "
            "smallest one, and speed changes a·Δt that divide v_max likewise; got turn steps "
            f"{turn_steps} rad and speed changes {speed_steps} m/s with v_max = {cfg.v_max}"
        )
    extent = cfg.outer_radius + cfg.arm_length + CELL
    cells = int(math.ceil(2.0 * extent / CELL)) + 1
    return CostToGoGrid(-extent, -extent, CELL, cells, cells, headings, speeds, speed_step)


@njit(cache=True)
def heading_of(slice_index, headings):
    """The heading [rad] in [−π, π) of slice ``slice_index`` of ``headings``."""
    return -math.pi + 2.0 * math.pi * slice_index / headings


def route_indices(route: np.ndarray, grid: CostToGoGrid) -> np.ndarray:
    """int64 (ny, nx): the route index of a car at each node (placed there by hand:
    :func:`roundabout_env.core.start_route_index`)."""
    return np.array(
        [
            [
                start_route_index((grid.x0 + ix * grid.cell, grid.y0 + iy * grid.cell), route)
                for ix in range(grid.nx)
            ]
            for iy in range(grid.ny)
        ],
        dtype=np.int64,
    )


@njit(cache=True, parallel=True)
def stage_table(route, exit_arm, index, grid, table, zones, weights):
    """(reward float64 (ny, nx, H, S), kind int8 (ny, nx, H)): the own stage reward of each grid
    state and whether it is on the road (0), off the road (1, the encounter ends) or past the
    objective (2)."""
    x0, y0, cell, v_step = grid[0], grid[1], grid[2], grid[7]
    nx, ny, headings, speeds = int(grid[3]), int(grid[4]), int(grid[5]), int(grid[6])
    reward = np.empty((ny, nx, headings, speeds))
    kind = np.zeros((ny, nx, headings), dtype=np.int8)
    for iy in prange(ny):
        for ix in range(nx):
            x = x0 + ix * cell
            y = y0 + iy * cell
            k = index[iy, ix]
            for h in range(headings):
                off_road, distance, marking, _ = own_features(
                    x, y, heading_of(h, headings), 0.0, route, k, exit_arm, table, zones
                )
                if off_road < 0.0:
                    kind[iy, ix, h] = 1
                elif k >= route.shape[0]:
                    kind[iy, ix, h] = 2
                base = (
                    weights[Feature.OFF_ROAD] * off_road
                    + weights[Feature.DISTANCE] * distance
                    + weights[Feature.MARKING] * marking
                )
                for s in range(speeds):
                    reward[iy, ix, h, s] = base + weights[Feature.SPEED] * s * v_step
    return reward, kind


@njit(cache=True)
def grid_cell(x, y, grid):
    """(ix, iy, tx, ty): the cell of position (x, y) [m] on the grid (float64 (9,),
    :func:`packed_grid`) and the position's fractions across it, 0..1; ix = −1 beyond the grid."""
    fx = (x - grid[0]) / grid[2]
    fy = (y - grid[1]) / grid[2]
    ix = int(math.floor(fx))
    iy = int(math.floor(fy))
    if ix < 0 or iy < 0 or ix + 1 >= int(grid[3]) or iy + 1 >= int(grid[4]):
        return -1, -1, 0.0, 0.0
    return ix, iy, fx - ix, fy - iy


@njit(cache=True)
def bilinear(values, x, y, h, s, grid):
    """values (ny, nx, H, S) at position (x, y) [m], slice (h, s), bilinear in the position;
    grid float64 (9,) (:func:`packed_grid`); its last entry beyond the grid."""
    ix, iy, tx, ty = grid_cell(x, y, grid)
    if ix < 0:
        return grid[8]
    return (1.0 - ty) * ((1.0 - tx) * values[iy, ix, h, s] + tx * values[iy, ix + 1, h, s]) + ty * (
        (1.0 - tx) * values[iy + 1, ix, h, s] + tx * values[iy + 1, ix + 1, h, s]
    )


@njit(cache=True)
def ends_of_encounters(reward, kind, discount, gone):
    """W float64 (ny, nx, H, S) to start from: R / (1 − λ) (staying put for ever) on and off the
    road, R + λ·gone past the objective (gone = w6·v_max / (1 − λ))."""
    after = np.empty_like(reward)
    ny, nx, headings, speeds = reward.shape
    for iy in range(ny):
        for ix in range(nx):
            for h in range(headings):
                for s in range(speeds):
                    if kind[iy, ix, h] == 2:
                        after[iy, ix, h, s] = reward[iy, ix, h, s] + discount * gone
                    else:
                        after[iy, ix, h, s] = reward[iy, ix, h, s] / (1.0 - discount)
    return after


@njit(cache=True, parallel=True)
def bellman_sweep(after, kind, grid, moves, dt, value):
    """value ← max_a W(f(s, a)) on every road state s (kind 0), W = ``after``: the position by
    eq. (1), the heading and speed slice by ``moves`` int64 (A, 2) (slices turned, slices of
    speed changed)."""
    x0, y0, cell = grid[0], grid[1], grid[2]
    nx, ny, headings, speeds, v_step = int(grid[3]), int(grid[4]), int(grid[5]), int(grid[6]), grid[7]
    for iy in prange(ny):
        for ix in range(nx):
            for h in range(headings):
                if kind[iy, ix, h] != 0:
                    continue
                heading = heading_of(h, headings)
                step_x = math.cos(heading) * dt
                step_y = math.sin(heading) * dt
                for s in range(speeds):
                    x = x0 + ix * cell + s * v_step * step_x
                    y = y0 + iy * cell + s * v_step * step_y
                    best = -np.inf
                    for a in range(moves.shape[0]):
                        h2 = (h + moves[a, 0]) % headings
                        s2 = min(max(s + moves[a, 1], 0), speeds - 1)
                        best = max(best, bilinear(after, x, y, h2, s2, grid))
                    value[iy, ix, h, s] = best


@njit(cache=True, parallel=True)
def back_up(reward, kind, discount, value, after):
    """after ← R + λ·value on the road states (kind 0)."""
    ny, nx, headings, speeds = reward.shape
    for iy in prange(ny):
        for ix in range(nx):
            for h in range(headings):
                if kind[iy, ix, h] == 0:
                    for s in range(speeds):
                        after[iy, ix, h, s] = reward[iy, ix, h, s] + discount * value[iy, ix, h, s]


def value_iteration(reward, kind, grid, moves, model) -> np.ndarray:
    """V float32 (ny, nx, H, S) of the lone car: V(s) = max_a W(f(s, a)), W = R + λV on the road,
    R / (1 − λ) off it, R + λ·w6·v_max / (1 − λ) past the objective (module docstring); off the
    road and past the objective V is W less the stage reward, over λ (the search never looks a
    state up beyond an encounter's end; kept finite). ``SWEEPS`` Jacobi sweeps."""
    cfg = model.config
    gone = model.weights[Feature.SPEED] * cfg.v_max / (1.0 - cfg.discount)
    after = ends_of_encounters(reward, kind, cfg.discount, gone)
    grid = grid.copy()
    grid[8] = after.min()
    value = (after - reward) / cfg.discount
    for _ in range(SWEEPS):
        bellman_sweep(after, kind, grid, moves, cfg.dt, value)
        back_up(reward, kind, cfg.discount, value, after)
    return value.astype(np.float32)


def slice_moves(model: RoundaboutModel, grid: CostToGoGrid) -> np.ndarray:
    """int64 (A, 2): the heading slices each action turns by and the speed slices it changes by."""
    cfg = model.config
    return np.array(
        [
            [round(w * cfg.dt * grid.headings / (2.0 * math.pi)), round(a * cfg.dt / grid.speed_step)]
            for a, w in cfg.actions
        ],
        dtype=np.int64,
    )


@njit(cache=True)
def terminal_value(tables, grid, entry_arm, exit_arm, x, y, heading, speed):
    """V of route (entry_arm, exit_arm) at pose (x [m], y [m], heading [rad], speed [m/s]):
    ``tables`` float32 (4, 4, ny, nx, H, S) from :func:`cost_to_go_tables`, ``grid`` float64 (9,)
    (:func:`packed_grid`); interpolated linearly in position, heading (periodic) and speed, the
    table's minimum beyond the grid (off the road)."""
    v_step, headings, speeds = grid[7], int(grid[5]), int(grid[6])
    ix, iy, tx, ty = grid_cell(x, y, grid)
    if ix < 0:
        return grid[8]
    fh = (heading + math.pi) / (2.0 * math.pi) * headings
    h0 = int(math.floor(fh))
    th = fh - h0
    h0 = h0 % headings
    h1 = (h0 + 1) % headings
    fs = min(max(speed / v_step, 0.0), speeds - 1.0)
    s0 = min(int(math.floor(fs)), speeds - 2)
    ts = fs - s0
    total = 0.0
    for cy in range(2):
        wy = ty if cy else 1.0 - ty
        for cx in range(2):
            wxy = wy * (tx if cx else 1.0 - tx)
            for ch in range(2):
                h = h1 if ch else h0
                wh = wxy * (th if ch else 1.0 - th)
                for cs in range(2):
                    ws = wh * (ts if cs else 1.0 - ts)
                    total += ws * tables[entry_arm, exit_arm, iy + cy, ix + cx, h, s0 + cs]
    return total


class LeafRegion(NamedTuple):
    """Where the leaves below a search node can be (numbers only: no reference counting per
    call): position within ``radius`` [m] of (x, y) [m], heading within ``turns`` turn steps of
    ``heading`` [rad], speed in [speed_low, speed_high] [m/s]."""

    x: float
    y: float
    radius: float
    heading: float
    turns: int
    speed_low: float
    speed_high: float


@njit(cache=True)
def region_maximum(tables, entry_arm, exit_arm, region, grid):
    """The largest table value of route (entry_arm, exit_arm) over every grid node that
    :func:`terminal_value` can weigh for a pose in ``region`` (a :class:`LeafRegion`): the nodes of
    the cells its disc touches, of the heading slices around its headings and the speed slices
    around its speeds. An interpolated value is a convex combination of such nodes, so this
    bounds the terminal value of every leaf in the region."""
    x0, y0, cell, v_step = grid[0], grid[1], grid[2], grid[7]
    nx, ny, headings, speeds = int(grid[3]), int(grid[4]), int(grid[5]), int(grid[6])
    low_x = max(int(math.floor((region.x - region.radius - x0) / cell)), 0)
    low_y = max(int(math.floor((region.y - region.radius - y0) / cell)), 0)
    high_x = min(int(math.floor((region.x + region.radius - x0) / cell)) + 1, nx - 1)
    high_y = min(int(math.floor((region.y + region.radius - y0) / cell)) + 1, ny - 1)
    spread = region.turns * 2.0 * math.pi / headings
    first_h = int(math.floor((region.heading - spread + math.pi) / (2.0 * math.pi) * headings))
    last_h = min(
        int(math.floor((region.heading + spread + math.pi) / (2.0 * math.pi) * headings)) + 1,
        first_h + headings - 1,
    )
    low_s = min(int(math.floor(max(region.speed_low, 0.0) / v_step)), speeds - 2)
    high_s = min(int(math.floor(region.speed_high / v_step)) + 1, speeds - 1)
    best = grid[8]  # the value beyond the grid, if the disc reaches out of it
    for iy in range(low_y, high_y + 1):
        for ix in range(low_x, high_x + 1):
            for slice_index in range(first_h, last_h + 1):
                h = slice_index % headings
                for s in range(low_s, high_s + 1):
                    best = max(best, tables[entry_arm, exit_arm, iy, ix, h, s])
    return best


def packed_grid(model: RoundaboutModel, tables: np.ndarray) -> np.ndarray:
    """float64 (9,): the :class:`CostToGoGrid` of the model and the tables' minimum (the value
    beyond the grid), as :func:`terminal_value` reads them."""
    return np.array([*grid_of(model), float(np.min(tables))], dtype=np.float64)


def cache_path(model: RoundaboutModel) -> Path:
    """Where the model's tables are cached (:func:`cost_to_go_tables`)."""
    folder = Path(os.environ.get("ROUNDABOUT_CACHE", Path.home() / ".cache" / "roundabout-env"))
    key = hashlib.sha256(
        f"{model.config.config_hash()}-{road_fingerprint(model)}-{TABLE_VERSION}-{CELL}-{SWEEPS}".encode()
    ).hexdigest()[:16]
    return folder / f"cost_to_go-{key}.npy"


def build_tables(model: RoundaboutModel) -> np.ndarray:
    """float32 (4, 4, ny, nx, H, S): V of route (entry, exit) (entry == exit rows are unused zeros)."""
    grid = grid_of(model)
    packed = np.array([*grid, 0.0], dtype=np.float64)
    moves = slice_moves(model, grid)
    tables = np.zeros((N_ARMS, N_ARMS, grid.ny, grid.nx, grid.headings, grid.speeds), dtype=np.float32)
    for entry in range(N_ARMS):
        for exit_arm in range(N_ARMS):
            if entry == exit_arm:
                continue
            route = model.route(entry, exit_arm)
            index = route_indices(route, grid)
            reward, kind = stage_table(
                route, exit_arm, index, packed, model.table, model.zones, model.weights
            )
            tables[entry, exit_arm] = value_iteration(reward, kind, packed, moves, model)
    return tables


def cost_to_go_tables(model: RoundaboutModel) -> np.ndarray:
    """:func:`build_tables` of the model, from the disk cache when it holds this config's (the
    file name carries the config hash, the road fingerprint and the table format; a file that does
    not load as a table of the grid's shape is built again), built and saved otherwise (written to
    a temporary file and renamed, so parallel builders never see half a file). The folder is
    ``$ROUNDABOUT_CACHE``, by default ``~/.cache/roundabout-env``."""
    path = cache_path(model)
    grid = grid_of(model)
    shape = (N_ARMS, N_ARMS, grid.ny, grid.nx, grid.headings, grid.speeds)
    try:
        tables = np.load(path)
        if tables.shape == shape and tables.dtype == np.float32:
            return tables
    except (OSError, ValueError, EOFError):  # absent, truncated or not an array file
        pass
    tables = build_tables(model)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npy", delete=False) as handle:
        np.save(handle, tables)
    os.replace(handle.name, path)
    return tables
