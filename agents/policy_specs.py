"""Policy specs: a policy name with its parameters in one string, and what a policy takes.

A spec is a policy name known to :func:`agents.make_policy`, optionally followed by parameters as
``:key=value`` pairs: ``quantal:k=2:temperature=1``, ``noisy:epsilon=0.1``, ``switching:at=2.5``,
``gap-acceptance:critical_gap=3``. A value is read as an integer, a number, ``true``/``false``,
``none`` or else as text (``switching:when=close``). ``make_policy`` reads specs first thing, so a
spec is accepted wherever a policy name is: ``make_policy``, ``gymnasium.make(...,
opponent="quantal:k=2")``, ``gymnasium.make_vec``, and every ``--opponent``/``--policies`` of the
command line.

:func:`parameter_help` says what a policy takes, for the error of a parameter it does not know
or one it needs: each parameter, its default (or that it is required) and the first sentence of
its ``Args:`` entry in the factory's docstring, where the allowed values are written (so they are
written once, beside the check).
"""

from __future__ import annotations

import inspect
import json
import re
from collections.abc import Callable

_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def is_spec(text: str) -> bool:
    """Whether a policy name carries parameters (``NAME:key=value...``)."""
    return isinstance(text, str) and ":" in text


def _value(text: str):
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered == "none":
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        return text.strip("\"'")
    return value if isinstance(value, (int, float)) else text


def parse_spec(spec: str) -> tuple[str, dict]:
    """(name, parameters) of a spec ``NAME[:key=value...]``; a ValueError for a malformed one."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"a policy spec must be a non-empty string, got {spec!r}")
    name, *pairs = spec.strip().split(":")
    kwargs = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not _KEY.fullmatch(key) or not text:
            raise ValueError(
                f"policy spec {spec!r}: {pair!r} is not key=value; write NAME:key=value:key=value, "
                "e.g. quantal:k=2:temperature=1"
            )
        if key in kwargs:
            raise ValueError(f"policy spec {spec!r}: parameter {key!r} given twice")
        kwargs[key] = _value(text)
    return name, kwargs


def split_spec(name: str, kwargs: dict) -> tuple[str, dict]:
    """``make_policy(name, **kwargs)``'s arguments with a spec's parameters moved into ``kwargs``
    (a parameter both in the spec and in ``kwargs`` is a ValueError); a plain name as it is."""
    if not is_spec(name):
        return name, kwargs
    bare, params = parse_spec(name)
    twice = sorted(set(params) & set(kwargs))
    if twice:
        raise ValueError(f"policy spec {name!r} and the keyword arguments both give {twice}")
    return bare, {**params, **kwargs}


def _documented(factory: Callable) -> dict[str, str]:
    """Parameter -> the first sentence of its entry under ``Args:`` in the factory's docstring
    (``a, b: text`` documents both). A view of a driver (:class:`agents.policy.DriverPolicy` with a
    ``driver_class``) takes its driver's arguments, so the driver's docstring is read."""
    factory = getattr(factory, "driver_class", None) or factory
    doc = inspect.getdoc(factory) or ""
    if inspect.isclass(factory) and "Args:" not in doc:
        doc = inspect.getdoc(factory.__init__) or ""
    _, found, rest = doc.partition("Args:\n")
    entries: dict[str, str] = {}
    current: list[str] = []
    for line in rest.splitlines() if found else []:
        if not line.startswith("    "):
            break
        match = re.fullmatch(r"    ([A-Za-z_][\w, ]*):\s*(.*)", line)
        if match:
            current = [match.group(2)]
            for key in match.group(1).split(","):
                entries[key.strip()] = current
        elif current:
            current.append(line.strip())
    sentence_end = re.compile(r"(?<=\.)\s")
    return {key: sentence_end.split(" ".join(t), maxsplit=1)[0].rstrip(".") for key, t in entries.items()}


def parameter_help(factory: Callable, fixed: dict) -> str:
    """What a policy takes: ``k (required: ...), temperature (default 1.0: ...)`` for each
    parameter of ``factory`` not fixed by its name, or "no parameters"."""
    documented = _documented(factory)
    parts = []
    for parameter in inspect.signature(factory).parameters.values():
        if parameter.name in fixed or parameter.kind in (parameter.VAR_POSITIONAL, parameter.VAR_KEYWORD):
            continue
        default = "required" if parameter.default is parameter.empty else f"default {parameter.default!r}"
        text = documented.get(parameter.name)
        parts.append(f"{parameter.name} ({default}" + (f": {text})" if text else ")"))
    return ", ".join(parts) if parts else "no parameters"


def check_arguments(name: str, factory: Callable, fixed: dict, kwargs: dict) -> None:
    """A TypeError naming the unknown or missing parameters of ``make_policy(name, **kwargs)``
    and saying what the policy takes (:func:`parameter_help`); nothing when they fit."""
    signature = inspect.signature(factory)
    try:
        signature.bind(**fixed, **kwargs)
        return
    except TypeError as error:
        reason = str(error)
    parameters = signature.parameters
    open_ended = any(p.kind == p.VAR_KEYWORD for p in parameters.values())
    unknown = [] if open_ended else sorted(set(kwargs) - set(parameters))
    missing = [
        p.name
        for p in parameters.values()
        if p.default is p.empty
        and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        and p.name not in kwargs
        and p.name not in fixed
    ]
    if unknown:
        reason = f"does not take {unknown}"
    elif missing:
        reason = f"needs {missing}"
    raise TypeError(f"policy {name!r} {reason}; it takes {parameter_help(factory, fixed)}")
