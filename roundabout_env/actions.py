"""The paper's six actions γ1..γ6 as an IntEnum, in the order of ``RoundaboutConfig.actions``."""

from enum import IntEnum


class Action(IntEnum):
    """Action ids of ``Discrete(6)``; (a [m/s²], ω [rad/s]) in the default config."""

    MAINTAIN = 0  #: (0, 0)
    ACCELERATE = 1  #: (2.5, 0)
    DECELERATE = 2  #: (−2.5, 0)
    HARD_BRAKE = 3  #: (−5, 0)
    TURN_LEFT = 4  #: (0, +π/4)
    TURN_RIGHT = 5  #: (0, −π/4)
