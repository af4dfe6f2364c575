"""Errors in what the user gave, told apart from bugs.

``roundabout`` (:func:`agents.cli.main`) prints a :class:`UsageError` as one line and exits with 2;
any other exception is a bug in this package and keeps its traceback. So a check of the user's
input raises a UsageError: an option out of range, an unknown policy or parameter, a results file
of other settings, an input file that is missing or unreadable, an output path that cannot be
written, a missing optional extra.

The checks of the library (a config field, a reset option, a policy parameter) raise ValueError
and TypeError as any Python library does, and a command may hand them the user's input. A
command does so inside :func:`user_input`, which turns what they raise into a UsageError; the
same ValueError raised later, in the middle of the work, stays a bug. Every UsageError is a
ValueError, :class:`UsageTypeError` also a TypeError and :class:`MissingInputError` also a
FileNotFoundError, so code (and tests) that catch the built-in types still do.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


class UsageError(ValueError):
    """Input the user can fix; the command line prints it as one line (exit code 2)."""


class UsageTypeError(UsageError, TypeError):
    """A UsageError for a value of the wrong type."""


class MissingInputError(UsageError, FileNotFoundError):
    """A UsageError for an input file or folder that does not exist."""


class MissingExtraError(UsageError, ImportError):
    """A UsageError for an optional extra that is not installed (the message names the pip command)."""


def as_usage_error(error: Exception, context: str = "") -> UsageError:
    """``error`` (a ValueError, TypeError or FileNotFoundError of a check) as the matching
    UsageError, its message after ``context: `` when a context is given."""
    if isinstance(error, UsageError) and not context:
        return error
    message = f"{context}: {error}" if context else str(error)
    if isinstance(error, TypeError):
        return UsageTypeError(message)
    if isinstance(error, FileNotFoundError):
        return MissingInputError(message)
    return UsageError(message)


@contextmanager
def user_input(context: str = "") -> Iterator[None]:
    """Run checks of the user's input: a ValueError, TypeError or FileNotFoundError raised inside
    leaves as a UsageError (:func:`as_usage_error`, the original chained as its cause)."""
    try:
        yield
    except (ValueError, TypeError, FileNotFoundError) as error:
        if isinstance(error, UsageError) and not context:
            raise
        raise as_usage_error(error, context) from error
