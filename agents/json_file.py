"""Reading a JSON file the user points a command at (a saved session, a run's train.json), with
an error that names the file when it is damaged."""

from __future__ import annotations

import json
from pathlib import Path

from agents.errors import UsageError


def read_json(path: str | Path):
    """The JSON value in ``path``; a :class:`agents.errors.UsageError` naming the file, the line
    and the column when it is not valid JSON (a run cut short while writing it, an edit)."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise UsageError(
            f"{path} is not valid JSON ({error.msg} at line {error.lineno} column {error.colno}); "
            "the file is damaged: restore or delete it"
        ) from None
    except UnicodeDecodeError:
        raise UsageError(f"{path} is not a UTF-8 JSON file (binary data?)") from None
