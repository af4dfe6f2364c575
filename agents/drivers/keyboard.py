"""A person at the keyboard as a policy: the arrow keys and space drive a car.

Like PettingZoo's ``manual_policy.py``, a human is just another policy object in the same loop
(``reset(agent, config, seed)``, ``act(observation, info) -> int``); unlike it, Escape does not
exit the process: it sets :attr:`KeyboardPolicy.quit_requested`, and the loop that drives the env
ends the episode, closes the env and saves what happened (``roundabout play`` does).

=============  ======================  ==============
key            action                  (a, ω)
=============  ======================  ==============
(none)         MAINTAIN                (0, 0)
arrow up       ACCELERATE              (2.5, 0)
arrow down     DECELERATE              (−2.5, 0)
space          HARD_BRAKE              (−5, 0)
arrow left     TURN_LEFT               (0, +π/4)
arrow right    TURN_RIGHT              (0, −π/4)
Escape         end the session         —
=============  ======================  ==============

One action is applied per step (Δt = 0.25 s). The keys that count for a step are those held at
the decision and those pressed at any time since the previous one (so a quick tap between two
decisions is not lost). If several count, the first in :data:`PRIORITY` wins: the hard brake,
then the turns, then decelerate, then accelerate.

Keys come from pygame's event queue (KEYDOWN / KEYUP and QUIT of the window that shows the game,
so a test can post key events under ``SDL_VIDEODRIVER=dummy``), or from an injected
``key_state()`` function returning the names of the keys held now ("up", "down", "left", "right",
"space", "escape").
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable

from agents.policy import check_observation
from roundabout_env import Action, RoundaboutConfig

#: key name -> action.
KEY_ACTIONS = {
    "up": Action.ACCELERATE,
    "down": Action.DECELERATE,
    "space": Action.HARD_BRAKE,
    "left": Action.TURN_LEFT,
    "right": Action.TURN_RIGHT,
}
#: Which key wins when several count for one step.
PRIORITY = ("space", "left", "right", "down", "up")
QUIT_KEY = "escape"
KEY_NAMES = (*KEY_ACTIONS, QUIT_KEY)
CONTROLS_HELP = (
    "arrows: up accelerate, down decelerate, left/right turn; space: hard brake; no key: maintain; Esc: end"
)


def _pygame_key_names(pygame) -> dict[int, str]:
    return {
        pygame.K_UP: "up",
        pygame.K_DOWN: "down",
        pygame.K_LEFT: "left",
        pygame.K_RIGHT: "right",
        pygame.K_SPACE: "space",
        pygame.K_ESCAPE: QUIT_KEY,
    }


def action_for_keys(keys: Iterable[str]) -> int:
    """The action for a set of key names (no driving key: MAINTAIN)."""
    keys = set(keys)
    for key in PRIORITY:
        if key in keys:
            return int(KEY_ACTIONS[key])
    return int(Action.MAINTAIN)


class KeyboardPolicy:
    """The keyboard driver (see the module's table).

    Args:
        key_state: optional function returning the names of the keys held now (see
            :data:`KEY_NAMES`); without it, keys are read from pygame's event queue, which needs
            pygame's display (the game's window) to be initialised.

    Attributes:
        quit_requested: Escape was pressed (or the window closed); the loop should end.
        keys_seen: per decision, the sorted key names that counted for it.
    """

    name = "keyboard"

    def __init__(self, key_state: Callable[[], Iterable[str]] | None = None):
        if key_state is not None and not callable(key_state):
            raise TypeError(f"key_state must be a function returning key names, got {key_state!r}")
        self._key_state = key_state
        self._pygame = None
        self._key_names: dict[int, str] = {}
        self._held: set[str] = set()
        self._pressed: set[str] = set()
        self.quit_requested = False
        self.keys_seen: list[list[str]] = []

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        self._held.clear()
        self._pressed.clear()
        self.quit_requested = False
        self.keys_seen = []
        self.poll()  # drain what was pressed before the episode started, and forget it
        self._pressed.clear()
        self.quit_requested = False

    def poll(self) -> None:
        """Read the keys pressed and released since the last call (call it between decisions to
        keep a window responsive; :meth:`act` calls it too)."""
        if self._key_state is not None:
            keys = {str(key).lower() for key in self._key_state()}
            unknown = keys - set(KEY_NAMES)
            if unknown:
                raise ValueError(
                    f"keyboard: key_state returned unknown key names {sorted(unknown)}; known: "
                    f"{list(KEY_NAMES)}"
                )
            if QUIT_KEY in keys:
                self.quit_requested = True
            self._held = keys - {QUIT_KEY}
            self._pressed |= self._held
            return
        pygame = self._import_pygame()
        if not pygame.display.get_init():
            return  # no window, so no keyboard events
        for event in pygame.event.get():  # all of them, so that the queue never fills up
            if event.type == pygame.QUIT:
                self.quit_requested = True
                continue
            if event.type not in (pygame.KEYDOWN, pygame.KEYUP):
                continue
            key = self._key_names.get(event.key)
            if key is None:
                continue
            if event.type == pygame.KEYDOWN:
                if key == QUIT_KEY:
                    self.quit_requested = True
                else:
                    self._held.add(key)
                    self._pressed.add(key)
            else:
                self._held.discard(key)

    def act(self, observation, info) -> int:
        check_observation(observation, self.name)
        self.poll()
        keys = self._held | self._pressed
        self._pressed = set()
        self.keys_seen.append(sorted(keys))
        return action_for_keys(keys)

    def _import_pygame(self):
        if self._pygame is None:
            os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
            import pygame

            self._pygame = pygame
            self._key_names = _pygame_key_names(pygame)
        return self._pygame
