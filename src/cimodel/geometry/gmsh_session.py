"""The one way cimodel uses gmsh: a model of its own in gmsh's one state per process."""

from __future__ import annotations

import logging
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from ..errors import MeshingError

__all__ = ["gmsh_session"]

logger = logging.getLogger(__name__)

#: gmsh holds one global state per process: calls from threads are serialised (re-entrant,
#: so that a function in a session may call another that opens one).
_LOCK = threading.RLock()
#: How many sessions of this module are open (nested ones included).
_depth = 0


@contextmanager
def gmsh_session(model: str, *, threads: int = 1,
                 foreign: bool = True) -> Iterator[tuple[Any, Callable[[str, float | str], None]]]:
    """A gmsh model of its own; yields ``(gmsh, set_option)``.

    If gmsh is not running, it is initialised here (no configuration files, no command-line
    arguments, ``interruptible=False`` so that it works outside the main thread) and
    finalised on exit, which resets every option. If a caller runs gmsh already (a session
    around this one, or a user's own), its state is kept: the model added here is removed
    and the caller's current model re-selected on exit, and every option set through
    ``set_option`` gets its old value back. gmsh's warnings and errors go to this module's
    logger (debug level); gmsh itself prints nothing.

    Parameters
    ----------
    model : str
        Name of the model added for this session.
    threads : int
        ``General.NumThreads`` inside the session (1: the same input gives the same mesh).
    foreign : bool
        Whether to work inside a gmsh state that someone other than this module opened. The
        volume model's meshing says no: options it does not set itself would change its
        meshes, so it raises :class:`~cimodel.errors.MeshingError` instead (and leaves that
        state alone). Sessions nested in one of this module's are not foreign.
    """
    global _depth
    import gmsh

    with _LOCK:
        own = not gmsh.isInitialized()
        if not own and not foreign and _depth == 0:
            raise MeshingError(
                "gmsh is already initialised in this process by another caller; run the "
                "meshing in its own process (gmsh has one global state per process)"
            )
        if own:
            gmsh.initialize(argv=[], readConfigFiles=False, run=False, interruptible=False)
        saved: dict[str, float | str] = {}
        previous = None if own else gmsh.model.getCurrent()

        def _set(name: str, value: float | str) -> None:
            if isinstance(value, str):
                gmsh.option.setString(name, value)
            else:
                gmsh.option.setNumber(name, value)

        def set_option(name: str, value: float | str) -> None:
            if not own and name not in saved:
                saved[name] = (gmsh.option.getString(name) if isinstance(value, str)
                               else gmsh.option.getNumber(name))
            _set(name, value)

        _depth += 1
        try:
            set_option("General.Terminal", 0)
            set_option("General.NumThreads", int(threads))
            gmsh.logger.start()
            gmsh.model.add(model)
            yield gmsh, set_option
        finally:
            try:
                for msg in gmsh.logger.get():
                    if msg.startswith(("Warning", "Error")):
                        logger.debug("gmsh: %s", msg)
                gmsh.logger.stop()
                if not own:
                    gmsh.model.remove()
                    if previous and previous in gmsh.model.list():
                        gmsh.model.setCurrent(previous)
                    for name, value in saved.items():
                        _set(name, value)
            except Exception:  # noqa: BLE001 - never mask the error that ended the session
                logger.debug("gmsh: restoring the caller's session failed", exc_info=True)
            finally:
                _depth -= 1
                if own:
                    gmsh.finalize()
