"""Stage 1b: the statistical shape model of the cochlea (Procrustes + PCA).

The default model ships with the package: 17 synthetic training cochleae (as the paper's 17
ears) drawn from the parametric generator with seed 2018. It is synthetic: no scans.
"""

from __future__ import annotations

from .build import DEFAULT_SAMPLES, DEFAULT_SEED, build_model_from_surfaces, build_synthetic_model
from .metrics import ModelMetrics, model_metrics
from .model import (
    ShapeLayout,
    ShapeModel,
    ShapeSample,
    WeightsClippedWarning,
    build_shape_model,
    default_model,
    default_model_path,
    load_shape_model,
    pca_model,
    shape_vector,
)
from .procrustes import fit_transform, generalised_procrustes

__all__ = [
    "DEFAULT_SAMPLES",
    "DEFAULT_SEED",
    "ModelMetrics",
    "ShapeLayout",
    "ShapeModel",
    "ShapeSample",
    "WeightsClippedWarning",
    "build_model_from_surfaces",
    "build_shape_model",
    "build_synthetic_model",
    "default_model",
    "default_model_path",
    "fit_transform",
    "generalised_procrustes",
    "load_shape_model",
    "model_metrics",
    "pca_model",
    "shape_vector",
]
