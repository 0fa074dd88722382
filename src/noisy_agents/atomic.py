"""Outputs written whole or not at all: each is made beside its target and renamed over it, so a
command stopped part-way (Ctrl-C, SIGTERM, a full disk, a crash) leaves the old output or the
new one, never half of either."""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

from noisy_agents.errors import UserError, stops_deferred


def _beside(path: Path, tag: str) -> Path:
    """A hidden sibling of ``path`` that keeps its suffix (matplotlib and ffmpeg choose the
    format by it) and holds this process's id, so two commands never share one."""
    return path.with_name(f".{path.stem}.{os.getpid()}.{tag}{path.suffix}")


@contextlib.contextmanager
def replaced_file(path: str | Path, durable: bool = False) -> Iterator[Path]:
    """A path to write ``path``'s new content to; when the block ends it is renamed over
    ``path``, and when the block raises it is removed. ``durable``: flushed to the disk
    before the rename, so a power cut cannot leave an empty file under the final name."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path} is a directory; name a file")
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = _beside(path, "partial")
    try:
        yield partial
        if durable:
            descriptor = os.open(partial, os.O_RDONLY)
            try:
                os.fsync(descriptor)
            finally:
                os.close(descriptor)
        os.replace(partial, path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise


def check_replaceable(path: str | Path, what: str, marker: str) -> None:
    """Refuse, before anything is written, a folder ``path`` that :func:`replaced_directory`
    would delete files of the user's from: one that holds files but no ``marker`` (the file
    every earlier output of this kind holds)."""
    path = Path(path)
    if path.resolve() in (Path.cwd(), *Path.cwd().parents):
        raise UserError(f"{what} replaces its folder whole: name a folder below {path}, not it")
    if path.is_dir() and any(path.iterdir()) and not (path / marker).is_file():
        raise UserError(
            f"{path} holds files but no {marker}, so it is no earlier {what}, and {what} "
            "replaces its folder whole: name a new or empty folder"
        )


@contextlib.contextmanager
def replaced_directory(path: str | Path, what: str, marker: str) -> Iterator[Path]:
    """An empty folder to build ``path``'s new content in; when the block ends it takes
    ``path``'s place, with none of the old folder's files left over, and when the block raises
    it is removed and ``path`` is as it was. ``path`` must pass :func:`check_replaceable`.

    POSIX renames no folder over another that holds files, so the swap is two renames; Ctrl-C
    and SIGTERM are held between them, and only a crash there leaves the old folder, whole, at
    the hidden name ``.<name>.<pid>.old`` beside it."""
    check_replaceable(path, what, marker)
    path = Path(path).resolve()  # "site/" and "./site" have a name to put a sibling beside
    staging = _beside(path, "partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    old = _beside(path, "old")
    with stops_deferred():
        if path.exists():
            os.rename(path, old)
        os.rename(staging, path)
    shutil.rmtree(old, ignore_errors=True)
