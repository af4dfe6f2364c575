"""The ``roundabout`` command line. Each sub-command lives in its own module of
:mod:`agents.commands` and registers itself with ``register(subparsers)``.

Errors: a command raises ValueError, TypeError or FileNotFoundError for input it cannot use (an
option out of range, an unknown policy, stale results, a missing file) and ImportError for a
missing optional extra, each checked before it writes anything; :func:`main` prints these as one
line on stderr and exits with 2 (``--traceback`` shows the traceback instead). Any other
exception is a bug and keeps its traceback."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from agents import commands

#: What a command raises for input it cannot use (and for a missing optional extra).
USER_ERRORS = (ValueError, TypeError, FileNotFoundError, ImportError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="roundabout", description="roundabout-env: the two-car roundabout game of Tian et al. (CDC 2018)"
    )
    parser.add_argument(
        "--traceback",
        action="store_true",
        help="on an error in the input, show the traceback instead of one line",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        importlib.import_module(f"{commands.__name__}.{module_info.name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as error:
        if args.traceback:
            raise
        print(f"{args.command}: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
