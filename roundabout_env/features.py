"""The paper's features Φ = (φ1..φ6) and the stage reward R = wᵀΦ, written once.

==  ==========  =====================================================================  ======
φ   name        value                                                                   weight
==  ==========  =====================================================================  ======
φ1  collision   −1 if the two cars' c-zones (5 m × 2 m) overlap, else 0                  1000
φ2  off_road    −1 if the car's c-zone overlaps off-road area (outside the roadway,       500
                beyond an arm's end, or the central island), else 0
φ3  distance    −(|x_r − x| + |y_r − y| + rest): minus the L1 distance to the current        5
                reference point of the car's route, plus the L1 length of the route
                beyond it [m]
φ4  safety      −1 if the two cars' s-zones (8 m × 2.4 m) overlap, else 0                 100
φ5  marking     −1 if the c-zone crosses a marking between opposite directions,             50
                overlaps an exit lane that is not the objective one, or the car drives
                the wrong way (clockwise on the ring, out along an entry lane, in along
                an exit lane), else 0
φ6  speed       v [m/s]                                                                     1
==  ==========  =====================================================================  ======

Choices where the paper is silent (docs/design.md section 2):

* φ3 follows a route of reference points (:mod:`roundabout_env.routes`) instead of one far point,
  so a car bound for a later exit is not pulled against the circulation. The route's remaining
  length is added so that φ3 does not jump when a reference point is passed: φ3 is minus the L1
  distance still to go along the route (the journal follow-up's "reference position to go"). The
  constant changes no decision within one reference point.
* Driving clockwise on the ring counts for φ5 like a crossed marking; so does driving against the
  direction of an arm lane. "Wrong way" means the heading is more than ``wrong_way_angle_deg``
  (120° by default) away from the direction of travel at the car's centre.
* A car whose episode has ended (objective reached, off road, collided) is no longer on the road:
  it contributes nothing to the other car's φ1 and φ4.

* With more than two cars (``RoundaboutConfig.n_cars``), φ1 is −1 when the car's c-zone overlaps
  the c-zone of *any* other car on the road, φ4 likewise for the s-zones: the paper's indicators
  over every pair (:func:`roundabout_env.core.transition`).

The features split into the ones that depend on the car alone (φ2, φ3, φ5, φ6:
:func:`own_features`) and the ones that depend on the pair (φ1, φ4: :func:`pair_features`), so a
tree search can evaluate the first once per node of its own tree. Φ is indexed by name with
:class:`Feature` (``phi[Feature.COLLISION]`` is φ1).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numba import njit

from .geometry import box_direction_violation, box_off_road, boxes_overlap
from .routes import distance_to_go


class Feature(IntEnum):
    """The index of each feature in Φ (6,): φ1 is ``Φ[Feature.COLLISION]``, ..., φ6 ``Φ[Feature.SPEED]``."""

    COLLISION = 0  #: φ1, −1 or 0
    OFF_ROAD = 1  #: φ2, −1 or 0
    DISTANCE = 2  #: φ3 [m], ≤ 0
    SAFETY = 3  #: φ4, −1 or 0
    MARKING = 4  #: φ5, −1 or 0
    SPEED = 5  #: φ6 [m/s]


FEATURE_NAMES = tuple(feature.name.lower() for feature in Feature)
N_FEATURES = len(Feature)


@njit(cache=True)
def own_features(x, y, heading, speed, route, route_index, exit_arm, table, zones):
    """(φ2, φ3, φ5, φ6) of one car at pose (x [m], y [m], heading [rad], speed [m/s]).

    route (K, 6) and route_index as in :mod:`roundabout_env.routes` (the index already advanced
    to this pose); exit_arm 0..3; table the road table of :class:`RoadGeometry`; zones (4,) the
    c-zone and s-zone half sizes (c_half_len, c_half_wid, s_half_len, s_half_wid) [m]."""
    off_road = -1.0 if box_off_road(x, y, heading, zones[0], zones[1], table) else 0.0
    marking = -1.0 if box_direction_violation(x, y, heading, zones[0], zones[1], exit_arm, table) else 0.0
    return off_road, -distance_to_go(x, y, route, route_index), marking, speed


@njit(cache=True)
def pair_features(x, y, heading, other_x, other_y, other_heading, zones):
    """(φ1, φ4) of a car at (x, y, heading) against another car at (other_x, other_y, other_heading)."""
    c, s = np.cos(heading), np.sin(heading)
    oc, os_ = np.cos(other_heading), np.sin(other_heading)
    collision = boxes_overlap(x, y, c, s, zones[0], zones[1], other_x, other_y, oc, os_, zones[0], zones[1])
    safety = boxes_overlap(x, y, c, s, zones[2], zones[3], other_x, other_y, oc, os_, zones[2], zones[3])
    return (-1.0 if collision else 0.0), (-1.0 if safety else 0.0)


@njit(cache=True)
def car_features(pose, route, route_index, exit_arm, other_pose, other_present, table, zones):
    """Φ (6,) of one car at pose (4,) = (x, y, θ, v) against the other car's pose (4,); the pair
    features are 0 when ``other_present`` is False."""
    phi = np.zeros(N_FEATURES)
    phi[Feature.OFF_ROAD], phi[Feature.DISTANCE], phi[Feature.MARKING], phi[Feature.SPEED] = own_features(
        pose[0], pose[1], pose[2], pose[3], route, route_index, exit_arm, table, zones
    )
    if other_present:
        phi[Feature.COLLISION], phi[Feature.SAFETY] = pair_features(
            pose[0], pose[1], pose[2], other_pose[0], other_pose[1], other_pose[2], zones
        )
    return phi


@njit(cache=True)
def own_reward(off_road, distance, marking, speed, weights):
    """The part of R = wᵀΦ from the car's own features: w2·φ2 + w3·φ3 + w5·φ5 + w6·φ6."""
    return (
        weights[Feature.OFF_ROAD] * off_road
        + weights[Feature.DISTANCE] * distance
        + weights[Feature.MARKING] * marking
        + weights[Feature.SPEED] * speed
    )


@njit(cache=True)
def pair_reward(collision, safety, weights):
    """The part of R = wᵀΦ from the pair features: w1·φ1 + w4·φ4."""
    return weights[Feature.COLLISION] * collision + weights[Feature.SAFETY] * safety


@njit(cache=True)
def stage_reward(phi, weights):
    """R = wᵀΦ for one feature vector Φ (6,), summed as own_reward + pair_reward, the order the
    tree search uses, so that the environment's reward and the planner's agree to the last bit."""
    own = own_reward(
        phi[Feature.OFF_ROAD], phi[Feature.DISTANCE], phi[Feature.MARKING], phi[Feature.SPEED], weights
    )
    return own + pair_reward(phi[Feature.COLLISION], phi[Feature.SAFETY], weights)
