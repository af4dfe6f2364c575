"""Command-line options generated from a settings dataclass, so that one place holds each
option's name, default and help: the field.

A field becomes the option ``--field-name`` when its metadata has a ``"help"``; the metadata may
also give ``"flag"`` (another option string), ``"type"`` (the function that parses the value;
default: the type of the default), ``"choices"`` and ``"metavar"``. A bool field is a flag that
turns it on (default False) or off (default True; name it with ``"flag"``, e.g.
``--no-progress-bar``). Fields without help are settings of the library only.

    @dataclass
    class Settings:
        epochs: int = option(30, "passes over the data")  # field(default=30, metadata={"help": ...})

    add_dataclass_arguments(parser, Settings)       # --epochs N (default: 30)
    settings = dataclass_from_args(Settings, args)   # Settings(epochs=args.epochs)
"""

from __future__ import annotations

import dataclasses


def option(default, help: str, **more):
    """A dataclass field that is a command-line option: its default, its help and the rest of its
    metadata (``flag``, ``type``, ``choices``, ``metavar``)."""
    return dataclasses.field(default=default, metadata={"help": help, **more})


def _default(field: dataclasses.Field):
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    raise TypeError(f"the option field {field.name!r} needs a default")


def add_dataclass_arguments(parser, cls, exclude=()) -> None:
    """Add an option to ``parser`` (an ``argparse`` parser) for every field of the dataclass
    ``cls`` with a help text, in the order of the fields, except those named in ``exclude``."""
    for field in dataclasses.fields(cls):
        meta = field.metadata
        if "help" not in meta or field.name in exclude:
            continue
        default = _default(field)
        options = {"dest": field.name, "help": meta["help"]}
        if isinstance(default, bool):
            options["action"] = "store_false" if default else "store_true"
        else:
            parse = meta.get("type", str if default is None else type(default))
            options.update(default=default, type=parse)
            options.update({key: meta[key] for key in ("choices", "metavar") if key in meta})
        parser.add_argument(meta.get("flag", "--" + field.name.replace("_", "-")), **options)


def dataclass_from_args(cls, args, **values):
    """An instance of ``cls`` from the parsed ``args`` (every attribute named as one of its
    fields) and ``values`` (the others, or overrides)."""
    names = {field.name for field in dataclasses.fields(cls)}
    parsed = {name: getattr(args, name) for name in names if hasattr(args, name)}
    return cls(**{**parsed, **values})
