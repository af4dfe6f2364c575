"""The help formatter of the ``roundabout`` command line's sub-commands (:mod:`agents.commands`),
in a module of its own below them, so that no command imports :mod:`agents.cli`, which imports
the commands."""

from __future__ import annotations

import argparse
import textwrap


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows "(default: X)" after an option's help, except where there is nothing to show (no
    default, a flag: ``--paper-reward`` or ``--no-progress-bar`` says what it does when given) or
    the help already says it; lines are not broken at hyphens, so that a name such as
    ``gap-acceptance`` stays whole."""

    def _get_help_string(self, action):
        if action.default is None or action.nargs == 0 or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)

    def _split_lines(self, text, width):
        return textwrap.wrap(self._whitespace_matcher.sub(" ", text).strip(), width, break_on_hyphens=False)
