"""Stage 3: auditory nerve fibres from the organ of Corti to the modiolus (sec. 2.3)."""

from .fibers import (
    DEFAULT_COMPARTMENTS,
    GREENWOOD_A_HZ,
    GREENWOOD_ALPHA,
    GREENWOOD_K,
    MIN_COMPARTMENTS,
    FiberBundle,
    FiberConfig,
    build_fibers,
    fiber_spline,
    greenwood_cf_hz,
    sample_fiber,
)
from .io import (
    FIBER_FORMATS,
    read_fibers,
    read_fibers_csv,
    read_fibers_vtp,
    write_fibers,
    write_fibers_csv,
    write_fibers_vtp,
)
from .render import render_fibers

__all__ = [
    "DEFAULT_COMPARTMENTS",
    "FIBER_FORMATS",
    "GREENWOOD_A_HZ",
    "GREENWOOD_ALPHA",
    "GREENWOOD_K",
    "MIN_COMPARTMENTS",
    "FiberBundle",
    "FiberConfig",
    "build_fibers",
    "fiber_spline",
    "greenwood_cf_hz",
    "read_fibers",
    "read_fibers_csv",
    "read_fibers_vtp",
    "render_fibers",
    "sample_fiber",
    "write_fibers",
    "write_fibers_csv",
    "write_fibers_vtp",
]
