"""The statistical shape model (SSM): Procrustes + PCA on corresponded cochleae.

As in section 2.1 of Mangado et al. (after Cootes et al. 1995): every training shape is a
vector of corresponded points; the model is the mean shape plus the principal modes of
variation, and an instance is ``x = mean + Σ_i w_i · σ_i · φ_i`` with the weights ``w_i`` in
units of the mode's standard deviation ``σ_i``.

The shape vector stacks the lumen surface, the scala tympani surface and the landmark
curves, so every instance carries its landmarks.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field, replace
from importlib.resources import files
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np

from .._files import atomic_file
from .._validation import check_seed
from .._version import __version__
from ..anatomy.generator import LANDMARK_NAMES, MIN_BONE_MM, Cochlea
from ..anatomy.labyrinth import (
    InnerEar,
    LabyrinthResolution,
    assemble_inner_ear,
    check_labyrinth,
    draw_labyrinth,
    labyrinth_rng,
)
from ..errors import ConfigError, ShapeModelError
from ..geometry.intersections import find_intersections
from ..geometry.rays import wall_thickness, wall_thickness_sides
from ..geometry.surface import TriSurface
from .labyrinth import LabyrinthBlock
from .pca import WeightsClippedWarning, check_mode_weights, principal_modes, truncated_normal
from .procrustes import Alignment, apply_transform, fit_transform, generalised_procrustes

__all__ = [
    "ShapeLayout",
    "ShapeModel",
    "ShapeSample",
    "WeightsClippedWarning",
    "align_shapes",
    "shape_vector",
    "build_shape_model",
    "pca_model",
    "load_shape_model",
    "FORMAT_VERSION",
]

logger = logging.getLogger(__name__)

#: 2: an optional labyrinth block (arrays ``labyrinth__*``, header ``labyrinth``); version 1
#: files (the cochlea alone) are read as before.
FORMAT_VERSION = 2

#: A lumen's wall folds onto itself where a vertex has both a body of fluid and a body of
#: bone thinner than this (mm) beside it: an S-shaped pleat of the wall, sheets 0.4 and 2 µm
#: apart in 1 of 1000 draws of batch seed 2018. Not anatomy (as a self-intersection is not),
#: and no remeshing can open it: the draw is rejected. A septum or a duct alone this thin is
#: opened by the volume model (:func:`~cimodel.volume.remesh.open_gaps`).
FOLD_MM = 0.01


@dataclass(frozen=True)
class ShapeLayout:
    """How a shape vector is cut into the surfaces and landmark curves of a cochlea.

    Attributes
    ----------
    blocks : tuple of (name, count)
        Consecutive blocks of points: ``"lumen"``, ``"scala_tympani"``, then each landmark.
    lumen_faces, st_faces : (m, 3) int
    lumen_regions, st_regions : Mapping[str, (k,) int]
    st_grid : (int, int)
    """

    blocks: tuple[tuple[str, int], ...]
    lumen_faces: np.ndarray
    st_faces: np.ndarray
    lumen_regions: Mapping[str, np.ndarray]
    st_regions: Mapping[str, np.ndarray]
    st_grid: tuple[int, int]

    @property
    def n_points(self) -> int:
        return sum(n for _, n in self.blocks)

    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, n in self.blocks:
            out[name] = slice(start, start + n)
            start += n
        return out

    @classmethod
    def of(cls, cochlea: Cochlea) -> "ShapeLayout":
        blocks = [("lumen", len(cochlea.lumen.points)), ("scala_tympani", len(cochlea.scala_tympani.points))]
        blocks += [(n, len(cochlea.landmarks[n])) for n in LANDMARK_NAMES]
        return cls(
            blocks=tuple(blocks),
            lumen_faces=np.asarray(cochlea.lumen.faces),
            st_faces=np.asarray(cochlea.scala_tympani.faces),
            lumen_regions=dict(cochlea.lumen.regions),
            st_regions=dict(cochlea.scala_tympani.regions),
            st_grid=tuple(cochlea.st_grid),
        )

    def same_as(self, other: "ShapeLayout") -> bool:
        return (
            self.blocks == other.blocks
            and np.array_equal(self.lumen_faces, other.lumen_faces)
            and np.array_equal(self.st_faces, other.st_faces)
        )

    def cochlea(self, points: np.ndarray, metadata: Mapping[str, Any]) -> Cochlea:
        sl = self.slices()
        return Cochlea(
            lumen=TriSurface(points[sl["lumen"]], self.lumen_faces, self.lumen_regions),
            scala_tympani=TriSurface(points[sl["scala_tympani"]], self.st_faces, self.st_regions),
            landmarks={n: points[sl[n]] for n in LANDMARK_NAMES},
            st_grid=self.st_grid,
            metadata=metadata,
        )


def shape_vector(cochlea: Cochlea) -> np.ndarray:
    """All points of a cochlea in shape-vector order ``(P, 3)``."""
    parts = [cochlea.lumen.points, cochlea.scala_tympani.points]
    parts += [cochlea.landmarks[n] for n in LANDMARK_NAMES]
    return np.concatenate(parts)


@dataclass(frozen=True)
class ShapeSample:
    """Mode weights drawn for a virtual patient (:meth:`ShapeModel.sample`).

    Attributes
    ----------
    weights : (k,) float
        SD units, within the bound.
    rejected : tuple of (weights, reason)
        Earlier draws of the same seed, rejected as no anatomy (``reason`` says why: the
        lumen intersects itself, or reaches the modiolar axis); empty for most seeds.
    """

    weights: np.ndarray
    rejected: tuple = ()

    @property
    def redraws(self) -> int:
        """How many draws were rejected before :attr:`weights`."""
        return len(self.rejected)


@dataclass(frozen=True, repr=False)
class ShapeModel:
    """A statistical shape model of the cochlea.

    Attributes
    ----------
    mean : (P, 3) float, mm
        Mean shape.
    modes : (k, P, 3) float
        Unit-norm principal modes (as shape vectors).
    std : (k,) float, mm
        Standard deviation of each mode (square root of its variance).
    total_variance : float, mm²
        Variance of the training set over all modes (for the share each mode explains).
    training : (N, P, 3) float, mm
        The aligned training shapes (for the metrics). A saved model keeps them as their
        coefficients on the kept modes plus the float32 residual the modes leave.
    layout : ShapeLayout
    metadata : Mapping[str, Any]
        ``version``, ``units``, ``synthetic``, ``training_set``, ``alignment``,
        ``variance_kept`` and whatever the builder recorded.
    labyrinth : LabyrinthBlock or None
        The vestibule and canals of an inner-ear model (:mod:`cimodel.ssm.labyrinth`), with
        modes of their own; None for a model of the cochlea alone.
    """

    mean: np.ndarray
    modes: np.ndarray
    std: np.ndarray
    total_variance: float
    training: np.ndarray
    layout: ShapeLayout
    metadata: Mapping[str, Any] = field(default_factory=dict)
    labyrinth: LabyrinthBlock | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))
        for name in ("mean", "modes", "std", "training"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.modes.shape[1:] != self.mean.shape or len(self.std) != len(self.modes):
            raise ShapeModelError(
                f"modes: expected shape (k, {self.mean.shape[0]}, 3) with k = len(std) = "
                f"{len(self.std)}, got {self.modes.shape}"
            )

        if self.labyrinth is not None and not isinstance(self.labyrinth, LabyrinthBlock):
            raise ShapeModelError(f"labyrinth: expected a LabyrinthBlock or None, got "
                                  f"{type(self.labyrinth).__name__}")

    def __repr__(self) -> str:
        lab = f", labyrinth_modes={self.labyrinth.n_modes}" if self.labyrinth is not None else ""
        return (
            f"ShapeModel(modes={self.n_modes}, points={len(self.mean)}{lab}, "
            f"training={len(self.training)}, synthetic={self.metadata.get('synthetic')})"
        )

    @property
    def has_labyrinth(self) -> bool:
        """True for an inner-ear model (cochlea and labyrinth), False for a cochlea alone."""
        return self.labyrinth is not None and self.has_cochlea

    @property
    def n_modes(self) -> int:
        return len(self.std)

    @property
    def alignment(self) -> Alignment:
        return self.metadata.get("alignment", "rigid")

    @property
    def explained_variance_ratio(self) -> np.ndarray:
        """Share of the training variance each mode explains ``(k,)``."""
        return self.std**2 / self.total_variance

    # ------------------------------------------------------------------ instances
    def check_weights(self, weights: Sequence[float], *, bound: float = 3.0, clip: bool = False) -> np.ndarray:
        """Validate mode weights (in SD units), padding missing modes with zeros.

        Raises
        ------
        ShapeModelError
            If there are more weights than modes, or a weight exceeds ``±bound`` and
            ``clip`` is false (the message names the mode and the bound). With ``clip`` the
            weight is set to the bound and a :class:`WeightsClippedWarning` is issued.
        """
        return check_mode_weights(weights, self.n_modes, bound=bound, clip=clip)

    def instance_points(self, weights: Sequence[float], *, bound: float = 3.0, clip: bool = False) -> np.ndarray:
        """The shape vector ``(P, 3)`` for mode weights in SD units."""
        w = self.check_weights(weights, bound=bound, clip=clip)
        return self.mean + np.tensordot(w * self.std, self.modes, axes=1)

    def instance(self, weights: Sequence[float] = (), *, bound: float = 3.0, clip: bool = False) -> Cochlea:
        """The cochlea for mode weights in SD units (missing modes are 0; ``()`` is the mean)."""
        if not self.has_cochlea:
            raise ShapeModelError(
                "this model was built from plain surfaces: it has no scala tympani or landmarks; "
                "use instance_surface()"
            )
        w = self.check_weights(weights, bound=bound, clip=clip)
        pts = self.mean + np.tensordot(w * self.std, self.modes, axes=1)
        meta = {
            "source": "ssm",
            "synthetic": bool(self.metadata.get("synthetic", False)),
            "mode_weights": w.tolist(),
            "ssm": self.metadata.get("name", "unnamed"),
            "cimodel_version": __version__,
        }
        return self.layout.cochlea(pts, meta)

    @property
    def has_cochlea(self) -> bool:
        """True if instances are full cochleae (surfaces and landmarks), not just a surface."""
        names = [n for n, _ in self.layout.blocks]
        return names[:2] == ["lumen", "scala_tympani"] and all(n in names for n in LANDMARK_NAMES)

    def instance_surface(self, weights: Sequence[float] = (), *, bound: float = 3.0, clip: bool = False) -> TriSurface:
        """The lumen surface of the instance for mode weights in SD units."""
        pts = self.instance_points(weights, bound=bound, clip=clip)
        sl = self.layout.slices()["lumen"]
        return TriSurface(pts[sl], self.layout.lumen_faces, self.layout.lumen_regions)

    def sample_weights(self, seed: int | np.random.Generator, *, bound: float = 3.0,
                       valid: bool = True) -> np.ndarray:
        """Draw mode weights for a virtual patient (reproducible by seed).

        The weights of :meth:`sample` (see there); ``(k,)`` float, SD units.
        """
        return self.sample(seed, bound=bound, valid=valid).weights

    def sample(self, seed: int | np.random.Generator, *, bound: float = 3.0, valid: bool = True,
               max_draws: int = 50) -> "ShapeSample":
        """Draw mode weights from N(0, 1) per mode, truncated at ``±bound``, and check them.

        Parameters
        ----------
        seed : int or numpy.random.Generator
        bound : float
            Truncation of every weight, in SD units.
        valid : bool
            Reject a draw that is not an anatomy and draw again from the same generator:
            its lumen intersects itself (a linear combination of valid training shapes can
            bring two turns into contact near ±3 SD), or it comes closer to the modiolar
            axis than the generator's own limit, :data:`~cimodel.anatomy.generator.MIN_BONE_MM`
            (the bony core vanishes; the volume mesh cannot fill it with sound
            tetrahedra), or its wall folds onto itself (:data:`FOLD_MM`). Of the first 200
            patients of batch seed 2018, 5 and 2 draws were rejected for the first two
            reasons; of 1000, 1 for the third. The first valid draw of a seed is kept, so seeds
            whose first draw is valid are unaffected.
        max_draws : int
            Give up (ShapeModelError) after this many draws.

        Returns
        -------
        ShapeSample
            The weights and the draws rejected before them.
        """
        if isinstance(max_draws, bool) or not isinstance(max_draws, (int, np.integer)) or max_draws < 1:
            raise ShapeModelError(f"max_draws: expected an integer >= 1, got {max_draws!r}")
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        rejected: list[tuple[tuple[float, ...], str]] = []
        for _ in range(int(max_draws)):
            w = truncated_normal(rng, self.n_modes, bound)
            if not valid:
                return ShapeSample(w, ())
            reason = self._invalid(w, bound)
            if reason is None:
                return ShapeSample(w, tuple(rejected))
            logger.info("shape draw rejected: %s", reason)
            rejected.append((tuple(float(x) for x in w), reason))
        raise ShapeModelError(
            f"seed {seed!r}: no draw of {max_draws} within ±{bound} SD gave a valid anatomy "
            f"(the last: {rejected[-1][1]})"
        )

    def _invalid(self, w: np.ndarray, bound: float) -> str | None:
        """Why the instance for weights ``w`` is not an anatomy, or None."""
        shape = self.instance(w, bound=bound) if self.has_cochlea else None
        lumen = shape.lumen if shape is not None else self.instance_surface(w, bound=bound)
        pairs = len(find_intersections(lumen.points, lumen.faces).pairs)
        if pairs:
            return f"its lumen intersects itself ({pairs} pairs of triangles)"
        if shape is not None:
            c, d = shape.modiolar_axis
            v = lumen.points - c
            r = float(np.linalg.norm(v - np.outer(v @ d, d), axis=1).min())
            if r < MIN_BONE_MM:
                return f"its lumen comes {r:.3f} mm from the modiolar axis (limit {MIN_BONE_MM} mm)"
        args = (lumen.points, lumen.faces, lumen.vertex_normals)
        if float(wall_thickness(*args, max_mm=FOLD_MM).min()) < FOLD_MM:
            bone, fluid = wall_thickness_sides(*args, max_mm=FOLD_MM)
            folded = np.flatnonzero(np.isfinite(bone) & np.isfinite(fluid))
            if len(folded):
                k = folded[np.argmin(np.minimum(bone, fluid)[folded])]
                return (f"its lumen's wall folds onto itself at {np.round(lumen.points[k], 3).tolist()} mm "
                        f"({len(folded)} vertices with bone {bone[k]:.4f} mm and fluid {fluid[k]:.4f} mm "
                        f"thick on either side, both below {FOLD_MM} mm)")
        return None

    # ------------------------------------------------------------------ inner ear
    def _labyrinth_block(self) -> LabyrinthBlock:
        if not self.has_labyrinth:
            raise ShapeModelError("this model has no labyrinth (a model of the cochlea alone): "
                                  "build one with build_synthetic_model(labyrinth=True)")
        return self.labyrinth

    def inner_ear(self, weights: Sequence[float] = (), labyrinth_weights: Sequence[float] = (), *,
                  side: str = "right", bound: float = 3.0, clip: bool = False,
                  check: bool = True) -> InnerEar:
        """The inner ear for cochlea and labyrinth mode weights (SD units; ``()`` the mean).

        The cochlea is :meth:`instance` of ``weights``; the vestibule and canals are the
        labyrinth block's instance for ``labyrinth_weights``, attached at the cochlea's round
        window (:mod:`cimodel.ssm.labyrinth`); both are joined and checked by
        :func:`~cimodel.anatomy.labyrinth.assemble_inner_ear` and, with ``check`` (default),
        for self-intersections (:func:`~cimodel.anatomy.labyrinth.check_labyrinth`, about
        1 s), as :meth:`sample_inner_ear` checks its draws. ``clip`` clips both weight
        vectors to ``±bound``.

        Raises
        ------
        ShapeModelError
            No labyrinth in this model, or bad weights.
        GeometryError
            If the parts do not join into one labyrinth (see ``assemble_inner_ear``) or, with
            ``check``, the labyrinth's surface intersects itself.
        """
        block = self._labyrinth_block()
        cochlea = self.instance(weights, bound=bound, clip=clip)
        v = block.check_weights(labyrinth_weights, bound=bound, clip=clip)
        ear = assemble_inner_ear(cochlea, block.parts(cochlea, v, bound=bound), side=side)
        if check:
            check_labyrinth(ear.labyrinth)
        return replace(ear, metadata={**ear.metadata, **self._ear_metadata(cochlea, v)})

    def _ear_metadata(self, cochlea: Cochlea, v: np.ndarray) -> dict[str, Any]:
        return {"source": "ssm", "ssm": self.metadata.get("name", "unnamed"),
                "mode_weights": list(cochlea.metadata["mode_weights"]),
                "labyrinth_weights": v.tolist(),
                "synthetic": bool(self.metadata.get("synthetic", False)),
                "description": "shape-model instance of a synthetic inner ear (trained on the "
                               "parametric generator, not on scans)"}

    def sample_inner_ear(self, seed: int, *, side: str = "right", bound: float = 3.0,
                         max_draws: int = 40) -> InnerEar:
        """A virtual patient's inner ear: cochlea and labyrinth weights drawn with ``seed``.

        The cochlea's weights are :meth:`sample` of ``seed`` (the same cochlea as every
        other command of that seed makes). The labyrinth's come from an independent stream
        (:func:`~cimodel.anatomy.labyrinth.labyrinth_rng`), N(0, 1) per mode truncated at
        ``±bound``; a draw whose parts do not join into one labyrinth without
        self-intersections (a canal crossing another or the cochlea, the round window
        covered, a crus meeting the vestibule tangentially) is drawn again, at most
        ``max_draws`` times. ``metadata`` records both weight vectors and the rejected
        draws (``draws_rejected``: the cochlea's, ``labyrinth_draws_rejected``: a count).

        Raises
        ------
        ConfigError
            A seed that is not a non-negative integer.
        ShapeModelError, GeometryError
            No labyrinth in this model; no valid draw.
        """
        check_seed(seed)
        block = self._labyrinth_block()
        drawn = self.sample(int(seed), bound=bound)
        cochlea = self.instance(drawn.weights, bound=bound)
        rng = labyrinth_rng(int(seed))

        def draw():
            v = block.sample_weights(rng, bound=bound)
            return block.parts(cochlea, v, bound=bound), v

        ear, v, rejected = draw_labyrinth(cochlea, draw, max_draws=max_draws, side=side,
                                          what=f"labyrinth of the shape model (seed {seed})",
                                          self_intersection=True)
        meta = {**ear.metadata, **self._ear_metadata(cochlea, v), "seed": int(seed),
                "draws_rejected": [{"mode_weights": list(w), "reason": why}
                                   for w, why in drawn.rejected],
                "labyrinth_draws_rejected": rejected}
        return replace(ear, metadata=meta)

    # ------------------------------------------------------------------ projection
    def project(self, shape: Cochlea | np.ndarray, *, n_modes: int | None = None, align: bool = True):
        """Project a corresponded shape onto the model.

        Parameters
        ----------
        shape : Cochlea or (P, 3) float
            A shape with the model's layout.
        n_modes : int, optional
            Use only the first modes (default all).
        align : bool
            First align the shape to the mean with the model's alignment.

        Returns
        -------
        weights : (k,) float
            In SD units (not bounded).
        pose : (4, 4) float
            The matrix that took the shape into the model frame.
        residual_mm : float
            RMS distance between the aligned shape and its reconstruction.
        """
        x = shape_vector(shape) if isinstance(shape, Cochlea) else np.asarray(shape, dtype=np.float64)
        if x.shape != self.mean.shape:
            raise ShapeModelError(
                f"shape: expected {self.mean.shape[0]} corresponded points (the model's layout), "
                f"got shape {x.shape}"
            )
        k = self.n_modes if n_modes is None else int(n_modes)
        pose = fit_transform(x, self.mean, self.alignment) if align else np.eye(4)
        xa = apply_transform(pose, x)
        coeff = np.tensordot(self.modes[:k], xa - self.mean, axes=([1, 2], [0, 1]))
        recon = self.mean + np.tensordot(coeff, self.modes[:k], axes=1)
        resid = float(np.sqrt(((recon - xa) ** 2).sum(axis=1).mean()))
        w = np.zeros(self.n_modes)
        w[:k] = coeff / self.std[:k]
        return w, pose, resid

    def training_coefficients(self) -> np.ndarray:
        """Coefficients (mm, not SD units) of the aligned training shapes on the modes ``(N, k)``."""
        return np.tensordot(self.training - self.mean, self.modes, axes=([1, 2], [1, 2]))

    def training_residual_rms(self) -> float:
        """RMS distance (mm) between the training shapes and their reconstruction by the modes."""
        recon = self.mean + np.tensordot(self.training_coefficients(), self.modes, axes=1)
        return float(np.sqrt(((recon - self.training) ** 2).sum(axis=-1).mean()))

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | os.PathLike) -> Path:
        """Write the model to ``.npz`` (atomically: a temporary file, then a rename)."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ShapeModelError(f"path: expected a file name ending in .npz, got {str(path)!r}")
        lay = self.layout
        arrays = {
            "mean": self.mean,
            "modes": self.modes,
            "std": self.std,
            "total_variance": np.array(self.total_variance),
            # The aligned training shapes: their coefficients on the kept modes, and what the
            # kept modes leave (float32; so the metrics of a loaded model are unbiased).
            "training_coefficients": self.training_coefficients(),
            "training_residual": (self.training - self.mean - np.tensordot(
                self.training_coefficients(), self.modes, axes=1)).astype(np.float32),
            "lumen_faces": lay.lumen_faces.astype(np.int32),
            "st_faces": lay.st_faces.astype(np.int32),
        }
        for k, v in lay.lumen_regions.items():
            arrays[f"lumen_region__{k}"] = np.asarray(v, dtype=np.int32)
        for k, v in lay.st_regions.items():
            arrays[f"st_region__{k}"] = np.asarray(v, dtype=np.int32)
        lab = self.labyrinth
        if lab is not None:
            arrays.update({
                "labyrinth__mean": lab.mean, "labyrinth__std": lab.std,
                # float32 modes: a 3 SD instance moves by under 1e-6 mm, and the file by 1.6 MB
                "labyrinth__modes": lab.modes.astype(np.float32),
                "labyrinth__training_coefficients": lab.training_coefficients,
            })
            for k, v in lab.faces.items():
                arrays[f"labyrinth__faces__{k}"] = v.astype(np.int32)
        header = {
            "format": "cimodel-ssm",
            "format_version": FORMAT_VERSION,
            "labyrinth": None if lab is None else {
                "blocks": [list(b) for b in lab.blocks], "total_variance": lab.total_variance,
                "resolution": {k: list(v) if isinstance(v, tuple) else v
                               for k, v in lab.resolution.__dict__.items()},
                "metadata": dict(lab.metadata)},
            "blocks": [list(b) for b in lay.blocks],
            "st_grid": list(lay.st_grid),
            "metadata": dict(self.metadata),
            "training_residual_rms_mm": self.training_residual_rms(),
        }
        arrays["header"] = np.array(json.dumps(header))
        with atomic_file(path, suffix=".npz") as tmp:
            np.savez_compressed(tmp, **arrays)
        return path


def load_shape_model(path: str | os.PathLike | None = None) -> ShapeModel:
    """Read a model written by :meth:`ShapeModel.save`; without a path, the default model."""
    if path is None:
        path = default_model_path()
    path = Path(path)
    if not path.is_file():
        raise ShapeModelError(f"path: no shape-model file at {str(path)!r}")
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError) as exc:
        raise ShapeModelError(f"path: {str(path)!r} is not a cimodel shape-model file ({exc})") from exc
    if header.get("format") != "cimodel-ssm":
        raise ShapeModelError(f"path: {str(path)!r} is not a cimodel shape-model file")
    if header.get("format_version", 0) > FORMAT_VERSION:
        raise ShapeModelError(
            f"path: {str(path)!r} has format version {header['format_version']}, newer than this "
            f"cimodel reads ({FORMAT_VERSION}); upgrade cimodel"
        )
    layout = ShapeLayout(
        blocks=tuple((str(n), int(c)) for n, c in header["blocks"]),
        lumen_faces=data["lumen_faces"].astype(np.int64),
        st_faces=data["st_faces"].astype(np.int64),
        lumen_regions={k.split("__", 1)[1]: v.astype(np.int64) for k, v in data.items() if k.startswith("lumen_region__")},
        st_regions={k.split("__", 1)[1]: v.astype(np.int64) for k, v in data.items() if k.startswith("st_region__")},
        st_grid=tuple(header["st_grid"]),
    )
    return ShapeModel(
        mean=data["mean"],
        modes=data["modes"],
        std=data["std"],
        total_variance=float(data["total_variance"]),
        training=data["mean"] + np.tensordot(data["training_coefficients"], data["modes"], axes=1)
        + data.get("training_residual", 0.0),
        layout=layout,
        metadata=header["metadata"],
        labyrinth=_load_labyrinth(header.get("labyrinth"), data, path),
    )


def _load_labyrinth(head: Mapping[str, Any] | None, data: Mapping[str, np.ndarray],
                    path: Path) -> LabyrinthBlock | None:
    if head is None:
        return None
    try:
        res = head["resolution"]
        return LabyrinthBlock(
            mean=data["labyrinth__mean"], modes=data["labyrinth__modes"], std=data["labyrinth__std"],
            total_variance=float(head["total_variance"]),
            blocks=tuple((str(n), int(c)) for n, c in head["blocks"]),
            faces={k.split("__", 2)[2]: v for k, v in data.items() if k.startswith("labyrinth__faces__")},
            resolution=LabyrinthResolution(**{k: tuple(v) if isinstance(v, list) else v
                                              for k, v in res.items()}),
            training_coefficients=data["labyrinth__training_coefficients"],
            metadata=head.get("metadata", {}),
        )
    except (KeyError, TypeError, ValueError, ConfigError) as exc:
        raise ShapeModelError(f"path: {str(path)!r} has a labyrinth block that cannot be read "
                              f"({type(exc).__name__}: {exc})") from exc


def build_shape_model(
    shapes: Sequence[Cochlea],
    *,
    alignment: Alignment = "rigid",
    variance_kept: float = 0.98,
    max_modes: int | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> ShapeModel:
    """Build a shape model from corresponded cochleae (Procrustes, then PCA).

    Parameters
    ----------
    shapes : sequence of Cochlea
        At least 3 shapes with the same layout (vertex counts and connectivity).
    alignment : {"rigid", "similarity"}
        Generalised Procrustes alignment. ``"rigid"`` (default) keeps size as a mode of
        variation; ``"similarity"`` removes it (the instances then have the mean size).
    variance_kept : float in (0, 1]
        Keep the fewest modes whose cumulative share of the variance reaches this.
    max_modes : int, optional
        Keep at most this many modes.
    metadata : mapping, optional
        Recorded in the model (``training_set``, ``synthetic``, ...).

    Returns
    -------
    ShapeModel
    """
    if not 0.0 < float(variance_kept) <= 1.0:
        raise ShapeModelError(f"variance_kept: expected a value in (0, 1], got {variance_kept!r}")
    aligned, mean, _, layout = align_shapes(shapes, alignment)
    return pca_model(aligned, mean, layout, alignment=alignment, variance_kept=variance_kept,
                     max_modes=max_modes, metadata=metadata)


def align_shapes(shapes: Sequence[Cochlea], alignment: Alignment = "rigid"
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, ShapeLayout]:
    """Generalised Procrustes alignment of corresponded cochleae (section 2.1).

    Returns
    -------
    aligned : (N, P, 3) float, mm
    mean : (P, 3) float, mm
    poses : (N, 4, 4) float
        The matrix that took each shape into the model frame.
    layout : ShapeLayout

    Raises
    ------
    ShapeModelError
        Fewer than 3 shapes, or shapes of different layouts.
    """
    if len(shapes) < 3:
        raise ShapeModelError(f"shapes: expected at least 3 training shapes, got {len(shapes)}")
    layout = ShapeLayout.of(shapes[0])
    for i, s in enumerate(shapes[1:], start=1):
        if not layout.same_as(ShapeLayout.of(s)):
            raise ShapeModelError(
                f"shapes[{i}]: expected the same vertex counts and connectivity as shapes[0] "
                f"(corresponded shapes), got a different layout"
            )
    x = np.stack([shape_vector(s) for s in shapes])
    aligned, mean, poses = generalised_procrustes(x, alignment)
    return aligned, mean, poses, layout


def pca_model(
    aligned: np.ndarray,
    mean: np.ndarray,
    layout: ShapeLayout,
    *,
    alignment: Alignment,
    variance_kept: float = 0.98,
    max_modes: int | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> ShapeModel:
    """PCA of aligned shapes ``(N, P, 3)`` about their mean ``(P, 3)``: the model."""
    n, p, _ = aligned.shape
    modes, var, total = principal_modes((aligned - mean).reshape(n, -1), variance_kept, max_modes)
    k = len(var)
    meta = {
        "version": __version__,
        "units": "mm",
        "alignment": alignment,
        "variance_kept": float(variance_kept),
        "n_training": n,
        "synthetic": False,
        "training_set": "user-supplied corresponded shapes",
    }
    meta.update(dict(metadata or {}))
    return ShapeModel(
        mean=mean,
        modes=modes.reshape(k, p, 3),
        std=np.sqrt(var),
        total_variance=total,
        training=aligned,
        layout=layout,
        metadata=meta,
    )


def with_metadata(model: ShapeModel, **values: Any) -> ShapeModel:
    """Return a copy of the model with metadata entries added or replaced."""
    return replace(model, metadata={**model.metadata, **values})


def default_model_path() -> Path:
    """Path of the shape model shipped with the package."""
    return Path(str(files("cimodel") / "data" / "default_ssm.npz"))


_DEFAULT: ShapeModel | None = None


def default_model() -> ShapeModel:
    """The shipped default shape model (loaded once per process)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = load_shape_model(default_model_path())
    return _DEFAULT
