"""SHA-256 checksums of the shipped models, in the manifest ``agents/models/SHA256SUMS``.

The manifest is in ``sha256sum`` format (``HASH  FILENAME`` per line, ``sha256sum -c SHA256SUMS``
checks it too). A model file that has a ``SHA256SUMS`` beside it must be listed there and match
before anything reads it: the shipped models (:mod:`agents.shipped_models`) always are, so a
damaged or replaced shipped file is refused before torch or stable-baselines3 sees it. Files
elsewhere (your own runs) are not affected.

After retraining a shipped model, regenerate the manifest with one command::

    roundabout checksums --update
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

from agents.shipped_models import MODELS_DIR, SHIPPED_MODELS

MANIFEST_NAME = "SHA256SUMS"
#: The shipped model files (the manifest lists exactly these).
SHIPPED_FILES = tuple(sorted(model.file for model in SHIPPED_MODELS.values()))


class ChecksumError(ValueError):
    """A model file whose SHA-256 is not the one its manifest records."""


def sha256_file(path: str | Path) -> str:
    """The hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_manifest(path: str | Path) -> dict[str, str]:
    """File name -> SHA-256 from a manifest; ChecksumError naming the line when it is malformed."""
    entries = {}
    for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
        parts = line.split()
        if len(parts) != 2 or len(parts[0]) != 64:
            raise ChecksumError(f"{path} line {number} is not 'SHA256  FILENAME': {line!r}")
        digest, name = parts
        entries[name.lstrip("*")] = digest.lower()
    return entries


def _folder(directory: str | Path | None) -> Path:
    return MODELS_DIR if directory is None else Path(directory)


def manifest_text(directory: str | Path | None = None) -> str:
    """The manifest of the shipped files in ``directory`` (default: :data:`MODELS_DIR`), as it should
    read now."""
    return "".join(f"{sha256_file(_folder(directory) / name)}  {name}\n" for name in sorted(SHIPPED_FILES))


def write_manifest(directory: str | Path | None = None) -> Path:
    """(Re)write ``directory/SHA256SUMS`` (default: :data:`MODELS_DIR`) from the files there; returns
    its path."""
    path = _folder(directory) / MANIFEST_NAME
    path.write_text(manifest_text(directory))
    _verify.cache_clear()
    return path


def mismatches(directory: str | Path | None = None) -> list[str]:
    """What is wrong between the manifest in ``directory`` (default: :data:`MODELS_DIR`) and its
    files (empty when they agree)."""
    directory = _folder(directory)
    try:
        recorded = read_manifest(directory / MANIFEST_NAME)
    except (OSError, ChecksumError) as error:
        return [str(error)]
    problems = []
    for name in SHIPPED_FILES:
        if name not in recorded:
            problems.append(f"{name} is not listed in {directory / MANIFEST_NAME}")
        elif not (directory / name).is_file():
            problems.append(f"{directory / name} is missing")
        elif sha256_file(directory / name) != recorded[name]:
            problems.append(f"{directory / name} does not match its SHA-256 in {MANIFEST_NAME}")
    return problems


def check_model_file(path: str | Path) -> None:
    """If a manifest sits beside ``path``, the file must be listed in it and match; otherwise
    (a model outside the package) nothing is checked. Raises :class:`ChecksumError`."""
    path = Path(path).resolve()
    stat = path.stat()
    _verify(str(path), stat.st_mtime_ns, stat.st_size)


@lru_cache(maxsize=16)
def _verify(path: str, mtime_ns: int, size: int) -> None:
    """:func:`check_model_file` for one version of a file (cached by modification time and size)."""
    manifest = Path(path).parent / MANIFEST_NAME
    if not manifest.is_file():
        return
    recorded = read_manifest(manifest).get(Path(path).name)
    if recorded is None:
        raise ChecksumError(
            f"{path} is not listed in {manifest}; files beside a manifest are checked against it"
        )
    actual = sha256_file(path)
    if actual != recorded:
        raise ChecksumError(
            f"{path} is damaged or was replaced: its SHA-256 is {actual}, {manifest} records {recorded}; "
            "reinstall "
            "roundabout-env (or, after retraining it yourself, run `roundabout checksums --update`)"
        )
