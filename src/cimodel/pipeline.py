"""The whole pipeline of Mangado et al.'s Fig. 1: patient → insertion → fibres → volume model.

``generate(config, out)`` builds one patient's finite-element model and writes it to a folder
(the mesh in the requested formats, the surfaces, the fibres, the materials and boundary
conditions, ``summary.json`` and ``report.html``). The folder is written to a temporary
sibling first and moved into place at the end, so a failed run leaves no half-written model.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import platform
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ._files import check_folder_target, staged_dir
from ._json import dumps
from ._resources import Estimate, check_fits
from ._toml import as_list, as_table, check_keys, read_toml
from ._version import __version__
from .anatomy import clip_labyrinth, measure_cochlea
from .anatomy.measures import cochlear_angles
from .electrode import load_design
from .errors import (
    CimodelError,
    ConfigError,
    DuctTooNarrowError,
    GeometryError,
    MeshingError,
    QualityError,
    RoundWindowPlaneError,
)
from .export import write, write_materials_json
from .fibers import FiberConfig, build_fibers, fibres_clear_of
from .fibers.io import write_fibers_csv, write_fibers_vtp
from .fit import load_fit
from .geometry.intersections import find_intersections
from .geometry.surface import TriSurface
from .insertion.pipeline import INSERTION_KEYS, insert_array
from .io import write_surface
from .limits import RANGES
from .materials import MAX_CHANNELS, Stimulation, load_material_table, material_table
from .render.report import write_report, write_report_html
from .ssm import default_model, default_model_path, load_shape_model
from .volume.cut import round_window_plane
from .volume.mesher import MeshingOptions, mesh_model
from .volume.quality import QualityThresholds, quality_report
from .volume.remesh import open_gaps, refinement_sizes, remesh_surface
from .volume.soup import on_grid
from .volume.surfaces import ElectrodeSurface, ModelSurfaces, SoupOptions

__all__ = ["GenerateConfig", "GenerateResult", "generate", "build_model", "FORMATS", "DEFAULTS_SOURCES"]

logger = logging.getLogger(__name__)

#: Mesh formats ``generate`` can write, and their file names.
FORMATS = {"msh": "mesh.msh", "vtu": "mesh.vtu", "xdmf": "mesh.xdmf", "inp": "mesh.inp"}

#: Where each default of :class:`GenerateConfig` comes from.
DEFAULTS_SOURCES = {
    "electrode": "FLEX28, the array of Mangado et al.",
    "insertion": "reference: simulated once on the shape model's mean, as the paper (section 2.2)",
    "fibers": "100 fibres (assumed; the paper does not give a count)",
    "compartments": "50 per fibre (assumed)",
    "materials": "mangado2018: Table 1 of the paper (cochlea 0.70, bone 6.41, silicone 10.1, electrode 0.001 Ω·m)",
    "stimulation": "monopolar, 100 µA on channel 1, return on the outer bone boundary (assumed; typical currents 0.1–1.5 mA)",
    "box_margin_mm": "2 mm of bone around the cochlea (assumed)",
    "wall_margin_mm": "0.06 mm of fluid between array and wall, the thinnest film the mesher fills with well-shaped tetrahedra (measured)",
    "formats": "msh, vtu, xdmf, inp: the formats FE solvers read",
    "msh_version": "4.1, gmsh's current format",
    "from_fit": "none: a patient from --seed or --weights, or the mean",
    "frame": "image with from_fit (the model overlays the fitted data), else model",
    "vestibule": "off: the fluid body is the cochlea alone, as the paper's (section 2.4)",
    "canal_mm": "2 mm of each semicircular canal kept beyond the vestibule at either end, with the "
                "vestibule on: keeping them whole changes the mean patient's impedances by at most 1 % "
                "more (measured, BENCHMARKS.md)",
}


@dataclass(frozen=True)
class GenerateConfig:
    """Everything ``cimodel generate`` needs; every default's source is in :data:`DEFAULTS_SOURCES`.

    Attributes
    ----------
    seed : int, optional
        A random patient: mode weights drawn with this seed (within ±3 SD).
    weights : tuple of float, optional
        The patient's mode weights (SD units). Neither: the mean patient.
    model : str, optional
        A shape-model file (default: the shipped model).
    electrode : str
        A built-in design or a design TOML file.
    depth_mm, contacts_out : optional
        Insertion depth, or the number of basal contacts left outside (1–3).
    insertion : {"reference", "simulate"}
    fibers, compartments : int
        Nerve fibres and compartments per fibre.
    materials : str
        ``"mangado2018"``, ``"literature"`` or a materials TOML file.
    stimulation : Mapping
        ``{"active": {channel: current_A}, "return_to": "ground" | channel}``.
    box_margin_mm, wall_margin_mm : float
    formats : tuple of str
        Among :data:`FORMATS`.
    msh_version : float
        4.1 or 2.2.
    from_fit : str, optional
        A folder written by ``cimodel fit``: the patient's fitted mode weights (and shape
        model). The model is built in the shape model's frame; ``summary.json["fit"]`` has
        the pose that maps it onto the patient's image.
    frame : str, optional
        The coordinates of the written mesh, surfaces and fibres: ``"image"`` (the default
        with ``from_fit``: the fitted CT's physical coordinates, LPS as ITK and DICOM use
        them, or the fitted surface's own, so the model overlays the data; a mirroring pose,
        a left ear, re-orients every element) or ``"model"`` (the shape model's frame; the
        only one without ``from_fit``). The pictures are drawn in the model's frame.
    vestibule : bool
        Keep the perilymph of the vestibule, and of the semicircular canals as far as
        ``canal_mm``, as a current path in the ``cochlea`` label (the shape model's
        labyrinth: drawn with ``seed``, its mean otherwise; synthetic either way).
    canal_mm : float
        Arc of each canal kept beyond the vestibule (or the crus) at either end (mm, >= 0.5;
        a canal is kept whole when the two cuts would meet).
    """

    seed: int | None = None
    weights: tuple[float, ...] | None = None
    model: str | None = None
    electrode: str = "FLEX28"
    depth_mm: float | None = None
    contacts_out: int | None = None
    insertion: str = "reference"
    fibers: int = 100
    compartments: int = 50
    materials: str = "mangado2018"
    stimulation: Mapping[str, Any] = field(default_factory=lambda: {"active": {1: 100e-6}, "return_to": "ground"})
    box_margin_mm: float = 2.0
    wall_margin_mm: float = 0.06
    formats: tuple[str, ...] = ("msh", "vtu", "xdmf", "inp")
    msh_version: float = 4.1
    from_fit: str | None = None
    frame: str | None = None
    vestibule: bool = False
    canal_mm: float = 2.0

    def __post_init__(self) -> None:
        if self.seed is not None and self.weights is not None:
            raise ConfigError("seed / weights: expected at most one of them, got both")
        if self.from_fit is not None and (self.seed is not None or self.weights is not None):
            raise ConfigError("from_fit: a fitted patient has its own weights; expected no seed or weights with it")
        if self.frame is not None and self.frame not in ("image", "model"):
            raise ConfigError(f"frame: expected 'image' or 'model', got {self.frame!r}")
        if self.frame == "image" and self.from_fit is None:
            raise ConfigError("frame: 'image' is the frame of a fitted patient; expected from_fit with it")
        if self.depth_mm is not None and self.contacts_out is not None:
            raise ConfigError("depth_mm / contacts_out: expected at most one of them, got both")
        for name in ("seed", "depth_mm", "contacts_out"):  # each optional
            if getattr(self, name) is not None:
                object.__setattr__(self, name, RANGES[name].check(getattr(self, name), name))
        if self.insertion not in ("reference", "simulate"):
            raise ConfigError(f"insertion: expected 'reference' or 'simulate', got {self.insertion!r}")
        for name in ("fibers", "compartments", "canal_mm", "box_margin_mm", "wall_margin_mm"):
            object.__setattr__(self, name, RANGES[name].check(getattr(self, name), name))
        for name in ("electrode", "materials"):  # a built-in name or a TOML file's path
            if not isinstance(getattr(self, name), (str, os.PathLike)) or not str(getattr(self, name)):
                raise ConfigError(f"{name}: expected a name or a TOML file's path, got {getattr(self, name)!r}")
        for name in ("model", "from_fit"):
            if getattr(self, name) is not None and not isinstance(getattr(self, name), (str, os.PathLike)):
                raise ConfigError(f"{name}: expected a path, got {getattr(self, name)!r}")
        if isinstance(self.formats, str) or not isinstance(self.formats, Sequence) \
                or not all(isinstance(f, str) for f in self.formats):
            raise ConfigError(f"formats: expected a list of names from {sorted(FORMATS)}, got {self.formats!r}")
        fm = tuple(str(f).strip().lower() for f in self.formats)
        unknown = [f for f in fm if f not in FORMATS]
        if unknown or not fm:
            raise ConfigError(f"formats: expected names from {sorted(FORMATS)}, got {list(self.formats)}")
        object.__setattr__(self, "formats", fm)
        if isinstance(self.msh_version, bool) or self.msh_version not in (4.1, 2.2):
            raise ConfigError(f"msh_version: expected 4.1 or 2.2, got {self.msh_version!r}")
        if not isinstance(self.vestibule, (bool, np.bool_)):
            raise ConfigError(f"vestibule: expected true or false, got {self.vestibule!r}")
        if not isinstance(self.stimulation, Mapping):
            raise ConfigError(f"stimulation: expected a table, got {self.stimulation!r}")
        check_keys(self.stimulation, ["active", "return_to"], where="stimulation")
        Stimulation(active=self.stimulation.get("active", {1: 100e-6}),  # checked now, used after the mesh
                    return_to=self.stimulation.get("return_to", "ground"))
        if self.weights is not None:
            if isinstance(self.weights, np.ndarray):  # a fit's or a sample's weights
                object.__setattr__(self, "weights", tuple(self.weights.ravel().tolist()))
            if isinstance(self.weights, (str, bytes)) or not isinstance(self.weights, Sequence):
                raise ConfigError(f"weights: expected a list of numbers (SD units), got {self.weights!r}")
            object.__setattr__(self, "weights", tuple(
                RANGES["mode_weight_sd"].check(v, "weights") for v in self.weights))

    @classmethod
    def from_toml(cls, path: str | os.PathLike, **overrides: Any) -> "GenerateConfig":
        """Read a config TOML (top-level keys = the attributes); ``overrides`` win over the file.

        Parameters
        ----------
        path : path-like
            The TOML file (``--config``).
        **overrides
            Attribute values that replace the file's (None values are ignored).

        Returns
        -------
        GenerateConfig

        Raises
        ------
        ConfigError
            If the file is missing or not valid TOML, has a key that is not an attribute
            (the message lists the valid ones), or a value is invalid.
        """
        data = read_toml(path, name="--config", what="config file")
        check_keys(data, sorted(f.name for f in dataclasses.fields(cls)), where="--config")
        if "stimulation" in data:
            stim = as_table(data, "stimulation", where="--config")
            if "active" in stim:
                active = as_table(stim, "active", where="--config: stimulation")
                try:
                    stim["active"] = {int(k): float(v) for k, v in active.items()}
                except (TypeError, ValueError):
                    raise ConfigError(f"--config: stimulation.active: expected contact numbers with currents "
                                      f"(A) such as {{1 = 100e-6}}, got {active!r}") from None
            data["stimulation"] = stim
        for key in ("formats", "weights"):
            if key in data:
                data[key] = as_list(data, key, where="--config")
        data.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**data)

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["stimulation"] = {**d["stimulation"], "active": {str(k): v for k, v in d["stimulation"]["active"].items()}}
        return d


@dataclass(frozen=True, repr=False)
class GenerateResult:
    """What ``generate`` built: the products of every stage, and the summary.

    ``soup`` is the surface soup handed to the volume mesher (its triangles are faces of
    ``mesh``); ``fluid`` the fluid body with the vestibule (a :class:`TriSurface`) or None.
    """

    cochlea: Any
    implanted: Any
    fibers: Any
    soup: Any
    mesh: Any
    mesh_report: Any
    materials: Any
    stimulation: Any
    summary: Mapping[str, Any]
    fluid: Any = None

    def __repr__(self) -> str:
        m = self.summary["mesh"]
        return f"GenerateResult({m['tetrahedra']} tetrahedra, {len(m['labels'])} labels)"


def _stimulation(spec: Mapping[str, Any], channels_present: Sequence[int]):
    active = {int(k): float(v) for k, v in dict(spec.get("active", {1: 100e-6})).items()}
    missing = sorted(set(active) - set(channels_present))
    if missing:
        raise ConfigError(
            f"stimulation: active channels {missing} are not in the model (channels present: "
            f"{sorted(channels_present)})"
        )
    return Stimulation(active=active, return_to=spec.get("return_to", "ground"))


def _electrode_surface(implanted):
    """The placed array as the mesher's multi-body surface."""
    return ElectrodeSurface(points=implanted.placement.points, faces=implanted.mesh.faces,
                            face_bodies=implanted.mesh.face_bodies,
                            contact_channel=implanted.mesh.contact_channel)


#: The libraries whose versions decide the numbers of a model (recorded in summary.json).
_SOFTWARE = ("numpy", "scipy", "gmsh", "meshio", "manifold3d", "mmgpy")


def _software() -> dict[str, str]:
    """Python's and the numerical libraries' versions: the same seed gives the same mesh bit
    for bit only with the same ones (gmsh above all)."""
    out = {"python": platform.python_version()}
    for name in _SOFTWARE:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:  # pragma: no cover - a dependency not installed
            out[name] = "not installed"
    return out


def _trajectory_measures(implanted, cochlea) -> tuple[float, float]:
    """Length (mm) and turns of the insertion trajectory inside the round window, as the
    paper's Results report them (20.84 ± 1.64 mm, 1.80 ± 0.08 turns over 25 shapes)."""
    s = np.asarray(implanted.trajectory_s)
    inside = np.asarray(implanted.trajectory)[s <= implanted.entry_s][::-1]  # window to tip
    ang = cochlear_angles(inside, modiolar_axis=cochlea.modiolar_axis,
                          round_window=cochlea.round_window_centre)
    return float(implanted.entry_s), float((ang[-1] - ang[0]) / 360.0)


def _model_and_fit(config: GenerateConfig):
    """The shape model (the config's, else the fit's, else the shipped one) and the loaded fit
    or None: ``(model, model_path, fit)``, the fit's weights checked against the model's modes."""
    fit = load_fit(config.from_fit) if config.from_fit is not None else None
    model_file = config.model if config.model is not None or fit is None else fit.model_path
    if model_file is None:
        model, model_path = default_model(), default_model_path()
    else:
        model, model_path = load_shape_model(model_file), Path(model_file)
    if fit is not None and len(fit.weights) != model.n_modes:
        raise ConfigError(f"from_fit: the fit has {len(fit.weights)} mode weights, the shape model {model.n_modes}")
    return model, model_path, fit


def _shape_model(config: GenerateConfig):
    """The shape model and the patient's mode weights: from a fit, a seed, given or the mean.

    Returns ``(model, model_path, weights, rejected, fit)``: ``rejected`` are the draws
    refused before the seed's patient (``(weights, reason)`` pairs), ``fit`` is the loaded
    fit or None.
    """
    rejected: tuple = ()
    model, model_path, fit = _model_and_fit(config)
    if fit is not None:
        w = model.check_weights(fit.weights)
    elif config.seed is not None:
        drawn = model.sample(config.seed)
        w = drawn.weights
        rejected = drawn.rejected
    else:
        w = model.check_weights(config.weights or ())
    return model, model_path, w, rejected, fit


#: How many times :func:`_insertion` withdraws an array whose surface crosses the wall.
_WITHDRAWALS = 3
#: Withdrawn beyond the most basal crossing (mm): about one of the array's triangles.
_WITHDRAW_PAST_MM = 0.1


def _wall_crossing_s(cochlea, implanted) -> float | None:
    """The largest arc length from the array's tip (mm) of a triangle of the placed array
    that crosses the cochlea's wall (the basal cap, which the array leaves through, aside),
    or None if none does."""
    wall = cochlea.lumen
    side = np.delete(wall.faces, wall.regions["basal_cap"], axis=0)
    mesh = implanted.mesh
    pairs = find_intersections(np.vstack([wall.points, implanted.placement.points]),
                               np.vstack([side, mesh.faces + len(wall.points)])).pairs
    across = pairs[(pairs[:, 0] < len(side)) != (pairs[:, 1] < len(side))]
    if not len(across):
        return None
    faces = np.where(across[:, 0] >= len(side), across[:, 0], across[:, 1]) - len(side)
    return float(np.clip(mesh.points[mesh.faces[faces].ravel(), 2], 0.0, None).max())


def _insertion(cochlea, config: GenerateConfig, model, model_path):
    """The inserted array, with no more channels than the volume model labels
    (:data:`cimodel.materials.MAX_CHANNELS`), and how far (mm) it was withdrawn from where
    it crossed the wall.

    The fluid film between array and wall is ``config.wall_margin_mm`` wherever the scala
    tympani has room for it, thinner only where it has not (near the tip in a narrow apex;
    :func:`cimodel.insertion.pipeline.patient_trajectory`), so no retry with a thinner film
    for the whole array is needed. The rod is kept clear of the swept lumen at its nodes;
    where the lumen's sections turn fast (near the helicotrema) the array's surface between
    them can still cross the meshed wall (seed 9: by 0.03 mm within 0.5 mm of the tip), which
    the mesher would refuse. Such an array is withdrawn along its trajectory past the most
    basal crossing, a shallower insertion (not for ``contacts_out``, whose depth is the
    channels'; the mesher's own check then says where it crosses).
    """
    kwargs = dict(insertion=config.insertion, model=model, model_path=model_path,
                  wall_margin_mm=config.wall_margin_mm)
    implanted = insert_array(cochlea, config.electrode, depth_mm=config.depth_mm,
                             contacts_out=config.contacts_out, **kwargs)
    full = config.depth_mm is None and config.contacts_out is None
    if full and implanted.measures["contacts_outside"] > implanted.design.n_contacts / 2:
        # A duct that leaves the array less than FACETED_WALL_MM of room over most of its
        # length (room - radius 0.019-0.026 mm in patient 604 of batch seed 2018) jams the
        # rod there and the jammed part is dropped: a full insertion that stops at 8 mm. Once
        # more with the film down to _THIN_FILM_MM where the sections ask for it (the wall
        # check below and the mesher still refuse a crossing): 20.2 mm, Q_tet min 0.305.
        logger.warning("a full insertion stopped at %.2f mm with %d of %d contacts outside; inserting again "
                       "with a film of down to %.3f mm where the duct is narrow",
                       implanted.measures["depth_mm"], implanted.measures["contacts_outside"],
                       implanted.design.n_contacts, _THIN_FILM_MM)
        kwargs["min_wall_margin_mm"] = min(_THIN_FILM_MM, config.wall_margin_mm)
        implanted = insert_array(cochlea, config.electrode, **kwargs)
    withdrawn = 0.0
    for _ in range(_WITHDRAWALS if config.contacts_out is None else 0):
        s = _wall_crossing_s(cochlea, implanted)
        if s is None:
            break
        depth = implanted.measures["depth_mm"] - s - _WITHDRAW_PAST_MM
        design = implanted.design
        if depth <= design.first_channel_mm + 0.5 * design.contact_width_mm:
            raise DuctTooNarrowError(  # the carrier, not the tip, is too wide for this duct
                f"electrode: {design.name} crosses the scala tympani's wall {s:.1f} mm from its tip; withdrawn "
                "past the crossing, no contact would be inside: the array does not fit this cochlea")
        logger.info("the array crosses the wall within %.2f mm of its tip: withdrawn to %.2f mm", s, depth)
        withdrawn += s + _WITHDRAW_PAST_MM
        implanted = insert_array(cochlea, config.electrode, depth_mm=depth, **kwargs)
    if implanted.design.n_channels > MAX_CHANNELS:
        raise ConfigError(
            f"electrode: {implanted.design.name} has {implanted.design.n_channels} channels; the volume "
            f"model labels at most {MAX_CHANNELS} (contact_1 … contact_{MAX_CHANNELS})"
        )
    return implanted, withdrawn


#: The least film (mm) between array and wall in the one retry of a full insertion that
#: stopped with more than half its contacts outside (:func:`_insertion`): patients 604 and
#: 706 of batch seed 2018 (2 of 1000) then reach 20.2 and 22.4 mm instead of 8.0 and 9.2 mm
#: and mesh in one pass (Q_tet min 0.305, 0.288).
_THIN_FILM_MM = 0.015

#: Depth changes (mm, outwards) tried in turn when the array's cut at the round window
#: fails in a way a slightly different array position cures (a carrier triangle in the
#: plane): one cheap retry, before any meshing.
_DEPTH_SHIFTS_MM = (0.0, -0.03)

#: The optimiser pass run in the meshing process when HXT's mesh misses the thresholds (the
#: first pass, not a retry; none runs otherwise): Relocate3D. In 1000 patients of batch seed
#: 2018, 10 first meshes missed them, 9 by slivers in bone by the bone box (0.5-3.7 mm from
#: the wall; patient 371: Q_tet min 0.061, which the wall remeshed again leaves at 0.063),
#: all mended by it (0.18-0.31), in the same meshing run. Near the wall it does not mend them
#: (patient 259 of the second part: 0.076), the wall remeshed again does (the one retry).
_OPTIMIZERS: tuple[str, ...] = ("Relocate3D",)

#: Hausdorff bounds (mm) of the wall's remeshing: the first mesh's, and the one retry's (a
#: different triangulation of the same wall, closer to it, and finer round the tetrahedra
#: that failed when the error says where) if the first misses the thresholds.
_WALL_HAUSDORFF_MM = (0.005, 0.004)


def _wall_for_mesh(cochlea, hausdorff: float = _WALL_HAUSDORFF_MM[0],
                   refine: tuple | None = None) -> tuple[TriSurface, dict]:
    """The cochlea's wall remeshed for the volume mesher (:func:`remesh_surface`): the shape
    model's grid of rings and sections leaves slivers HXT cannot avoid (four vertices of a
    curved wall nearly coplanar) and holds the mean quality at 0.79-0.80; remeshed within
    ``hausdorff`` mm, HXT alone meets the thresholds. Sheets closer than 0.01 mm (two turns,
    or the two walls of the apical duct, in 37 of 1000 draws) are moved apart first by a few
    µm (:func:`~cimodel.volume.remesh.open_gaps`). The basal cap is kept, projected onto its
    plane first: a shape-model draw can bend it (0.0226 mm in 1 of 360, beyond the round-
    window cut's 0.02 mm tolerance; the cut projects it onto the same plane anyway).
    ``refine`` is ``(previous_wall, where)`` for the retry: the wall remeshed finer round
    the centroids of the tetrahedra that failed on ``previous_wall``. Returns the wall and
    :func:`~cimodel.volume.remesh.open_gaps`' record (``summary.json["mesh"]["wall_gaps"]``)."""
    lumen = cochlea.lumen
    cap = lumen.regions["basal_cap"]
    rw = round_window_plane(TriSurface(lumen.points, lumen.faces, {"round_window": cap}))
    pts = lumen.points.copy()
    v = np.unique(lumen.faces[cap])
    pts[v] -= ((pts[v] - rw.point) @ rw.normal)[:, None] * rw.normal
    # the gaps opened here rather than in remesh_surface, the same steps, to record them
    still = np.zeros(len(pts), dtype=bool)
    still[v] = True
    flat, opened = open_gaps(TriSurface(on_grid(pts), lumen.faces, lumen.regions), fixed_vertices=still)
    max_sizes = None if refine is None else refinement_sizes(flat, *refine)
    wall = remesh_surface(flat, hausdorff=hausdorff, regions=("basal_cap", "round_window"),
                          keep=("basal_cap",), max_sizes=max_sizes, min_gap=None)
    return wall, opened


def _mesh_within_wall(cochlea, implanted, bundle, config: GenerateConfig, model, model_path):
    """The wall (and the fluid with the vestibule) and the volume mesh, once more if the
    first mesh fails (a MeshingError: the quality thresholds missed after the first
    optimiser pass, the wall crossing itself, HXT failing) with the wall remeshed
    differently (:data:`_WALL_HAUSDORFF_MM`, finer round the failed tetrahedra).
    Returns ``(fluid, labyrinth, bundle, implanted, result, shift, retries, gaps)``: ``bundle``
    without the fibres the fluid crosses, ``gaps`` the wall's opened gaps (:func:`_wall_for_mesh`)."""
    bundle0, walls_failed = bundle, []
    wall, gaps = _wall_for_mesh(cochlea, _WALL_HAUSDORFF_MM[0])
    for attempt in (0, 1):
        fluid, labyrinth = _labyrinth_fluid(cochlea, wall, config, model)
        bundle = bundle0
        if fluid is not None and bundle is not None:
            # the duct from the scala vestibuli to the vestibule can cross the most basal fibres
            bundle, left_out = fibres_clear_of(bundle, fluid)
            labyrinth["fibres_left_out_oc_fraction"] = bundle.metadata.get("left_out_in_fluid", [])
            if bundle.count == 0:  # a labyrinth across every fibre's central end: no fibres
                logger.warning("fibres: all %d cross the labyrinth's fluid; the model has none", len(left_out))
                bundle = None
        try:
            out = _volume_mesh(cochlea, implanted, config, model, model_path, wall if fluid is None else fluid)
            break
        except MeshingError as exc:
            if attempt == 1:
                raise
            # The one retry: a sliver HXT and Relocate3D leave on this triangulation (a
            # QualityError that says where: the wall remeshed finer round it), HXT failing or
            # the wall crossing itself: another triangulation of the wall.
            where = exc.where if isinstance(exc, QualityError) else np.zeros((0, 3))
            logger.info("the mesh failed (%s); meshing again with the wall remeshed%s", exc,
                        f", finer round {len(where)} tetrahedra" if len(where) else "")
            walls_failed.append({"hausdorff_mm": _WALL_HAUSDORFF_MM[0], "error": type(exc).__name__,
                                 "refined_round_tetrahedra": int(len(where))})
            wall, gaps = _wall_for_mesh(cochlea, _WALL_HAUSDORFF_MM[1], (wall, where) if len(where) else None)
    implanted, result, shift, retries = out
    retries = {**retries, "count": retries["count"] + len(walls_failed), "wall_remeshed_again": walls_failed}
    return fluid, labyrinth, bundle, implanted, result, shift, retries, gaps


def _labyrinth_fluid(cochlea, wall: TriSurface, config: GenerateConfig,
                     model) -> tuple[TriSurface | None, dict[str, Any]]:
    """The fluid body with the vestibule (``config.vestibule``), or None, and its record.

    The labyrinth is the shape model's: drawn with the patient's seed (the draw of
    ``ShapeModel.sample_inner_ear``, so the same as ``cimodel ssm sample --seed``), its
    mean otherwise, a fitted patient included (no labyrinth is fitted). The canals are cut
    ``config.canal_mm`` from either end (:func:`cimodel.anatomy.clip_labyrinth`), joined to
    the cochlea's remeshed ``wall``, and the boolean seams remeshed (:func:`remesh_surface`
    with ``fixed``; the wall's own triangles and the basal cap kept). One remeshing of the
    whole fluid at the wall's 0.005 mm would not do: the canals' cut discs and the seams are
    creases, which MMG then fills with slivers (mean ratio 0.000-0.07 on 4 ears).
    """
    if not config.vestibule:
        return None, {"included": False}
    if config.seed is not None:
        v = np.asarray(model.sample_inner_ear(config.seed).metadata["labyrinth_weights"], dtype=np.float64)
        source = f"drawn with the seed {config.seed}"
    else:
        v = np.zeros(model.labyrinth.n_modes)
        source = "the shape model's mean" + (" (no labyrinth is fitted)" if config.from_fit else "")
    parts = model.labyrinth.parts(cochlea, v)
    clipped = clip_labyrinth(dataclasses.replace(cochlea, lumen=wall), parts, float(config.canal_mm))
    fluid = remesh_surface(clipped, fixed=wall, size=0.25, min_size=0.06, hausdorff=0.03, min_quality=0.3,
                           regions=("basal_cap",), keep=("basal_cap",))
    return fluid, {"included": True, "canal_mm": float(config.canal_mm), "labyrinth_weights": v.tolist(),
                   "fibres_left_out_oc_fraction": [],
                   "source": source, "synthetic": True,
                   "fluid_volume_mm3": float(fluid.volume), "cochlea_volume_mm3": float(cochlea.lumen.volume)}


def _volume_mesh(cochlea, implanted, config: GenerateConfig, model, model_path, wall: TriSurface):
    """Mesh the implanted cochlea within ``wall`` (the fluid body's remeshed surface:
    :func:`_wall_for_mesh`, or :func:`_labyrinth_fluid`'s), moving the array out a little if
    its cut at the round window fails.

    Returns ``(implanted, result, shift, retries)``: the array as meshed (re-inserted if
    moved), the mesher's result, the depth change (mm, 0 or negative) and the record of the
    retries: every optimiser pass beyond the mesher's first and every cut again with the array
    moved (``summary.json["retries"]``, to which :func:`_mesh_within_wall` adds a wall
    remeshed again and :func:`build_model` the array's withdrawal from the wall,
    :func:`_insertion`; 0 when the first mesh meets the thresholds). A QualityError is
    raised to :func:`_mesh_within_wall`.
    """
    es = _electrode_surface(implanted)
    options = MeshingOptions(soup=SoupOptions(box_margin=config.box_margin_mm), thresholds=QualityThresholds(),
                             optimizers=_OPTIMIZERS)
    # The array leaves through the basal end of the duct; the mesher lets it through the
    # region named "round_window". The anatomical round window is the scala tympani half of
    # the basal cap; a thick array near the basilar partition can cross the cap just above
    # it, so the whole basal cap is opened for the cut.
    lumen_for_mesh = TriSurface(wall.points, wall.faces, {"round_window": wall.regions["basal_cap"]})
    depth0 = implanted.measures["depth_mm"]
    failed: list[dict[str, Any]] = []
    for shift in _DEPTH_SHIFTS_MM:
        if shift:
            # Move the array out by a few hundredths of a millimetre. A contact is 0.4 mm
            # long and its centre lies at least 0.3 mm inside the plane (placement's
            # CONTACT_CLEARANCE_MM; half a channel gap, about 0.7 mm, in the usual case), so
            # only a short-duct partial insertion moved by the last shift (0.12 mm) could
            # let a contact edge cross the plane, by at most 0.02 mm.
            logger.info("depth moved by %.2f mm", shift)
            implanted = insert_array(cochlea, config.electrode, depth_mm=depth0 + shift,
                                     insertion=config.insertion, model=model, model_path=model_path,
                                     wall_margin_mm=implanted.metadata["wall_margin_mm"],
                                     min_wall_margin_mm=implanted.metadata.get("min_wall_margin_mm"))
            es = _electrode_surface(implanted)
        try:
            result = mesh_model(ModelSurfaces(cochlea=lumen_for_mesh, electrode=es), options)
            break
        except RoundWindowPlaneError as exc:
            # a carrier triangle in the round-window plane after snapping, found before any
            # meshing: a slightly different array position cures it
            if shift == _DEPTH_SHIFTS_MM[-1]:
                raise
            logger.info("the array's cut failed (%s); retrying with the array moved", exc)
            failed.append({"depth_shift_mm": float(shift), "error": type(exc).__name__, "optimizers": []})
    done = list(result.report.optimizers_run)
    # the first optimiser pass is the normal path's (run only where HXT's mesh misses the
    # thresholds); every pass beyond it counts
    retries = {"count": len(failed) + sum(len(f["optimizers"]) for f in failed) + max(0, len(done) - 1),
               "remeshed_with_the_array_moved": failed, "optimizers": done}
    return implanted, result, shift, retries


def _label_contents(labyrinth: Mapping[str, Any]) -> dict[str, str]:
    """What the body labels hold, for materials.json (the label scheme of the README)."""
    fluid = "perilymph and endolymph of the cochlear duct (scalae tympani, media and vestibuli, one conductor)"
    if labyrinth.get("included"):
        fluid += (f", with the perilymph of the vestibule and of each semicircular canal's first "
                  f"{labyrinth['canal_mm']:g} mm from either end (synthetic labyrinth: {labyrinth['source']})")
    return {"bone": "temporal bone round the fluid, to the outer box", "cochlea": fluid,
            "silicone": "the array's carrier"}


def _materials(config: GenerateConfig, mesh):
    """The material table and the stimulation of the model (checked against its contacts)."""
    if config.materials in ("mangado2018", "literature"):
        materials = material_table(config.materials)
    else:
        materials = load_material_table(config.materials)
    present = sorted(int(name.split("_")[1]) for name in mesh.label_names.values() if name.startswith("contact_"))
    return materials, _stimulation(config.stimulation, present)


def _label_summary(mesh, report) -> dict[str, dict[str, Any]]:
    """Per label present in ``mesh``: id, tetrahedra, volume (mm³), the volume its surfaces
    enclose (mm³) and the difference (%)."""
    labels = {}
    vols = mesh.volumes
    for lid, name in sorted(mesh.label_names.items()):
        sel = mesh.labels == lid
        if sel.any():
            labels[name] = {"id": int(lid), "tetrahedra": int(sel.sum()), "volume_mm3": float(vols[sel].sum()),
                            "surface_volume_mm3": float(report.enclosed_volume.get(name, np.nan)),
                            "volume_error_pct": 100.0 * float(report.volume_error.get(name, np.nan))}
    return labels


def _summary(config: GenerateConfig, *, model, w, rejected, fit, anatomy, cochlea, implanted, shift,
             bundle, mesh, report, quality, materials, stimulation, timing, labyrinth,
             retries, gaps) -> dict[str, Any]:
    """The content of ``summary.json`` (see :func:`generate`); ``quality`` is the mesh's
    :func:`cimodel.volume.quality.quality_report`."""
    ins = implanted.measures
    traj_len, traj_turns = _trajectory_measures(implanted, cochlea)
    return {
        "version": __version__,
        "software": _software(),
        "synthetic": bool(model.metadata.get("synthetic", False)),
        "seed": config.seed,
        "mode_weights": np.asarray(w).tolist(),
        "draws_rejected": [{"mode_weights": list(rw), "reason": why} for rw, why in rejected],
        "model": model.metadata.get("name"),
        "config": config.as_dict(),
        "anatomy": {k: v for k, v in anatomy.as_dict().items()},
        "insertion": {**{k: ins[k] for k in INSERTION_KEYS}, "electrode": implanted.design.name,
                      "mode": config.insertion, "depth_adjusted_mm": float(shift),
                      "trajectory_length_mm": traj_len, "trajectory_turns": traj_turns,
                      "channels_inside": ins["channels_inside"],
                      "channels_outside": ins["channels_outside"],
                      "contact_to_modiolus_mm": ins["contact_to_modiolus_mm"],
                      "contact_to_modiolus_mm_mean": ins["contact_to_modiolus_mm_mean"],
                      "contacts_removed_with_cut": list(report.removed_contacts),
                      "channels_removed_with_cut": list(report.removed_channels)},
        "fibers": {"count": 0 if bundle is None else int(len(bundle.start)),
                   "compartments": int(config.compartments)},
        "mesh": {
            "nodes": int(len(mesh.points)),
            "tetrahedra": int(len(mesh.tets)),
            "labels": _label_summary(mesh, report),
            "quality": {"measure": "Q_tet, eq. 6 of Mangado et al.", "mean": quality.mean,
                        "std": quality.std, "min": quality.min, "p01": quality.p01},
            "intersections": 0 if report.intersections is None else int(len(report.intersections.pairs)),
            "surface_triangles": int(report.n_surface_triangles),
            "wall_gaps": {**gaps, "note": "sheets of the cochlea's wall closer than gap_mm (two turns, or the "
                          "two walls of the apical duct) moved apart along their normals before remeshing"},
        },
        "labyrinth": labyrinth,
        "materials": materials.name,
        "stimulation": stimulation.to_dict(),
        "fit": None if fit is None else {
            "folder": str(config.from_fit), "kind": fit.kind, "mean_residual_mm": fit.mean_residual_mm,
            "pose_model_to_image": np.asarray(fit.pose).tolist(),
            "kind_of_data": "ct" if "image" in fit.info else "surface",
            "note": "built in the shape model's frame; this pose maps it onto the fitted data (the files are "
                    "written in the frame of summary['frame'])"},
        "retries": retries,
        "timing_s": timing,
    }


def build_model(config: GenerateConfig, progress: Callable[[str], None] | None = None) -> GenerateResult:
    """Run every stage in memory (no files): patient, insertion, fibres, mesh, materials.

    Parameters
    ----------
    config : GenerateConfig
        The settings.
    progress : callable, optional
        Called with the name of each stage as it starts (``"shape model"``, ``"insertion"``,
        ``"fibres"``, ``"volume mesh"``, ``"materials"``).

    Returns
    -------
    GenerateResult
        Every stage's product and the summary (``timing_s`` in s per stage).
    """
    say = progress or (lambda stage: None)
    timing: dict[str, float] = {}
    t_all = time.perf_counter()

    say("shape model")
    t = time.perf_counter()
    model, model_path, w, rejected, fit = _shape_model(config)
    _check_labyrinth(config, model, model_path)
    cochlea = model.instance(w)
    anatomy = measure_cochlea(cochlea)
    timing["anatomy"] = time.perf_counter() - t

    say("insertion")
    t = time.perf_counter()
    implanted, withdrawn = _insertion(cochlea, config, model, model_path)
    timing["insertion"] = time.perf_counter() - t

    say("fibres")
    t = time.perf_counter()
    bundle = build_fibers(cochlea, FiberConfig(count=config.fibers, compartments=config.compartments)) \
        if config.fibers > 0 else None
    timing["fibers"] = time.perf_counter() - t

    say("volume mesh")
    t = time.perf_counter()
    fluid, labyrinth, bundle, implanted, result, shift, retries, gaps = _mesh_within_wall(
        cochlea, implanted, bundle, config, model, model_path)
    thinner = implanted.metadata.get("min_wall_margin_mm")
    retries = {**retries, "count": retries["count"] + int(withdrawn > 0) + int(thinner is not None),
               "array_withdrawn_from_the_wall_mm": withdrawn, "inserted_again_with_a_film_of_mm": thinner}
    mesh, report = result.mesh, result.report
    timing["mesh"] = time.perf_counter() - t

    say("materials")
    t = time.perf_counter()
    materials, stimulation = _materials(config, mesh)
    quality = quality_report(mesh)
    timing["materials"] = time.perf_counter() - t
    timing["total"] = time.perf_counter() - t_all

    summary = _summary(config, model=model, w=w, rejected=rejected, fit=fit, anatomy=anatomy,
                       cochlea=cochlea, implanted=implanted, shift=shift, bundle=bundle, mesh=mesh,
                       report=report, quality=quality, materials=materials, stimulation=stimulation,
                       timing=timing, labyrinth=labyrinth, retries=retries, gaps=gaps)
    return GenerateResult(cochlea=cochlea, implanted=implanted, fibers=bundle, soup=result.soup, mesh=mesh,
                          mesh_report=report,
                          materials=materials, stimulation=stimulation, summary=summary, fluid=fluid)


def generate(config: GenerateConfig, out: str | os.PathLike, *, pictures: bool = True,
             progress: Callable[[str], None] | None = None, force: bool = False) -> GenerateResult:
    """Build the model and write it to the folder ``out`` (see the module docstring).

    Every input is checked first (:func:`plan`, the command line's ``--dry-run``): a bad one,
    or a request that would not fit this machine (unless ``force``), fails before any work.
    """
    out = check_folder_target(out, name="out")  # a bad output path fails before the build
    plan(config, out, pictures=pictures, force=force)
    res = build_model(config, progress)
    say = progress or (lambda stage: None)
    say("export")
    t = time.perf_counter()
    frame = written_frame(config, res.summary)
    pose = np.asarray(frame["pose_model_to_written"], dtype=np.float64)
    moved = not np.array_equal(pose, np.eye(4))
    with staged_dir(out) as tmp:
        mesh = res.mesh.transformed(pose) if moved else res.mesh
        for fmt in config.formats:
            opts = {"msh_version": config.msh_version} if fmt == "msh" else {}
            write(tmp / FORMATS[fmt], mesh, format=fmt, materials=res.materials,
                  stimulation=res.stimulation, **opts)
        for name, surface in (("cochlea.stl", res.cochlea.lumen), ("fluid.stl", res.fluid),
                              ("electrode.stl", res.implanted.surface())):
            if surface is not None:
                write_surface(tmp / name, surface.transformed(pose) if moved else surface)
        if res.fibers is not None:
            fibers = res.fibers.transformed(pose) if moved else res.fibers
            write_fibers_vtp(tmp / "fibers.vtp", fibers)
            write_fibers_csv(tmp / "fibers.csv", fibers)
        write_materials_json(tmp / "materials.json", res.mesh, res.materials, res.stimulation,
                             contents=_label_contents(res.summary["labyrinth"]))
        summary = {**res.summary, "frame": frame}
        summary["timing_s"] = {**summary["timing_s"], "export": time.perf_counter() - t}
        if pictures:
            say("report")
            t2 = time.perf_counter()
            ear = patient_inner_ear(config, summary)
            if ear is not None:  # what the picture shows
                summary["report_inner_ear"] = {
                    "labyrinth_weights": list(ear.metadata["labyrinth_weights"]),
                    "labyrinth_draws_rejected": int(ear.metadata.get("labyrinth_draws_rejected", 0)),
                    "note": "the labyrinth of inner_ear.png (drawn for the report); " + (
                        "the volume model holds its vestibule and canal stubs (summary labyrinth)"
                        if res.fluid is not None else "the volume model holds the cochlea alone")}
            write_report(tmp, res, summary, ear=ear)
            summary["timing_s"]["report"] = time.perf_counter() - t2
        summary["timing_s"]["total"] = sum(v for k, v in summary["timing_s"].items() if k != "total")
        (tmp / "summary.json").write_text(dumps(summary, indent=2) + "\n", encoding="utf-8")
        if pictures:
            write_report_html(tmp, summary)
    return dataclasses.replace(res, summary=summary)


#: Per-unit costs of :func:`generate` (``cimodel generate`` of the mean patient, 2-core AMD EPYC,
#: 24 GiB, 2026-12-25, the wall remeshed and meshed in one pass): 9.7 s and 467 MB peak with no
#: fibres and one format, 28.7 s and 504 MB with 3,000 fibres of 50 nodes (6.3 ms and about
#: 12 kB per fibre, 0.13 ms per node); about 1.2 s for the pictures, 1.7 s for the vestibule's
#: fluid body (up to 5 s on other ears: its seams); 7 MB per mesh format and about 100 bytes
#: per fibre node on disk. The meshing child's own peak is part of the base.
_GENERATE_BASE_S, _GENERATE_BASE_MB = 10.0, 700.0
_PER_NODE_S, _PER_NODE_MB = 1.5e-4, 3e-4
_PICTURES_S, _VESTIBULE_S, _FORMAT_DISK_MB, _NODE_DISK_MB = 2.0, 5.0, 7.0, 1e-4


def estimate(config: GenerateConfig, *, pictures: bool = True) -> Estimate:
    """Memory, time and disk space :func:`generate` needs for ``config`` (scaled from the
    per-unit costs measured above; the mesh itself does not depend on the inputs' sizes)."""
    nodes = config.fibers * config.compartments
    seconds = _GENERATE_BASE_S + nodes * _PER_NODE_S + pictures * _PICTURES_S + config.vestibule * _VESTIBULE_S
    return Estimate(memory_mb=_GENERATE_BASE_MB + nodes * _PER_NODE_MB, seconds=seconds,
                    disk_mb=len(config.formats) * _FORMAT_DISK_MB + 1.0 + nodes * _NODE_DISK_MB,
                    basis=f"{config.fibers} fibres of {config.compartments} nodes, {len(config.formats)} formats")


def plan(config: GenerateConfig, out: str | os.PathLike | None = None, *, pictures: bool = True,
         force: bool = False) -> Estimate:
    """Check a :func:`generate` request without building anything (``--dry-run``).

    Checks the output folder, the fit, the shape model and the patient's weights, the
    electrode design and the depth against it, the materials table, and that the estimated
    memory and disk space fit this machine (:func:`cimodel._resources.check_fits`).

    Returns
    -------
    Estimate
        What the build needs.

    Raises
    ------
    ConfigError
        The first invalid input, named; :class:`~cimodel.errors.ResourceError` if the request
        would not fit (unless ``force``).
    """
    if out is not None:
        out = check_folder_target(out, name="out")
    if not isinstance(config, GenerateConfig):
        raise ConfigError(f"config: expected a GenerateConfig, got {type(config).__name__}")
    model, model_path, fit = _model_and_fit(config)
    model.check_weights(fit.weights if fit is not None else config.weights or ())
    _check_labyrinth(config, model, model_path)
    design = load_design(config.electrode)
    if design.n_channels > MAX_CHANNELS:
        raise ConfigError(f"electrode: {design.name} has {design.n_channels} channels; the volume model "
                          f"labels at most {MAX_CHANNELS}")
    if config.depth_mm is not None and config.depth_mm > design.length_mm:
        raise ConfigError(f"depth_mm: expected a depth in (0, {design.length_mm:g}] mm (the "
                          f"{design.name}'s length), got {config.depth_mm!r}")
    if config.contacts_out is not None and config.contacts_out >= design.n_channels:
        raise ConfigError(f"contacts_out: expected fewer than the {design.name}'s {design.n_channels} "
                          f"channels, got {config.contacts_out}")
    if config.materials in ("mangado2018", "literature"):
        material_table(config.materials)
    else:
        load_material_table(config.materials)
    est = estimate(config, pictures=pictures)
    check_fits(est, what="generate", out=out, force=force)
    return est


def _check_labyrinth(config: GenerateConfig, model, model_path) -> None:
    if config.vestibule and not model.has_labyrinth:
        raise ConfigError(f"vestibule: the shape model {str(model_path)!r} has no labyrinth (built with "
                          "--no-labyrinth, or from cochlea surfaces); expected a model with one, or "
                          "vestibule = false")


def written_frame(config: GenerateConfig, summary: Mapping[str, Any]) -> dict[str, Any]:
    """The frame the files of :func:`generate` are written in (``summary.json["frame"]``):
    its name, the 4×4 pose from the model's frame to it, and its convention."""
    fit = summary.get("fit")
    name = config.frame or ("image" if fit is not None else "model")
    if name == "model" or fit is None:
        return {"name": "model", "pose_model_to_written": np.eye(4).tolist(),
                "convention": "the shape model's frame (the cochlea's: z along the modiolar axis)"}
    pose = np.asarray(fit["pose_model_to_image"], dtype=np.float64)
    ct = fit.get("kind_of_data") == "ct"
    return {"name": "image", "pose_model_to_written": pose.tolist(),
            "mirrored": bool(np.linalg.det(pose[:3, :3]) < 0),
            "convention": ("the CT's physical coordinates, LPS (ITK, DICOM): load the files as LPS in 3D Slicer"
                           if ct else "the fitted surface file's own coordinates")}


def patient_inner_ear(config: GenerateConfig, summary: Mapping[str, Any]):
    """The patient's inner ear from the shape model, for the report's picture, or None.

    A seeded patient gets ``model.sample_inner_ear(seed)`` (the same cochlea as the model's,
    a labyrinth drawn for it); given weights (or none: the mean), ``model.inner_ear`` with the
    labyrinth's mean. None for a fitted patient (no labyrinth is fitted yet), a model without a
    labyrinth, or a labyrinth that does not join this cochlea (logged).
    """
    if config.from_fit is not None:
        return None
    model = default_model() if config.model is None else load_shape_model(config.model)
    if not model.has_labyrinth:
        return None
    try:
        if config.seed is not None:
            return model.sample_inner_ear(config.seed)
        return model.inner_ear(summary["mode_weights"])
    except GeometryError as exc:
        logger.warning("no inner-ear picture: the labyrinth does not join this cochlea (%s)", exc)
        return None


def summary_or_error(config: GenerateConfig) -> tuple[dict[str, Any] | None, str | None]:
    """Build a model in memory and return ``(summary, None)``, or ``(None, error)`` for a
    cimodel error (for runs over many patients in worker processes)."""
    try:
        return dict(build_model(config).summary), None
    except CimodelError as exc:
        return None, f"{type(exc).__name__}: {exc}"
