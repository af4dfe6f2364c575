"""The gap-acceptance driver: the rule-based, non-game driver of traffic simulators.

It follows its route's reference path (:func:`roundabout_env.routes.reference_path`: entry lane,
turn arc, counter-clockwise round the ring, turn arc, exit lane) at a comfortable speed, and at the
entry it yields: it stops before the ring while a circulating car would reach the **conflict
point** (where its own path joins the ring's centre circle) within the **critical gap**, and
otherwise goes. 4 s is the usual critical gap of a single-lane roundabout entry in traffic
engineering (the HCM 2010 roundabout model: critical headway 4.1–4.6 s, follow-up 2.6–3.1 s).
No tree search: a few closed-form tests per decision. Every other car on the road counts: the
gap is refused if any circulating car refuses it, and the driver brakes for the soonest contact
with any of them (with two cars, the one other car).

Each decision, in order:

1. **Where am I.** The nearest point of the path (resampled every 0.25 m) within a window ahead of
   the last one gives the car's station s along its path.
2. **Brake for a car ahead.** Both cars are rolled forward at their current speed for 1.5 s (the
   driver along its path, the other car straight on); if the driver's s-zone (8 m × 2.4 m) would
   overlap the other car's c-zone while the other car is ahead of it, it brakes (the hard brake
   when that is 0.5 s away or less). A car at rest is rolled forward at the speed one step of
   acceleration gives, and stays at rest if that would overlap (a queued car waits behind the
   one ahead instead of creeping into it).
3. **Yield.** Before it has passed its stop point (where its centre is 0.5 m plus half a car
   length outside the ring's outer circle), the gap is refused while the other car is circulating
   (its centre inside the ring's outer circle), will pass the conflict point before it leaves the
   ring (its exit arm, as a turn signal tells), and reaches that point in less than
   ``critical_gap`` (from its current speed, allowing it 1.25 m/s² of acceleration up to v_max,
   so a slow car is not taken to stay slow), or is within a car length and a metre of the point
   (before or past it), or is moving and within 12 m of it (the entering car's body reaches the
   ring before its centre reaches the conflict point). A refused gap caps the speed at what
   stops the car at the stop point, braking at 2 m/s².
4. **Steer.** It aims at the path point ``max(3 m, 1.2 s · v)`` ahead (pure pursuit) and turns
   when the heading error exceeds half a turn step (ω·Δt/2); a turn takes the step (an action is
   a turn or a speed change, not both).
5. **Speed.** Otherwise it accelerates, holds or decelerates towards its target speed (``speed``,
   or the yield cap).

Deterministic (no randomness): the seed is not used.
"""

from __future__ import annotations

import math

import numpy as np

from agents.drivers.params import check_number
from agents.policy import DriverPolicy, check_bind
from roundabout_env import RoundaboutConfig
from roundabout_env.geometry import boxes_overlap
from roundabout_env.model import shared_model
from roundabout_env.routes import merge_angle, reference_path
from roundabout_env.vector_env import VectorTraffic

#: Spacing of the resampled path [m].
PATH_SPACING = 0.25
#: How far the driver looks ahead for a car to brake for [steps].
BRAKE_LOOKAHEAD_STEPS = 6
#: Braking for a stop at the stop point [m/s²].
STOP_DECELERATION = 2.0
#: Margin between the car's front and the ring's outer circle at the stop point [m].
STOP_MARGIN = 0.5
#: Length of the straight added beyond the objective [m].
EXTENSION = 15.0
#: The acceleration a circulating car is assumed to be capable of when its time to the conflict
#: point is estimated [m/s²] (a stopped car is not taken to stay stopped).
ASSUMED_ACCELERATION = 1.25
#: How far upstream of the conflict point a moving circulating car always blocks the entry [m]
#: (the entering car's body reaches the ring before its centre reaches the conflict point).
BLOCKING_UPSTREAM = 12.0
#: How far past its stop point [path points of PATH_SPACING] a car still yields (it may creep over).
STOP_GRACE = 2
#: Speed band around the target inside which the driver holds its speed [m/s].
SPEED_BAND = 0.3

_TWO_PI = 2.0 * math.pi


def _wrap(angle: float) -> float:
    return (angle + math.pi) % _TWO_PI - math.pi


def _action_indices(controls: np.ndarray) -> dict[str, int]:
    """The indices of the moves the driver uses among the config's actions (a ValueError if one
    is missing): maintain (0, 0), accelerate and decelerate (the gentlest a > 0, a < 0 with ω = 0),
    the hard brake (the strongest a < 0), turn left and right (the largest ω > 0, ω < 0 with a = 0)."""
    straight = [(float(a), i) for i, (a, w) in enumerate(controls) if w == 0.0]
    turning = [(float(w), i) for i, (a, w) in enumerate(controls) if a == 0.0 and w != 0.0]
    found = {
        "maintain": next((i for a, i in straight if a == 0.0), None),
        "accelerate": min(((a, i) for a, i in straight if a > 0), default=(None, None))[1],
        "decelerate": max(((a, i) for a, i in straight if a < 0), default=(None, None))[1],
        "hard_brake": min(((a, i) for a, i in straight if a < 0), default=(None, None))[1],
        "left": max(((w, i) for w, i in turning if w > 0), default=(None, None))[1],
        "right": min(((w, i) for w, i in turning if w < 0), default=(None, None))[1],
    }
    missing = [name for name, index in found.items() if index is None]
    if missing:
        raise ValueError(f"gap-acceptance policy: the config's actions lack the moves {missing}")
    return found


class GapAcceptanceDriver:
    """Gap-acceptance drivers (see the module docstring) of any car among N in B copies
    (:class:`agents.policy.Driver`): one :class:`GapAcceptanceCar` per (copy, car), made at each
    reset (and at :meth:`reset_car`, a new car in a row of continuous traffic).

    Args:
        critical_gap: the smallest time gap [s] (> 0) to a circulating car it enters in front of
            (default 4 s).
        speed: the comfortable speed [m/s] (> 0, at most the config's v_max) it drives at.

    ``yielding`` (a view attribute) flags, per decision of a car, whether it refused the gap.
    """

    view_attributes = ("yielding",)

    def __init__(self, critical_gap: float = 4.0, speed: float = 4.0):
        self.critical_gap = check_number(
            "gap-acceptance",
            "critical_gap",
            critical_gap,
            0.0,
            low_open=True,
            allowed="a time in seconds > 0",
        )
        self.speed = check_number(
            "gap-acceptance", "speed", speed, 0.0, low_open=True, allowed="a speed in m/s > 0"
        )
        self.name = "gap-acceptance"
        self.params = {"critical_gap": self.critical_gap, "speed": self.speed}
        self._config: RoundaboutConfig | None = None

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        num_envs = check_bind(config, num_envs, self.name)
        if self.speed > config.v_max:
            raise ValueError(
                f"gap-acceptance policy: speed must be at most the config's v_max = {config.v_max:g} m/s, "
                f"got speed={self.speed!r}"
            )
        self._actions = _action_indices(shared_model(config).controls)
        self._config = config
        self._cars = [[None] * config.n_cars for _ in range(num_envs)]

    def reset(self, copy: int, seeds: tuple) -> None:
        if self._config is None:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")
        self._cars[copy] = [
            GapAcceptanceCar(self.critical_gap, self.speed, self._config, car, self._actions)
            for car in range(len(seeds))
        ]

    def reset_car(self, copy: int, car: int, seed) -> None:
        """A new car in row ``car`` of copy ``copy`` (continuous traffic): its own driver."""
        if self._config is None:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")
        self._cars[copy][car] = GapAcceptanceCar(
            self.critical_gap, self.speed, self._config, car, self._actions
        )

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        for b, car in zip(*np.nonzero(mask)):
            out[b, car] = self._cars[b][car].decide(traffic, b)

    def view_attribute(self, name: str, copy: int, car: int):
        """``yielding``: car's flags in copy, one per decision."""
        driver = self._cars[copy][car] if self._config is not None else None
        return driver.yielding if driver is not None else []


class GapAcceptancePolicy(DriverPolicy):
    """The gap-acceptance driver of one car (the scalar view of :class:`GapAcceptanceDriver`;
    ``critical_gap``, ``speed`` as there; ``yielding`` its flags)."""

    driver_class = GapAcceptanceDriver


class GapAcceptanceCar:
    """One car's gap-acceptance driver in one encounter: its path, its station on it, its
    decisions from the traffic arrays (:meth:`decide`)."""

    def __init__(self, critical_gap: float, speed: float, config: RoundaboutConfig, car: int, actions: dict):
        self.critical_gap, self.speed = critical_gap, speed
        self._config = config
        self._car = car
        self._model = shared_model(config)
        self._actions = actions
        self._turn_step = float(np.max(np.abs(self._model.controls[:, 1]))) * config.dt
        self._start_speed = float(self._model.controls[actions["accelerate"], 0]) * config.dt
        zones = self._model.zones  # the s-zone's and the c-zone's half-diagonals, and a metre
        self._reach = math.hypot(zones[2], zones[3]) + math.hypot(zones[0], zones[1]) + 1.0
        self._route_key: tuple[int, int] | None = None
        self._station = None
        self.yielding: list[bool] = []

    # -- the path ------------------------------------------------------------------------------

    def _set_route(self, entry_arm: int, exit_arm: int, x: float, y: float) -> None:
        cfg = self._config
        dense = reference_path(cfg, entry_arm, exit_arm)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
        stations = np.arange(0.0, arc[-1], PATH_SPACING)
        path = np.column_stack([np.interp(stations, arc, dense[:, 0]), np.interp(stations, arc, dense[:, 1])])
        # straight on beyond the objective, so that the pursuit point never closes in at the end
        direction = (dense[-1] - dense[-20]) / np.linalg.norm(dense[-1] - dense[-20])
        beyond = dense[-1] + np.outer(
            np.arange(1, int(EXTENSION / PATH_SPACING) + 1) * PATH_SPACING, direction
        )
        self._path = np.vstack([path, beyond])
        self._path_x, self._path_y = self._path[:, 0].tolist(), self._path[:, 1].tolist()
        radius = np.hypot(self._path[:, 0], self._path[:, 1])
        stop_radius = cfg.outer_radius + cfg.czone_length / 2.0 + STOP_MARGIN
        self._stop_index = int(np.argmax(radius < stop_radius))
        self._conflict_angle = entry_arm * math.pi / 2.0 + merge_angle(cfg)
        self._route_key = (entry_arm, exit_arm)
        self._station = int(np.argmin((self._path[:, 0] - x) ** 2 + (self._path[:, 1] - y) ** 2))

    def _locate(self, x: float, y: float) -> int:
        """The index of the nearest path point in a window from the last one (the car moves on)."""
        low = max(self._station - 8, 0)
        window = self._path[low : self._station + 60]
        self._station = low + int(np.argmin((window[:, 0] - x) ** 2 + (window[:, 1] - y) ** 2))
        return self._station

    # -- the decision --------------------------------------------------------------------------

    def decide(self, traffic: VectorTraffic, b: int) -> int:
        """The action of this car in copy b of ``traffic``."""
        moves = self._actions
        state = traffic.poses[b]
        x, y, heading, v = (float(value) for value in state[self._car])
        key = (int(traffic.entry_arm[b, self._car]), int(traffic.exit_arm[b, self._car]))
        if key != self._route_key:
            self._set_route(*key, x, y)
        station = self._locate(x, y)
        others = [j for j in np.flatnonzero(traffic.active[b]).tolist() if j != self._car]

        # 3. the yield at the entry (judged first, so that ``yielding`` records it every step)
        target = self.speed
        refused = False
        if others and station < self._stop_index + STOP_GRACE:
            exits = traffic.exit_arm[b]
            refused = any(
                self._gap_refused(float(state[j, 0]), float(state[j, 1]), float(state[j, 3]), int(exits[j]))
                for j in others
            )
            if refused:
                to_stop = (self._stop_index - station) * PATH_SPACING
                if to_stop - v * self._config.dt < STOP_MARGIN:
                    target = 0.0
                else:
                    target = min(target, math.sqrt(2.0 * STOP_DECELERATION * (to_stop - STOP_MARGIN)))
        self.yielding.append(refused)

        # 2. a car ahead to brake for (the soonest contact with any other car); a car at rest
        # looks ahead at the speed one step of acceleration gives, and stays at rest if that
        # would run into a car (without this a queued car crept into the one ahead of it)
        if others:
            probe = v if v > 0.0 else self._start_speed
            # a car further than both can drive in the look-ahead plus the zones' reach cannot touch
            reach = (probe + self._config.v_max) * self._config.dt * BRAKE_LOOKAHEAD_STEPS + self._reach
            contacts = [
                self._steps_to_contact(x, y, heading, probe, station, *(float(value) for value in state[j]))
                for j in others
                if math.hypot(float(state[j, 0]) - x, float(state[j, 1]) - y) <= reach
            ]
            steps = min((step for step in contacts if step is not None), default=None)
            if steps is not None:
                return moves["hard_brake"] if steps <= 2 or v == 0.0 else moves["decelerate"]

        # 4. steer by pure pursuit
        ahead = min(station + int(max(3.0, 1.2 * v) / PATH_SPACING), len(self._path_x) - 1)
        error = _wrap(math.atan2(self._path_y[ahead] - y, self._path_x[ahead] - x) - heading)
        if v > 0.0 and abs(error) > self._turn_step / 2.0 and target > 0.0:
            return moves["left"] if error > 0 else moves["right"]

        # 5. speed
        if v < target - SPEED_BAND:
            return moves["accelerate"]
        if v > target + SPEED_BAND:
            return moves["hard_brake"] if v - target > 2.0 else moves["decelerate"]
        return moves["maintain"]

    def _gap_refused(self, ox: float, oy: float, ov: float, exit_other: int) -> bool:
        """Whether the other car, circulating, is or will be at the conflict point within the critical gap."""
        cfg = self._config
        if math.hypot(ox, oy) > cfg.outer_radius:
            return False  # not circulating (still in its arm, or gone out along its exit)
        ring = cfg.island_radius + cfg.ring_width / 2.0
        angle = math.atan2(oy, ox)
        to_conflict = (self._conflict_angle - angle) % _TWO_PI * ring  # counter-clockwise arc [m]
        past_conflict = (angle - self._conflict_angle) % _TWO_PI * ring
        clearance = cfg.czone_length + 1.0
        if to_conflict < clearance or past_conflict < clearance:
            return True  # at the conflict point
        to_exit = (exit_other * math.pi / 2.0 - merge_angle(cfg) - angle) % _TWO_PI * ring
        if to_exit < to_conflict:
            return False  # it leaves the ring before it reaches the conflict point
        if ov > 0.5 and to_conflict < BLOCKING_UPSTREAM:
            return True
        return self._time_to(to_conflict, ov) < self.critical_gap

    def _time_to(self, distance: float, speed: float) -> float:
        """Time [s] a car at ``speed`` needs for ``distance`` when it accelerates at
        ASSUMED_ACCELERATION up to v_max."""
        a, v_max = ASSUMED_ACCELERATION, self._config.v_max
        to_top = max(v_max - speed, 0.0) / a
        reach = speed * to_top + 0.5 * a * to_top**2
        if distance >= reach:
            return to_top + (distance - reach) / v_max
        return (-speed + math.sqrt(speed * speed + 2.0 * a * distance)) / a

    def _steps_to_contact(self, x, y, heading, v, station, ox, oy, oheading, ov) -> int | None:
        """The first of the next steps at which this car's s-zone (driven along its path at speed
        v) overlaps the other car's c-zone (driven straight on at its speed) with the other car
        ahead, or None."""
        cfg, zones = self._config, self._model.zones
        dt, last = cfg.dt, len(self._path_x) - 1
        ocos, osin = math.cos(oheading), math.sin(oheading)
        if (ox - x) * math.cos(heading) + (oy - y) * math.sin(heading) < -1.0:
            return None  # the other car is behind: braking would not help
        for step in range(1, BRAKE_LOOKAHEAD_STEPS + 1):
            if step == 1:
                px, py, pc, ps = x + v * dt * math.cos(heading), y + v * dt * math.sin(heading), 0.0, 0.0
                pc, ps = math.cos(heading), math.sin(heading)
            else:
                index = min(station + int(round(v * dt * step / PATH_SPACING)), last)
                nxt = min(index + 1, last)
                px, py = self._path_x[index], self._path_y[index]
                dx, dy = self._path_x[nxt] - px, self._path_y[nxt] - py
                norm = math.hypot(dx, dy) or 1.0
                pc, ps = dx / norm, dy / norm
            qx, qy = ox + ov * dt * step * ocos, oy + ov * dt * step * osin
            if boxes_overlap(px, py, pc, ps, zones[2], zones[3], qx, qy, ocos, osin, zones[0], zones[1]):
                return step
        return None
