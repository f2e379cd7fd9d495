"""Helpers shared by the CLI commands: console, atomic output folders, JSON."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console

from .._files import staged_dir as _staged_dir
from .._files import staged_files  # noqa: F401  (re-exported for the commands)
from .._json import dumps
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


def write_json(path: Path, data: Any) -> None:
    path.write_text(dumps(data, indent=2) + "\n")


def staged_dir(target: Path):
    """:func:`cimodel._files.staged_dir` naming the ``--out`` option in its error."""
    return _staged_dir(target, name="--out")
