"""Writing outputs atomically: everything goes to a temporary sibling, then is moved into place."""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from .errors import ConfigError

__all__ = ["staged_files", "staged_dir"]


@contextmanager
def staged_files(*targets: Path) -> Iterator[list[Path]]:
    """Yield temporary paths for ``targets`` (in a temp folder beside the first); on success
    move each onto its target, on failure remove them all (no half-written output)."""
    parent = targets[0].parent
    parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=".cimodel-tmp-", dir=parent))
    try:
        staged = [tmpdir / t.name for t in targets]
        yield staged
        for s, t in zip(staged, targets):
            if s.exists():
                os.replace(s, t)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


@contextmanager
def staged_dir(target: str | os.PathLike, *, name: str = "out") -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; on success its entries replace those of
    ``target`` (created if needed); on failure nothing in ``target`` changes.

    ``name`` is the parameter named in the error when ``target`` is a file.
    """
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise ConfigError(f"{name}: expected a folder, got the file {str(target)!r}")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}-tmp-", dir=target.parent))
    try:
        yield tmpdir
        target.mkdir(exist_ok=True)
        for item in tmpdir.iterdir():
            dest = target / item.name
            if dest.is_dir():
                shutil.rmtree(dest)
            os.replace(item, dest)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
