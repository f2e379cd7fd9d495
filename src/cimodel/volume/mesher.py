"""Volume meshing of the implanted-cochlea surface soup with gmsh (HXT).

One conforming tetrahedral mesh with a label per body (Mangado et al. 2018, section 2.4:
"the empty space inside the triangular mesh is filled in, creating new volumetric
elements"; section 2.4.1: "a label is automatically created for each body of the final
tetrahedral mesh").

The route: every interface of the soup (:func:`~cimodel.volume.surfaces.build_surface_soup`)
becomes one discrete gmsh surface, shared by the two bodies it separates, so the interfaces
conform by construction. Each body is a geo volume bounded by surface loops of those
discrete surfaces (one loop per shell; the first is the outer one). gmsh's HXT algorithm
fills them, single-threaded, with the default optimiser on, in a fresh process (HXT's
result depends on the memory layout of the process that runs it; a fresh process makes it
bit-reproducible). The input
triangles are kept as they are, so they set the element size near every surface; inside,
the size grows towards ``bone_size`` (HXT grading, optionally a size field).

Quality is checked against :class:`QualityThresholds`; if it is not met, the optimisers of
``MeshingOptions.optimizers`` run in turn (gmsh ``Relocate3D``, the default tetrahedral
optimiser, ``Netgen``) until it is, or :class:`~cimodel.errors.MeshingError` is raised.
The pipeline remeshes the cochlea's wall first (:func:`~cimodel.volume.remesh.remesh_surface`),
on which HXT alone meets the thresholds, and allows one pass (``Relocate3D``).
The quality measure is the one the thresholds name: by default the edge-based shape measure
:math:`6\\sqrt{2}\\,V / l_\\text{rms}^3` (1 for the regular tetrahedron, 0 when degenerate,
:func:`~cimodel.geometry.quality.tet_volume_length_ratio`), or eq. 6.

References
----------
.. [1] L. Mangado et al., "Automatic model generation framework for computational
   simulation of cochlear implantation", Ann. Biomed. Eng. 46 (2018), section 2.4.
.. [2] C. Marot, J. Pellerin, J.-F. Remacle, "One machine, one minute, three billion
   tetrahedra", Int. J. Numer. Meth. Eng. 117 (2019) (HXT).
"""

from __future__ import annotations

import ctypes
import logging
import os
import pickle
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

try:
    import resource
except ImportError:  # pragma: no cover - not a Unix
    resource = None

from .._validation import check_positive, check_range
from ..errors import ConfigError, MeshingError, QualityError
from ..geometry.gmsh_session import gmsh_session
from ..geometry.quality import (
    MEASURE_FORMULAS,
    QualityStats,
    QualityThresholds,
    tet_volumes,
)
from ..geometry.tetmesh import TetMesh
from .surfaces import (
    OUTSIDE,
    IntersectionReport,
    ModelSurfaces,
    SoupOptions,
    SurfaceSoup,
    build_surface_soup,
)

__all__ = [
    "QualityThresholds",
    "MeshingOptions",
    "QualityStats",
    "MeshReport",
    "MeshResult",
    "mesh_model",
    "mesh_soup",
    "QUALITY_MEASURE",
]

logger = logging.getLogger(__name__)

#: Formula of the volume mesher's default tetrahedron quality measure.
QUALITY_MEASURE = MEASURE_FORMULAS["volume_length"]

_OPTIMIZERS = ("Relocate3D", "", "Netgen", "HighOrder", "Laplace2D")


def _default_thresholds() -> QualityThresholds:
    return QualityThresholds(measure="volume_length")


@dataclass(frozen=True)
class MeshingOptions:
    """Options of :func:`mesh_model` / :func:`mesh_soup`.

    Parameters
    ----------
    soup : SoupOptions
        Bone box (margin, far-bone size ``bone_size``, also the largest tetrahedron size),
        round-window cut and checks.
    grading : float, optional
        If set, a size field ``h(x) = min(bone_size, near_size + grading * dist(x))`` with
        ``dist`` the distance to the inner surfaces (every interface but the box). Default
        None: HXT grades from the surface triangles by itself, which the tests show is
        enough.
    near_size : float, mm
        Size at the inner surfaces for ``grading`` (default 0.15 mm).
    contact_size : float, mm, optional
        If set, the size within ``2 * contact_size`` of the contact surfaces is at most
        this (a Threshold field). The contact triangles already bound the size there.
    thresholds : QualityThresholds
        Quality to reach, and the tetrahedron measure it bounds (used for the checks and
        the report). Default: the paper's limits (mean 0.8, min 0.1, p01 0.4) on the
        edge-based measure :data:`QUALITY_MEASURE`, which is stricter than eq. 6 (see the
        notes of :func:`mesh_soup`); ``QualityThresholds()`` bounds eq. 6, as the pipeline does.
    optimizers : tuple of str
        gmsh optimisers tried in turn until the thresholds are met (default
        ``("Relocate3D", "", "Netgen")``; ``""`` is gmsh's default tetrahedral optimiser;
        Netgen is the most effective and costs tens of seconds on a full model).
    volume_tolerance : float
        Largest accepted relative difference between the volume of a label's tetrahedra
        and the volume enclosed by its surfaces (default 0.01).
    isolate : bool
        Run gmsh in a fresh process (default), so that the same soup gives the same mesh
        whatever the calling process did before (see :func:`_fill_isolated`). False meshes
        in this process (no process start, but the mesh may differ between processes).
    """

    soup: SoupOptions = field(default_factory=SoupOptions)
    grading: float | None = None
    near_size: float = 0.15
    contact_size: float | None = None
    thresholds: QualityThresholds = field(default_factory=_default_thresholds)
    optimizers: tuple[str, ...] = ("Relocate3D", "", "Netgen")
    volume_tolerance: float = 0.01
    isolate: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.soup, SoupOptions):
            raise ConfigError(f"soup: expected SoupOptions, got {type(self.soup).__name__}")
        if not isinstance(self.thresholds, QualityThresholds):
            raise ConfigError(
                f"thresholds: expected QualityThresholds, got {type(self.thresholds).__name__}"
            )
        if self.grading is not None:
            check_positive(self.grading, "grading")
        check_positive(self.near_size, "near_size", unit="mm")
        if self.contact_size is not None:
            check_positive(self.contact_size, "contact_size", unit="mm")
        opts = tuple(self.optimizers)
        unknown = [o for o in opts if o not in _OPTIMIZERS]
        if unknown:
            raise ConfigError(f"optimizers: expected names from {list(_OPTIMIZERS)}, got {unknown}")
        object.__setattr__(self, "optimizers", opts)
        check_range(self.volume_tolerance, "volume_tolerance", 0.0, 1.0)

    @property
    def quality_function(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """The tetrahedron quality measure the thresholds bound."""
        return self.thresholds.function

    @property
    def quality_name(self) -> str:
        """Formula of the quality measure in use."""
        return self.thresholds.formula


@dataclass(frozen=True)
class MeshReport:
    """What :func:`mesh_soup` measured.

    Attributes
    ----------
    label_tets : Mapping[str, int]
        Number of tetrahedra per label name.
    label_volume : Mapping[str, float]
        Volume (mm³) of each label's tetrahedra.
    enclosed_volume : Mapping[str, float]
        Volume (mm³) enclosed by each label's surfaces (signed patch volumes).
    volume_error : Mapping[str, float]
        ``|label_volume / enclosed_volume - 1|`` per label.
    quality : QualityStats
        All tetrahedra.
    label_quality : Mapping[str, QualityStats]
        Per label.
    quality_measure : str
        Formula of the measure the thresholds bound (``QualityThresholds.formula``:
        :data:`QUALITY_MEASURE` by default, ``"Q_tet (eq. 6)"`` in the pipeline).
    optimizers_run : tuple of str
        Extra optimisation passes that were needed (empty if the first mesh was good).
    intersections : IntersectionReport or None
        The pre-meshing intersection check of the soup.
    removed_contacts, removed_channels : tuple of int
        Contacts removed by the round-window cut, and channels left without a contact.
    n_surface_triangles : int
        Triangles of the soup.
    timings : Mapping[str, float]
        Wall-clock seconds per stage.
    """

    label_tets: Mapping[str, int]
    label_volume: Mapping[str, float]
    enclosed_volume: Mapping[str, float]
    volume_error: Mapping[str, float]
    quality: QualityStats
    label_quality: Mapping[str, QualityStats]
    quality_measure: str
    optimizers_run: tuple[str, ...]
    intersections: IntersectionReport | None
    removed_contacts: tuple[int, ...]
    removed_channels: tuple[int, ...]
    n_surface_triangles: int
    timings: Mapping[str, float]

    def summary(self) -> str:
        """A few lines for a log or a console."""
        lines = [
            f"{sum(self.label_tets.values())} tets, quality ({self.quality_measure}) "
            f"{self.quality}, {self.timings.get('total', float('nan')):.1f} s",
        ]
        for name, n in self.label_tets.items():
            lines.append(
                f"  {name:<11} {n:>7} tets  {self.label_volume[name]:10.4f} mm3  "
                f"err {100 * self.volume_error[name]:.3f} %  q {self.label_quality[name]}"
            )
        if self.removed_contacts:
            lines.append(f"  removed contacts {list(self.removed_contacts)}")
        return "\n".join(lines)


@dataclass(frozen=True)
class MeshResult:
    """A labelled tetrahedral mesh, its report and the surface soup it was built from.

    Attributes
    ----------
    mesh : TetMesh
        Labels and their names from the soup (:attr:`SurfaceSoup.label_names`); only
        labels present are named.
    report : MeshReport
    soup : SurfaceSoup
        The surfaces (interfaces) of the model; its triangles are faces of the mesh.
    """

    mesh: TetMesh
    report: MeshReport
    soup: SurfaceSoup


# --------------------------------------------------------------------------------------
def _shells(soup: SurfaceSoup, patches: dict, inst: int) -> list[list[int]]:
    """Patch tags of every shell bounding body ``inst``, the outer shell first."""
    mine = [tag for tag, (key, _) in patches.items() if inst in key]
    verts = {tag: np.unique(soup.faces[patches[tag][1]]) for tag in mine}
    parent = {t: t for t in mine}

    def find(t: int) -> int:
        while parent[t] != t:
            parent[t] = parent[parent[t]]
            t = parent[t]
        return t

    for i, a in enumerate(mine):
        for b in mine[i + 1 :]:
            if find(a) != find(b) and np.intersect1d(verts[a], verts[b]).size:
                parent[find(b)] = find(a)
    groups: dict[int, list[int]] = {}
    for t in mine:
        groups.setdefault(find(t), []).append(t)
    vols = soup.face_signed_volumes()
    shells = []
    for tags in groups.values():
        v = 0.0
        for t in tags:
            idx = patches[t][1]
            v += (
                vols[idx][soup.sides[idx, 0] == inst].sum()
                - vols[idx][soup.sides[idx, 1] == inst].sum()
            )
        shells.append((v, sorted(tags)))
    shells.sort(key=lambda s: -s[0])
    if shells[0][0] <= 0 or any(v >= 0 for v, _ in shells[1:]):
        raise MeshingError(
            f"body {inst}: expected one outer shell and inward holes, got shell volumes "
            f"{[round(v, 6) for v, _ in shells]}"
        )
    return [tags for _, tags in shells]


def _read_tets(gmsh, volume_tags: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    node_tags, coord, _ = gmsh.model.mesh.getNodes()
    node_tags = np.asarray(node_tags, dtype=np.int64)
    order = np.argsort(node_tags)
    node_tags = node_tags[order]
    coord = np.asarray(coord, dtype=np.float64).reshape(-1, 3)[order]
    lookup = np.full(int(node_tags.max()) + 1, -1, dtype=np.int64)
    lookup[node_tags] = np.arange(len(node_tags))
    tets, owner = [], []
    for vt in volume_tags:
        _, nt = gmsh.model.mesh.getElementsByType(4, vt)
        t = lookup[np.asarray(nt, dtype=np.int64).reshape(-1, 4)]
        tets.append(t)
        owner.append(np.full(len(t), vt, dtype=np.int64))
    tets_a = np.concatenate(tets) if tets else np.zeros((0, 4), np.int64)
    owner_a = np.concatenate(owner) if owner else np.zeros(0, np.int64)
    return coord, tets_a, owner_a


def _set_size_fields(gmsh, opt: MeshingOptions, inner_tags: list[int], contact_tags: list[int]):
    fields = []
    f = gmsh.model.mesh.field
    if opt.grading is not None:
        dist = f.add("Distance")
        f.setNumbers(dist, "SurfacesList", inner_tags)
        ev = f.add("MathEval")
        f.setString(
            ev,
            "F",
            f"min({opt.soup.bone_size}, {opt.near_size} + {opt.grading} * F{dist})",
        )
        fields.append(ev)
    if opt.contact_size is not None and contact_tags:
        dist = f.add("Distance")
        f.setNumbers(dist, "SurfacesList", contact_tags)
        th = f.add("Threshold")
        f.setNumber(th, "InField", dist)
        f.setNumber(th, "SizeMin", opt.contact_size)
        f.setNumber(th, "SizeMax", opt.soup.bone_size)
        f.setNumber(th, "DistMin", 2.0 * opt.contact_size)
        f.setNumber(th, "DistMax", 2.0 * opt.contact_size + opt.soup.bone_size)
        fields.append(th)
    if fields:
        mn = f.add("Min")
        f.setNumbers(mn, "FieldsList", fields)
        f.setAsBackgroundMesh(mn)


def fill_volumes(task: Mapping) -> dict:
    """Fill the bodies of a surface soup with HXT tetrahedra, in this process.

    ``task``: ``points`` (n, 3), ``patches`` {tag: (key, oriented faces (k, 3))},
    ``shells`` {instance: [[tags], ...]}, ``instances``, ``options`` (MeshingOptions).
    Returns the nodes, tetrahedra, owner volume of each, the optimiser passes run, the
    timings and the gmsh version.
    """
    import gmsh as _gmsh_module

    opt = task["options"]
    points_in = task["points"]
    patches = task["patches"]
    shells = task["shells"]
    instances = task["instances"]
    qfun = opt.quality_function
    passes: list[str] = []
    timings: dict[str, float] = {}
    with gmsh_session("cimodel_volume", foreign=False) as (gmsh, set_option):
        t0 = time.perf_counter()
        owned = np.zeros(len(points_in), dtype=bool)
        for tag, (_key, f) in patches.items():
            gmsh.model.addDiscreteEntity(2, tag)
            nodes = np.unique(f)
            new = nodes[~owned[nodes]]
            owned[new] = True
            if len(new):
                gmsh.model.mesh.addNodes(
                    2, tag, (new + 1).tolist(), points_in[new].ravel().tolist()
                )
            gmsh.model.mesh.addElementsByType(tag, 2, [], (f + 1).ravel().tolist())
        geo = gmsh.model.geo
        for inst in instances:
            loops = [geo.addSurfaceLoop(tags) for tags in shells[inst]]
            geo.addVolume(loops, inst)
        geo.synchronize()
        set_option("Mesh.Algorithm3D", 10)
        set_option("Mesh.Optimize", 1)
        set_option("Mesh.MeshSizeMax", opt.soup.bone_size)
        set_option("Mesh.MeshSizeFromPoints", 0)
        set_option("Mesh.MeshSizeFromCurvature", 0)
        set_option("Mesh.MeshSizeExtendFromBoundary", 1)
        inner = [t for t, (key, _) in patches.items() if OUTSIDE not in key]
        contacts = [t for t, (key, _) in patches.items() if key[0] >= 100]
        _set_size_fields(gmsh, opt, inner, contacts)
        timings["gmsh_build"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        try:
            gmsh.model.mesh.generate(3)
        except Exception as exc:  # gmsh raises a bare Exception with its log line
            raise MeshingError(f"gmsh volume meshing failed: {exc}") from exc
        timings["generate"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        points, tets, owner = _read_tets(gmsh, instances)
        stats = _stats(points, tets, qfun)
        timings["read_check"] = time.perf_counter() - t0
        logger.info("HXT mesh: %d tets, quality %s", len(tets), stats)
        for method in opt.optimizers:
            if stats.meets(opt.thresholds):
                break
            t0 = time.perf_counter()
            gmsh.model.mesh.optimize(method)
            passes.append(method or "default")
            points, tets, owner = _read_tets(gmsh, instances)
            stats = _stats(points, tets, qfun)
            timings[f"optimize_{method or 'default'}"] = time.perf_counter() - t0
            logger.info("after optimize(%r): quality %s", method, stats)
    return {"points": points, "tets": tets, "owner": owner, "passes": passes, "timings": timings,
            "gmsh_version": getattr(_gmsh_module, "__version__", "?")}


#: The meshing child's soft stack limit: 64 MiB, finite (see :func:`_child_process_state`) and
#: above the 16 MiB below which gmsh raises the limit itself.
_CHILD_STACK_BYTES = 64 << 20


def _child_process_state() -> None:
    """In the meshing child, before exec: the same address-space layout in every run (Linux).

    Two settings decide where the child's allocations land, and with them HXT's
    pointer-dependent choices:

    * address-space randomisation, turned off (personality ``ADDR_NO_RANDOMIZE``);
    * the stack limit, set to a finite :data:`_CHILD_STACK_BYTES`. gmsh raises the soft
      stack limit of every process that initialises it to the hard limit, usually
      unlimited, and children inherit it; with an unlimited stack limit Linux lays memory
      maps out bottom-up (the legacy layout) instead of top-down. A batch worker that had
      built an electrode mesh (gmsh initialised) therefore started its meshing child in the
      other layout than a process with a warm electrode cache, and in that layout the same
      task gave meshes differing by one to a few nodes from run to run (measured: 49,480,
      49,481 and 49,482 nodes for one task; 49,558 in every run with the finite limit).

    Either is skipped where the system does not permit it.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        cur = libc.personality(0xFFFFFFFF)
        if cur != -1:
            libc.personality(cur | 0x0040000)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    if resource is None:  # pragma: no cover - not a Unix
        return
    try:
        _soft, hard = resource.getrlimit(resource.RLIMIT_STACK)
        want = _CHILD_STACK_BYTES if hard == resource.RLIM_INFINITY else min(_CHILD_STACK_BYTES, hard)
        resource.setrlimit(resource.RLIMIT_STACK, (want, hard))
    except (OSError, ValueError):  # pragma: no cover - not permitted
        pass


#: The meshing child's program (``python -B -c _CHILD TASK RESULT NO_CACHE``): the installed
#: libraries first, with their bytecode; then cimodel, compiled from source every time.
_CHILD = ("import sys, pickle, numpy, gmsh\n"
          "sys.pycache_prefix = sys.argv.pop()\n"
          "from cimodel.volume._fill_process import _main\n"
          "sys.exit(_main(sys.argv[1], sys.argv[2]))\n")


def _fill_isolated(task: Mapping) -> dict:
    """:func:`fill_volumes` in a fresh Python process with a minimal environment.

    gmsh's HXT depends on where its objects lie in memory (the same input meshed in two
    processes whose heaps differ gives meshes that differ in a few hundred tetrahedra), so
    a mesh made inside a long-lived process depends on what the process did before. A
    fresh process that only reads the task and meshes it has the same heap every time:
    the same soup gives the same mesh, bit for bit, in a CLI run, a worker process or a
    Dask worker. (The soup itself is made identical across processes by rounding its
    coordinates, see :func:`~cimodel.volume.surfaces.build_surface_soup`.)

    "The same heap every time" includes the imports: a child that compiles a module from
    source allocates differently from one that reads its cached bytecode, and that alone
    changed a mesh (48,209 against 48,337 nodes, the same task). Whether bytecode exists
    depends on the environment (``PYTHONDONTWRITEBYTECODE``, a fresh checkout, an earlier
    child having written it), so the child writes none (``-B``) and, once numpy and gmsh
    are imported, ignores every bytecode cache (``sys.pycache_prefix`` set to a directory
    that does not exist): it always compiles cimodel's own modules from the same sources.
    numpy's, gmsh's and the standard library's bytecode is what their installation (or
    the calling process, which imported them first) wrote, and the child never changes it.
    Compiling only cimodel's modules costs about 0.05 s; compiling everything cost 0.45-0.7 s.

    "The same heap" also needs the same memory layout, whatever the calling process did:
    :func:`_child_process_state` turns address randomisation off and gives the child a
    finite stack limit (gmsh had raised the caller's to unlimited if the caller had ever
    initialised it, which switches Linux to its bottom-up layout).
    """
    env = {"PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1", "LC_ALL": "C"}
    for k in ("PATH", "LD_LIBRARY_PATH", "PYTHONPATH"):
        if k in os.environ:
            env[k] = os.environ[k]
    try:
        payload = pickle.dumps(dict(task), protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        logger.warning("meshing in this process: the options cannot be sent to another (%s)", exc)
        return fill_volumes(task)
    with tempfile.TemporaryDirectory(prefix="cimodel-fill-") as tmp:
        src, dst = os.path.join(tmp, "task.pkl"), os.path.join(tmp, "result.pkl")
        with open(src, "wb") as fh:
            fh.write(payload)
        no_cache = os.path.join(tmp, "no-bytecode")  # never created: cimodel's imports compile
        proc = subprocess.run([sys.executable, "-B", "-c", _CHILD, src, dst, no_cache],
                              env=env, capture_output=True, text=True, cwd=tmp,
                              preexec_fn=_child_process_state)
        if proc.returncode != 0 or not os.path.exists(dst):
            tail = (proc.stderr or "").strip().splitlines()[-3:]
            raise MeshingError(f"the meshing process failed (exit {proc.returncode}): {' | '.join(tail)}")
        with open(dst, "rb") as fh:
            out = pickle.load(fh)
    if isinstance(out, BaseException):
        raise out
    return out


@dataclass(frozen=True)
class _LabelMeasures:
    """Per-label counts, volumes and quality of a labelled mesh, keyed by label name.

    Attributes
    ----------
    tets : dict of str to int
        Number of tetrahedra.
    volume : dict of str to float
        Volume of the label's tetrahedra, mm³.
    enclosed : dict of str to float
        Volume enclosed by the label's surfaces, mm³.
    error : dict of str to float
        ``|volume / enclosed - 1|``.
    quality : dict of str to QualityStats
        Quality of the label's tetrahedra.
    """

    tets: dict[str, int]
    volume: dict[str, float]
    enclosed: dict[str, float]
    error: dict[str, float]
    quality: dict[str, QualityStats]


def _meshing_task(soup: SurfaceSoup, opt: MeshingOptions) -> dict:
    """The task for :func:`fill_volumes`: one oriented discrete patch per interface.

    Parameters
    ----------
    soup : SurfaceSoup
    opt : MeshingOptions

    Returns
    -------
    dict
        ``points`` (n, 3) float, mm; ``patches`` {tag: (key, faces (k, 3) int)}, every
        patch oriented from body ``key[0]`` to ``key[1]``, tags from 1 in the order of the
        sorted keys; ``shells`` {instance: [[tags], ...]}, the outer shell first;
        ``instances`` (list of int); ``options``.
    """
    raw = soup.patches()
    # patch tag -> (key, face indices); faces oriented so the normal goes key[0] -> key[1]
    patches = {i + 1: (key, idx) for i, (key, idx) in enumerate(sorted(raw.items()))}
    instances = soup.instances
    shells = {inst: _shells(soup, patches, inst) for inst in instances}
    patch_faces = {}
    for tag, (key, idx) in patches.items():
        f = soup.faces[idx].copy()
        flip = soup.sides[idx, 0] != key[0]
        f[flip] = f[flip][:, ::-1]
        patch_faces[tag] = (key, f)
    return {"points": soup.points, "patches": patch_faces, "shells": shells,
            "instances": list(instances), "options": opt}


def _labelled_mesh(
    soup: SurfaceSoup,
    points: np.ndarray,
    tets: np.ndarray,
    owner: np.ndarray,
) -> TetMesh:
    """The labelled tetrahedral mesh from the mesher's output.

    Tetrahedra are reoriented to positive volume and unused nodes dropped.

    Parameters
    ----------
    soup : SurfaceSoup
        Body instances, their labels and label names.
    points : (n, 3) float, mm
        Mesh nodes.
    tets : (t, 4) int
        Tetrahedra; reoriented in place.
    owner : (t,) int
        Body instance (gmsh volume tag) of every tetrahedron.

    Returns
    -------
    TetMesh
        Labels from ``soup.body_label``, names of the labels present; its
        :meth:`~cimodel.geometry.tetmesh.TetMesh.element_quality` gives the quality.

    Raises
    ------
    MeshingError
        If a body of the soup got no tetrahedra.
    """
    # positive orientation (TetMesh convention)
    vol = tet_volumes(points, tets)
    neg = vol < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    used = np.zeros(len(points), dtype=bool)
    used[tets.ravel()] = True
    remap = np.cumsum(used) - 1
    points, tets = points[used], remap[tets]
    labels = (
        np.asarray([soup.body_label[int(i)] for i in owner], dtype=np.int32)
        if len(owner)
        else np.zeros(0, np.int32)
    )
    empty = [inst for inst in soup.instances if not np.any(owner == inst)]
    if empty:
        raise MeshingError(f"gmsh produced no tetrahedra for bodies {empty}")
    present = sorted(set(labels.tolist()))
    return TetMesh(points, tets, labels, {k: soup.label_names[k] for k in present})


def _label_measures(mesh: TetMesh, soup: SurfaceSoup, q: np.ndarray) -> _LabelMeasures:
    """Count, volume, volume error and quality of every label of ``mesh``.

    Parameters
    ----------
    mesh : TetMesh
    soup : SurfaceSoup
        Its surfaces give the enclosed volumes.
    q : (t,) float
        Quality of every tetrahedron of ``mesh``.

    Returns
    -------
    _LabelMeasures
        In the order of the labels present, ascending.
    """
    vols = mesh.volumes
    enclosed = soup.label_volumes()
    label_tets, label_volume, enclosed_volume, volume_error, label_quality = {}, {}, {}, {}, {}
    for lab in sorted(set(mesh.labels.tolist())):
        name = mesh.label_names[lab]
        sel = mesh.labels == lab
        label_tets[name] = int(sel.sum())
        label_volume[name] = float(vols[sel].sum())
        enclosed_volume[name] = float(enclosed[lab])
        volume_error[name] = abs(label_volume[name] / enclosed_volume[name] - 1.0)
        label_quality[name] = QualityStats.of(q[sel])
    return _LabelMeasures(label_tets, label_volume, enclosed_volume, volume_error, label_quality)


#: Most tetrahedra a QualityError locates (its ``where``).
_WORST_REPORTED = 50


def _check_mesh(report: MeshReport, opt: MeshingOptions, mesh: TetMesh, q: np.ndarray) -> None:
    """The label volumes and the quality thresholds (``q``, of ``mesh``'s tetrahedra).

    Raises
    ------
    MeshingError
        If a label's tetrahedra miss its enclosed volume by more than
        ``opt.volume_tolerance``.
    QualityError
        If the quality misses ``opt.thresholds``.
    """
    bad_vol = {
        k: round(100 * v, 3) for k, v in report.volume_error.items() if v > opt.volume_tolerance
    }
    if bad_vol:
        raise MeshingError(
            f"label volumes (tets vs. enclosed by the surfaces) differ by more than "
            f"{100 * opt.volume_tolerance} %: {bad_vol} % (a region was assigned wrongly)"
        )
    if not report.quality.meets(opt.thresholds):
        t = opt.thresholds
        order = np.argsort(q, kind="stable")[:_WORST_REPORTED]
        if q[order[0]] < t.min:
            order = order[q[order] < t.min]
        where = mesh.points[mesh.tets[order]].mean(axis=1)
        raise QualityError(
            f"tetrahedron quality ({opt.quality_name}) {report.quality} misses the thresholds "
            f"mean >= {t.mean}, min >= {t.min}, p01 >= {t.p01} after the optimisers "
            f"{list(report.optimizers_run)}; refine or remesh the input surfaces (the surface "
            "triangles are kept, so their quality bounds the tetrahedra at the surfaces)",
            where=where,
        )


def mesh_soup(soup: SurfaceSoup, options: MeshingOptions | None = None) -> MeshResult:
    """Fill a surface soup with labelled tetrahedra.

    Parameters
    ----------
    soup : SurfaceSoup
        From :func:`~cimodel.volume.surfaces.build_surface_soup`.
    options : MeshingOptions, optional

    Returns
    -------
    MeshResult

    Raises
    ------
    MeshingError
        If gmsh fails, a body gets no tetrahedra, a label's tetrahedra miss its enclosed
        volume by more than ``volume_tolerance``, or the quality thresholds are not met
        after every optimiser.

    Notes
    -----
    The surface triangles are kept exactly (they are faces of the mesh), so interfaces
    conform and every label fills the volume inside its surfaces. gmsh runs with one
    thread in a fresh process (``options.isolate``): the same soup gives the same mesh, bit
    for bit, whatever process calls this.

    Measured on the synthetic model of the tests (15 bodies, 46k surface triangles, about
    400k tetrahedra, 2 cores): HXT with the default optimiser takes 2-4 s and gives
    eq. 6 quality mean 0.83, min 0.36, p01 0.44, which the edge measure
    :data:`QUALITY_MEASURE` rates mean 0.72, min 0.19, p01 0.35; ``Relocate3D`` (+3 s)
    lifts that to 0.74 / 0.24 / 0.38; only ``Netgen`` (+20-50 s) reaches the mean of 0.8.
    """
    if not isinstance(soup, SurfaceSoup):
        raise ConfigError(f"soup: expected a SurfaceSoup, got {type(soup).__name__}")
    opt = MeshingOptions() if options is None else options
    if not isinstance(opt, MeshingOptions):
        raise ConfigError(f"options: expected MeshingOptions, got {type(opt).__name__}")
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    task = _meshing_task(soup, opt)
    out = _fill_isolated(task) if opt.isolate else fill_volumes(task)
    passes, gmsh_version = out["passes"], out["gmsh_version"]
    timings.update(out["timings"])

    t0 = time.perf_counter()
    mesh = _labelled_mesh(soup, out["points"], out["tets"], out["owner"])
    q = mesh.element_quality(opt.thresholds.measure)
    lm = _label_measures(mesh, soup, q)
    timings["finish"] = time.perf_counter() - t0
    timings["total"] = (
        time.perf_counter() - t_start + sum(v for k, v in soup.timings.items() if k == "total")
    )
    report = MeshReport(
        label_tets=MappingProxyType(lm.tets),
        label_volume=MappingProxyType(lm.volume),
        enclosed_volume=MappingProxyType(lm.enclosed),
        volume_error=MappingProxyType(lm.error),
        quality=QualityStats.of(q),
        label_quality=MappingProxyType(lm.quality),
        quality_measure=opt.quality_name,
        optimizers_run=tuple(passes),
        intersections=soup.intersections,
        removed_contacts=soup.removed_contacts,
        removed_channels=soup.removed_channels,
        n_surface_triangles=len(soup.faces),
        timings=MappingProxyType({**{f"soup_{k}": v for k, v in soup.timings.items()}, **timings}),
    )
    _check_mesh(report, opt, mesh, q)
    logger.info("volume mesh (gmsh %s): %s", gmsh_version, report.summary())
    return MeshResult(mesh=mesh, report=report, soup=soup)


def _stats(points: np.ndarray, tets: np.ndarray, qfun) -> QualityStats:
    # orientation is not fixed yet: an inverted gmsh tetrahedron only has an odd node order
    vol = tet_volumes(points, tets)
    t = tets.copy()
    t[vol < 0] = t[vol < 0][:, [0, 2, 1, 3]]
    return QualityStats.of(np.asarray(qfun(points, t)))


def mesh_model(model: ModelSurfaces, options: MeshingOptions | None = None) -> MeshResult:
    """Build the labelled tetrahedral mesh of an implanted cochlea.

    :func:`~cimodel.volume.surfaces.build_surface_soup` (round-window cut, caps, bone box,
    checks) followed by :func:`mesh_soup`.

    Parameters
    ----------
    model : ModelSurfaces
        Cochlea (with its ``"round_window"`` region) and the placed electrode array.
    options : MeshingOptions, optional

    Returns
    -------
    MeshResult
        ``result.mesh`` has labels bone (1), cochlea (2), silicone (3) and
        ``contact_<channel>`` (``3 + channel``) for every channel with a contact left;
        ``result.report.removed_contacts`` lists the contacts removed by the cut.

    Raises
    ------
    MeshingError
        See :func:`~cimodel.volume.surfaces.build_surface_soup` and :func:`mesh_soup`.
    """
    opt = MeshingOptions() if options is None else options
    if not isinstance(opt, MeshingOptions):
        raise ConfigError(f"options: expected MeshingOptions, got {type(opt).__name__}")
    soup = build_surface_soup(model, opt.soup)
    return mesh_soup(soup, opt)
