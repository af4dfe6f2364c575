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

The branch and bound stays exact with the terminal term. A node this few actions from the leaves
(``ENUMERATED_ACTIONS``) is bounded by V at each of its leaves, evaluated without the rest of
the search's work (:func:`enumerated_maximum`). Further up, every leaf position lies in a disc
the search knows (:func:`agents.drivers.bounds.leaf_disc_radius`) and in the cone of headings
the steps between can take (the car never reverses); an interpolated value is a convex
combination of its cell's node values, and at each node the leaves' headings lie whole slices
from the node's (a turn is whole slices) with speeds each turn allows (:func:`turn_speed_reach`),
so the largest such node value over the cells the disc and cone meet bounds every leaf's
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
from roundabout_env.dynamics import wrap_angle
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
def terminal_value(terminal, entry_arm, exit_arm, x, y, heading, speed):
    """V of route (entry_arm, exit_arm) at pose (x [m], y [m], heading [rad], speed [m/s]):
    ``terminal`` a :class:`CostToGo`; interpolated linearly in position, heading (periodic) and
    speed, the tables' minimum beyond the grid (off the road)."""
    return interpolated(terminal.values, terminal.grid, entry_arm, exit_arm, x, y, heading, speed)


@njit(cache=True, inline="always")
def interpolated(flat, grid, entry_arm, exit_arm, x, y, heading, speed):
    """A table of shape (4, 4, ny, nx, H, S), given flat (C order, float32), of route
    (entry_arm, exit_arm) at pose (x [m], y [m], heading [rad], speed [m/s]), linear in position,
    heading (periodic) and speed (16 nodes); grid float64 (9,) (:func:`packed_grid`), its last
    entry beyond the grid. Flat, so each node is one offset from the first (no index of six)."""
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
    step_x = headings * speeds
    step_y = int(grid[3]) * step_x
    first = (((entry_arm * N_ARMS + exit_arm) * int(grid[4]) + iy) * int(grid[3]) + ix) * step_x + s0
    total = 0.0
    for cy in range(2):
        wy = ty if cy else 1.0 - ty
        for cx in range(2):
            wxy = wy * (tx if cx else 1.0 - tx)
            for ch in range(2):
                node = first + cy * step_y + cx * step_x + (h1 if ch else h0) * speeds
                wh = wxy * (th if ch else 1.0 - th)
                for cs in range(2):
                    ws = wh * (ts if cs else 1.0 - ts)
                    total += ws * flat[node + cs]
    return total


@njit(cache=True, parallel=True)
def last_action_maxima(tables, moves):
    """float32 like ``tables`` (4, 4, ny, nx, H, S): at each node (h, s) the largest V over the
    nodes one action moves it to, (h + turned slices) mod H and the speed slice s + changed
    slices clipped to 0..S − 1 (``moves`` int64 (A, 2), :func:`slice_moves`).

    An action moves neither the position nor the fraction a heading lies across its slice, and
    moves a speed by whole slices, clipped where the speed saturates (then both of its
    interpolation nodes clip to the same end); so V of each of a pose's A children, before the
    position moves on, is the same convex combination of these shifted nodes, and the table
    interpolated at the pose (:func:`interpolated`) bounds the largest of them."""
    routes, _, ny, nx, headings, speeds = tables.shape
    out = np.empty_like(tables)
    for row in prange(routes * routes * ny):
        entry, exit_arm, iy = row // (routes * ny), (row // ny) % routes, row % ny
        for ix in range(nx):
            for h in range(headings):
                for s in range(speeds):
                    best = -np.inf
                    for a in range(moves.shape[0]):
                        h2 = (h + moves[a, 0]) % headings
                        s2 = min(max(s + moves[a, 1], 0), speeds - 1)
                        best = max(best, tables[entry, exit_arm, iy, ix, h2, s2])
                    out[entry, exit_arm, iy, ix, h, s] = best
    return out


def turn_speed_reach(model: RoundaboutModel, grid: CostToGoGrid) -> np.ndarray:
    """float64 (n + 1, 2·J + 1, 2), J = n·(the most heading slices one action turns): for m
    actions whose turns add up to j heading slices (index j + J), the largest sum of their speed
    gains max(a, 0)·Δt and the smallest sum of their speed losses min(a, 0)·Δt [m/s]; −inf and
    +inf where no m actions turn by j. Speed saturation only narrows the speeds these sums allow
    (a car at rest stays at 0 when it brakes), so a leaf m actions below a node of speed v whose
    heading is j slices from the node's has a speed in [max(v + loss, 0), min(v + gain, v_max)]:
    with the paper's actions a step spent turning is a step the speed does not change."""
    cfg = model.config
    turns = slice_moves(model, grid)[:, 0]
    gains = [max(a, 0.0) * cfg.dt for a, _ in cfg.actions]
    losses = [min(a, 0.0) * cfg.dt for a, _ in cfg.actions]
    widest = cfg.horizon * int(np.abs(turns).max())
    reach = np.empty((cfg.horizon + 1, 2 * widest + 1, 2))
    reach[..., 0], reach[..., 1] = -np.inf, np.inf
    reach[0, widest] = 0.0
    for m in range(1, cfg.horizon + 1):
        for j in np.flatnonzero(np.isfinite(reach[m - 1, :, 0])):
            for turn, gain, loss in zip(turns, gains, losses):
                reach[m, j + turn, 0] = max(reach[m, j + turn, 0], reach[m - 1, j, 0] + gain)
                reach[m, j + turn, 1] = min(reach[m, j + turn, 1], reach[m - 1, j, 1] + loss)
    return reach


class CostToGo(NamedTuple):
    """What a search reads of the terminal term: ``tables`` float32 (4, 4, ny, nx, H, S) of V
    (:func:`cost_to_go_tables`) and ``values`` the same, flat (:func:`interpolated`);
    ``speed_max`` float32 (4, 4, ny, nx, H), their largest value over the speeds;
    ``last_action`` their largest value over one action's heading and speed change
    (:func:`last_action_maxima`), flat like ``values``; ``grid`` float64 (9,)
    (:func:`packed_grid`); ``reach`` float64 (n + 1, 2·J + 1, 2) (:func:`turn_speed_reach`);
    ``turn_step`` [rad], the largest heading change of one action, |ω|·Δt."""

    tables: np.ndarray
    values: np.ndarray
    speed_max: np.ndarray
    last_action: np.ndarray
    grid: np.ndarray
    reach: np.ndarray
    turn_step: float


def cost_to_go(model: RoundaboutModel) -> CostToGo:
    """The model's :class:`CostToGo`: its tables from the disk cache (built there the first time)."""
    tables = np.ascontiguousarray(cost_to_go_tables(model))
    return CostToGo(
        tables,
        tables.reshape(-1),
        np.ascontiguousarray(tables.max(axis=-1)),
        last_action_maxima(tables, slice_moves(model, grid_of(model))).reshape(-1),
        packed_grid(model, tables),
        turn_speed_reach(model, grid_of(model)),
        float(np.abs(model.controls[:, 1]).max() * model.config.dt),
    )


def no_cost_to_go() -> CostToGo:
    """The placeholder :class:`CostToGo` of a config without a terminal term (never read)."""
    return CostToGo(
        np.zeros((1,) * 6, dtype=np.float32),
        np.zeros(1, dtype=np.float32),
        np.zeros((1,) * 5, dtype=np.float32),
        np.zeros(1, dtype=np.float32),
        np.zeros(9),
        np.zeros((1, 1, 2)),
        0.0,
    )


class LeafRegion(NamedTuple):
    """Where the leaves ``actions`` actions below a search node can be (numbers only: no
    reference counting per call): the node's next position (x, y) [m] (the same for all its
    children), heading [rad] and speed [m/s]; the leaves' positions lie within ``radius`` [m] of
    (x, y) and, when ``cone`` [rad] < π/2, within ``cone`` of the node's heading seen from there
    (each step moves along a heading at most that far from the node's: the car never reverses)."""

    x: float
    y: float
    radius: float
    cone: float
    heading: float
    actions: int
    speed: float


@njit(cache=True)
def _box_meets_cone(x0, x1, y0, y1, region):
    """Whether the box [x0, x1] × [y0, y1] [m] meets both half-planes whose intersection is the
    region's cone (convex: cone < π/2), tested at the box's corners."""
    inside_left = -np.inf
    inside_right = -np.inf
    left, right = region.heading + region.cone, region.heading - region.cone
    for corner_x in (x0, x1):
        for corner_y in (y0, y1):
            dx, dy = corner_x - region.x, corner_y - region.y
            inside_left = max(inside_left, dx * math.sin(left) - dy * math.cos(left))
            inside_right = max(inside_right, dy * math.cos(right) - dx * math.sin(right))
    return inside_left >= -1e-9 and inside_right >= -1e-9


@njit(cache=True)
def _node_maximum(terminal, entry_arm, exit_arm, ix, iy, region):
    """The largest V a leaf of the region can take from node (ix, iy): V interpolated in heading
    and speed at the node, over every turn of j slices the leaves can make and every speed they
    can have after it (``terminal.reach``, :func:`turn_speed_reach`). A turn moves the heading by
    whole slices, so every leaf's heading lies the same fraction across its slice as the node's;
    a speed change moves the speed by whole slices too, so a leaf's speed is the node's plus a
    whole number of slices, or 0 or v_max where it saturated. Where a turn's speeds span every
    slice, the two headings' largest values over the speeds bound it at less cost."""
    tables, speed_max, grid, reach = terminal.tables, terminal.speed_max, terminal.grid, terminal.reach
    v_step, headings, speeds = grid[7], int(grid[5]), int(grid[6])
    fh = (region.heading + math.pi) / (2.0 * math.pi) * headings
    base = int(math.floor(fh))
    across = fh - base
    if across < 1e-6 or across > 1.0 - 1e-6:  # on a slice's edge: rounding may take either side
        return _node_maximum_any_heading(terminal, entry_arm, exit_arm, ix, iy, region)
    widest = (reach.shape[1] - 1) // 2
    speed, v_max = region.speed, (speeds - 1) * v_step
    best = -np.inf
    for j in range(-widest, widest + 1):
        gain, loss = reach[region.actions, j + widest, 0], reach[region.actions, j + widest, 1]
        if gain == -np.inf:
            continue
        h0 = (base + j) % headings
        h1 = (h0 + 1) % headings
        low, high = max(speed + loss, 0.0), min(speed + gain, v_max)
        if low == 0.0 and high == v_max:
            best = max(
                best,
                (1.0 - across) * speed_max[entry_arm, exit_arm, iy, ix, h0]
                + across * speed_max[entry_arm, exit_arm, iy, ix, h1],
            )
            continue
        first = int(math.ceil((low - speed) / v_step - 1e-9))
        last = int(math.floor((high - speed) / v_step + 1e-9))
        for step in range(first - 1, last + 2):  # the saturated ends, 0 and v_max, as well
            fs = min(max(speed + step * v_step, low), high) / v_step
            s0 = min(int(math.floor(fs)), speeds - 2)
            ts = fs - s0
            slow = (1.0 - across) * tables[entry_arm, exit_arm, iy, ix, h0, s0]
            slow += across * tables[entry_arm, exit_arm, iy, ix, h1, s0]
            fast = (1.0 - across) * tables[entry_arm, exit_arm, iy, ix, h0, s0 + 1]
            fast += across * tables[entry_arm, exit_arm, iy, ix, h1, s0 + 1]
            best = max(best, (1.0 - ts) * slow + ts * fast)
    return best


@njit(cache=True)
def _node_maximum_any_heading(terminal, entry_arm, exit_arm, ix, iy, region):
    """:func:`_node_maximum` for a heading on a slice's edge: the largest node value of the slices
    on both sides of every turned heading and of the speed slices around each turn's speed range."""
    tables, grid, reach = terminal.tables, terminal.grid, terminal.reach
    v_step, headings, speeds = grid[7], int(grid[5]), int(grid[6])
    base = int(math.floor((region.heading + math.pi) / (2.0 * math.pi) * headings))
    widest = (reach.shape[1] - 1) // 2
    v_max = (speeds - 1) * v_step
    best = -np.inf
    for j in range(-widest, widest + 1):
        gain, loss = reach[region.actions, j + widest, 0], reach[region.actions, j + widest, 1]
        if gain == -np.inf:
            continue
        low_s = min(int(math.floor(max(region.speed + loss, 0.0) / v_step)), speeds - 2)
        high_s = min(int(math.floor(min(region.speed + gain, v_max) / v_step)) + 1, speeds - 1)
        for offset in range(-1, 3):
            h = (base + j + offset) % headings
            for s in range(low_s, high_s + 1):
                best = max(best, tables[entry_arm, exit_arm, iy, ix, h, s])
    return best


@njit(cache=True)
def region_maximum(terminal, entry_arm, exit_arm, region):
    """An upper bound of the terminal value V (:func:`terminal_value`) of every leaf of route
    (entry_arm, exit_arm) in ``region`` (a :class:`LeafRegion`), ``terminal`` a
    :class:`CostToGo`: a leaf in a cell takes V as a convex combination of the cell's four nodes,
    so the bound is the largest, over the cells that meet the disc and the cone, of their nodes'
    :func:`_node_maximum` (each node once)."""
    grid = terminal.grid
    x0, y0, cell = grid[0], grid[1], grid[2]
    nx, ny = int(grid[3]), int(grid[4])
    x, y, radius = region.x, region.y, region.radius
    low_x = max(int(math.floor((x - radius - x0) / cell)), 0)
    low_y = max(int(math.floor((y - radius - y0) / cell)), 0)
    high_x = min(int(math.floor((x + radius - x0) / cell)), nx - 2)
    high_y = min(int(math.floor((y + radius - y0) / cell)), ny - 2)
    convex = region.cone < 0.5 * math.pi - 1e-6
    best = grid[8]  # the value beyond the grid, if the disc reaches out of it
    if high_x < low_x or high_y < low_y:
        return best
    node_values = np.full((high_y - low_y + 2, high_x - low_x + 2), np.nan)  # filled when needed
    for iy in range(low_y, high_y + 1):
        cell_y = y0 + iy * cell
        box_y0, box_y1 = max(cell_y, y - radius), min(cell_y + cell, y + radius)
        gap_y = max(box_y0 - y, 0.0, y - box_y1)
        for ix in range(low_x, high_x + 1):
            cell_x = x0 + ix * cell
            box_x0, box_x1 = max(cell_x, x - radius), min(cell_x + cell, x + radius)
            gap_x = max(box_x0 - x, 0.0, x - box_x1)
            if gap_x * gap_x + gap_y * gap_y > radius * radius * (1.0 + 1e-9) + 1e-12:
                continue  # no leaf in the disc lies in this cell
            if convex and not _box_meets_cone(box_x0, box_x1, box_y0, box_y1, region):
                continue
            for corner_y in range(2):
                for corner_x in range(2):
                    row, column = iy - low_y + corner_y, ix - low_x + corner_x
                    if np.isnan(node_values[row, column]):
                        node_values[row, column] = _node_maximum(
                            terminal, entry_arm, exit_arm, ix + corner_x, iy + corner_y, region
                        )
                    best = max(best, node_values[row, column])
    return best


#: Below a node this few actions from the leaves, the terminal term is bounded by enumerating
#: the leaves' parents (1, 6 or 36 of them: :func:`enumerated_maximum`); further up by the
#: region of :func:`region_maximum`.
ENUMERATED_ACTIONS = 4


@njit(cache=True)
def enumerated_maximum(terminal, controls, entry_arm, exit_arm, region, dt, v_max):
    """An upper bound of the terminal value V of the A^m leaves m = ``region.actions`` actions
    below a node: the leaves' parents (m − 1 actions below, A^(m−1) of them) are enumerated,
    depth first, their poses by eq. (1) (the arithmetic of the search's own nodes,
    :func:`roundabout_env.dynamics.step_pose`: each pose's next position once, where all its
    children are) from the node's next position (region.x, region.y), heading and speed; at
    each parent the table of :func:`last_action_maxima` interpolated at its next position,
    heading and speed bounds V of its A children. One action from the leaves, the A leaves are
    evaluated instead. controls float64 (A, 2) of (a, ω), dt [s], v_max [m/s]."""
    n_actions, parents = controls.shape[0], region.actions - 1
    last, grid = terminal.last_action, terminal.grid
    poses = np.empty((parents + 1, 4))  # per depth: the next position, heading and speed
    poses[0, 0], poses[0, 1], poses[0, 2], poses[0, 3] = region.x, region.y, region.heading, region.speed
    choice = np.zeros(parents + 1, dtype=np.int64)
    best = -np.inf
    depth = 1
    while depth >= 1 and parents > 0:
        action = choice[depth]
        if action >= n_actions:
            depth -= 1
            choice[depth] += 1
            continue
        heading = wrap_angle(poses[depth - 1, 2] + controls[action, 1] * dt)
        speed = min(max(poses[depth - 1, 3] + controls[action, 0] * dt, 0.0), v_max)
        x = poses[depth - 1, 0] + speed * math.cos(heading) * dt
        y = poses[depth - 1, 1] + speed * math.sin(heading) * dt
        if depth == parents:
            best = max(best, interpolated(last, grid, entry_arm, exit_arm, x, y, heading, speed))
            choice[depth] += 1
            continue
        poses[depth, 0], poses[depth, 1], poses[depth, 2], poses[depth, 3] = x, y, heading, speed
        depth += 1
        choice[depth] = 0
    if parents == 0:  # the node's children are the leaves, at its next position: each evaluated
        for action in range(n_actions):
            heading = wrap_angle(region.heading + controls[action, 1] * dt)
            speed = min(max(region.speed + controls[action, 0] * dt, 0.0), v_max)
            best = max(
                best, terminal_value(terminal, entry_arm, exit_arm, region.x, region.y, heading, speed)
            )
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
