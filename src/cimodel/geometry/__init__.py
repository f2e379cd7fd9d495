"""Pure geometry: surfaces, curves, frames and alignments. No I/O, no pipeline knowledge."""

from .surface import TriSurface

__all__ = ["TriSurface"]
