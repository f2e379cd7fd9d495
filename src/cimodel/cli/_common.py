"""Helpers shared by the CLI commands: console, atomic output folders, JSON."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from rich.console import Console

from ..errors import ConfigError

console = Console(stderr=False, highlight=False)
err_console = Console(stderr=True, highlight=False, soft_wrap=True)


def parse_weights(text: str) -> list[float]:
    """Parse ``"w1,w2,…"`` into floats, naming the option in the error."""
    try:
        return [float(t) for t in text.split(",") if t.strip() != ""]
    except ValueError as exc:
        raise ConfigError(
            f"--weights: expected comma-separated numbers such as 1.5,-0.5,0, got {text!r}"
        ) from exc


def to_jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "items"):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    return value


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(to_jsonable(data), indent=2) + "\n")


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
def staged_dir(target: Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; on success its files replace those in
    ``target`` (created if needed); on failure nothing in ``target`` changes."""
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise ConfigError(f"--out: expected a folder, got the file {str(target)!r}")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}-tmp-", dir=target.parent))
    try:
        yield tmpdir
        target.mkdir(exist_ok=True)
        for item in tmpdir.iterdir():
            dest = target / item.name
            if dest.is_dir() and not item.is_dir():
                shutil.rmtree(dest)
            os.replace(item, dest)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
