"""Quasi-static volume conduction in the implanted cochlea: −∇·(σ∇φ) = 0 with P1 elements.

Formulation (the choices, and why)
----------------------------------
* **Equation.** At the frequencies of cochlear-implant pulses (tens of µs) the tissue is
  treated as purely resistive and quasi-static: −∇·(σ∇φ) = 0 in the volume, σ constant per
  label (from ``materials.json``: Mangado et al. 2018, Table 1, by default).
* **Elements.** Linear tetrahedra (scikit-fem ``MeshTet`` + ``ElementTetP1``), the stiffness
  ``K_ij = ∫ σ ∇ψ_i·∇ψ_j dV`` assembled **once** with σ per element.
* **Units.** The mesh is in mm and σ in S/m. With lengths in mm the assembled integral has
  units S/m · mm = 1e-3 S, so ``K = 1e-3 · assemble(σ, mesh_mm)`` is in siemens; then
  ``K φ = I`` with φ in V and I in A, and a solution for a unit current (1 A) is in V/A = Ω.
  The analytic point-source test (:mod:`cimodel.simulate.verification`) checks this.
* **Contacts are equipotential ("floating") bodies.** Every contact label (``contact_k``;
  the two bodies of a paired FLEX channel share a label and are wired together) is platinum,
  whose conductivity is ~10⁶–10⁹ times that of the tissue. Instead of meshing that contrast,
  the nodes of each contact body are collapsed onto one unknown with a sparse prolongation
  ``P`` (``K_c = Pᵀ K P``). The stimulating current enters that single unknown, so it
  distributes itself over the exposed surface as the physics wants (highest at the edges),
  rather than as an assumed uniform current density; non-stimulating contacts float (zero
  net current, one potential), as they do in a real array. The contact's own σ drops out.
* **Return.** The outer boundary of the model (the bone box) is Dirichlet φ = 0: a distant
  monopolar ground (the implant case electrode is far away). Bipolar stimulation (+I at
  ``j``, −I at ``k``) is the superposition of two monopolar solutions; the outer boundary then
  carries zero net current and serves only as the far-field reference.
* **Solver.** No factorisation: conjugate gradients preconditioned by one pyamg smoothed-
  aggregation hierarchy built once for ``K_c`` and reused for every contact (one solve per
  contact, unit current). CG and the V-cycle are written out here (a few lines each) so that
  no call in the loop goes through numpy's threaded BLAS: on a loaded 2-core machine
  ``scipy.sparse.linalg.cg`` with ``ml.aspreconditioner()`` took 20 s for the 12 contacts of
  the mean patient, this loop 4-6 s (same iterations). The transimpedance matrix ``Z[i, j] = φ(contact i)`` for 1 A at
  contact ``j`` is symmetric (reciprocity) and positive.
* **Impedance.** ``Z[j, j]`` is the access (spreading) resistance of contact ``j`` to the
  far ground. The electrode–electrolyte interface (Helmholtz layer, Faradaic processes) is not
  modelled, so measured clinical impedances (5–15 kΩ) are higher.
* **Current balance.** The current leaving through the grounded boundary is the reaction
  ``−Σ_b (K φ)_b`` over the Dirichlet nodes ``b``, compared to the injected current. For the
  discrete system this is exact up to the solver residual (the rows of ``K`` sum to zero), so
  it checks the solve and the bookkeeping of the constraints, not the discretisation.
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np
import pyamg
import scipy.sparse as sp
from skfem import Basis, BilinearForm, ElementTetP1, MeshTet
from skfem.helpers import dot, grad

from ..errors import ConfigError, GeometryError
from ..materials.tables import MaterialTable
from ..volume.mesh import TetMesh, tet_volumes

__all__ = ["Solution", "solve", "contact_channels", "conductivity_per_cell", "DEFAULT_RTOL"]

logger = logging.getLogger(__name__)

#: Relative residual at which conjugate gradients stops. The transimpedances then agree with
#: a direct solve to about 1e-9 relative, far below the discretisation error.
DEFAULT_RTOL = 1e-10

_CONTACT = re.compile(r"^contact_(\d+)$")


def contact_channels(label_names: Mapping[int, str], labels: np.ndarray | None = None) -> dict[int, int]:
    """Channel number → label id of every ``contact_k`` label (that occurs in ``labels``)."""
    present = None if labels is None else set(np.unique(labels).tolist())
    out: dict[int, int] = {}
    for lab, name in label_names.items():
        m = _CONTACT.match(str(name))
        if m and (present is None or int(lab) in present):
            out[int(m.group(1))] = int(lab)
    return dict(sorted(out.items()))


def conductivity_per_cell(mesh: TetMesh, materials: Any) -> np.ndarray:
    """Conductivity of every tetrahedron ``(m,) float64`` (S/m).

    Parameters
    ----------
    mesh : TetMesh
    materials : MaterialTable, MaterialsFile or Mapping[str, float]
        A material table, the content of ``materials.json``, or label name → σ (S/m).
    """
    table = materials
    if not isinstance(table, (MaterialTable, Mapping)):
        table = getattr(materials, "materials", materials)  # a MaterialsFile
    if isinstance(table, MaterialTable):
        return table.per_cell(mesh.labels, mesh.label_names)
    if isinstance(table, Mapping):
        out = np.zeros(len(mesh.labels), dtype=np.float64)
        for lab in np.unique(mesh.labels).tolist():
            name = mesh.label_names[lab]
            if name not in table:
                raise ConfigError(
                    f"materials: expected a conductivity for label '{name}' (id {lab}), "
                    f"got only {sorted(table)}"
                )
            s = float(table[name])
            if not np.isfinite(s) or s <= 0:
                raise ConfigError(f"materials['{name}']: expected a positive conductivity (S/m), got {s!r}")
            out[mesh.labels == lab] = s
        return out
    raise ConfigError(
        "materials: expected a MaterialTable, a MaterialsFile or a mapping label name -> S/m, "
        f"got {type(materials).__name__}"
    )


@dataclass(frozen=True, repr=False)
class Solution:
    """Monopolar unit-current fields of the contacts of one model.

    Attributes
    ----------
    points : (n, 3) float64, mm
        Mesh nodes.
    tets : (m, 4) int64
        Mesh tetrahedra (positively oriented).
    labels : (m,) int32
    label_names : Mapping[int, str]
    channels : (k,) int64
        The solved channels (contact numbers), in the order of the columns below.
    contact_labels : (k,) int64
        Label id of each solved channel.
    potentials : (n, k) float64, V/A (= Ω)
        Potential at every node for 1 A injected at each solved contact (all other contacts
        floating, outer boundary at 0 V).
    transimpedance : (k, k) float64, Ω
        ``Z[i, j]``: potential of contact ``channels[i]`` per ampere at ``channels[j]``.
    current_balance : (k,) float64
        Current leaving through the grounded boundary / current injected, per solved contact.
    sigma : (m,) float64, S/m
        Conductivity of every tetrahedron.
    iterations : (k,) int64
        Conjugate-gradient iterations of each solve.
    timing_s : Mapping[str, float]
        Seconds spent in assembly, preconditioner set-up and the solves.
    """

    points: np.ndarray
    tets: np.ndarray
    labels: np.ndarray
    label_names: Mapping[int, str]
    channels: np.ndarray
    contact_labels: np.ndarray
    potentials: np.ndarray
    transimpedance: np.ndarray
    current_balance: np.ndarray
    sigma: np.ndarray
    iterations: np.ndarray
    timing_s: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("points", "tets", "labels", "channels", "contact_labels", "potentials",
                     "transimpedance", "current_balance", "sigma", "iterations"):
            a = np.array(getattr(self, name))
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "label_names", MappingProxyType(dict(self.label_names)))
        object.__setattr__(self, "timing_s", MappingProxyType(dict(self.timing_s)))

    def __repr__(self) -> str:
        return (f"Solution(nodes={len(self.points)}, tets={len(self.tets)}, "
                f"channels={self.channels.tolist()})")

    @property
    def impedance(self) -> np.ndarray:
        """Monopolar access impedance of every solved contact ``(k,)`` Ω (``diag Z``)."""
        return np.diag(self.transimpedance).copy()

    def column(self, channel: int) -> int:
        """Column of ``channel`` in :attr:`potentials`, or raise :class:`ConfigError`."""
        hits = np.flatnonzero(self.channels == int(channel))
        if not hits.size:
            raise ConfigError(
                f"channel: expected one of the solved channels {self.channels.tolist()}, got {channel!r}"
            )
        return int(hits[0])

    def field(self, active: int, return_to: int | str = "ground") -> np.ndarray:
        """Potential per unit current ``(n,) float64`` V/A for one stimulus.

        ``return_to='ground'`` gives the monopolar field of ``active``; a channel number
        gives the bipolar field (+1 A at ``active``, −1 A at ``return_to``) by superposition.
        """
        u = self.potentials[:, self.column(active)]
        if isinstance(return_to, str):
            if return_to != "ground":
                raise ConfigError(f"return_to: expected 'ground' or a channel number, got {return_to!r}")
            return u.copy()
        if int(return_to) == int(active):
            raise ConfigError(
                f"return_to: expected a contact other than the active one ({active}), got {return_to}"
            )
        return u - self.potentials[:, self.column(int(return_to))]

    def stimulus_impedance(self, active: int, return_to: int | str = "ground") -> float:
        """Impedance (Ω) seen by the current source: ``Z_jj`` or ``Z_jj + Z_kk − 2 Z_jk``."""
        j = self.column(active)
        if isinstance(return_to, str):
            self.field(active, return_to)  # validates the string
            return float(self.transimpedance[j, j])
        k = self.column(int(return_to))
        z = self.transimpedance
        return float(z[j, j] + z[k, k] - z[j, k] - z[k, j])


def _stiffness(points: np.ndarray, tets: np.ndarray, sigma: np.ndarray) -> sp.csr_matrix:
    """``K`` (n × n, siemens) for P1 elements; mesh in mm, σ in S/m (hence the 1e-3)."""
    m = MeshTet(np.ascontiguousarray(points.T), np.ascontiguousarray(tets.T), validate=False)
    basis = Basis(m, ElementTetP1())

    @BilinearForm
    def conduction(u, v, w):
        return w["sigma"] * dot(grad(u), grad(v))

    sig = np.broadcast_to(sigma[:, None], (len(tets), basis.X.shape[-1])).copy()
    return (1e-3 * conduction.assemble(basis, sigma=sig)).tocsr()


def _boundary_nodes(tets: np.ndarray) -> np.ndarray:
    """Nodes on the outer surface: faces that belong to exactly one tetrahedron."""
    faces = np.concatenate([tets[:, [1, 2, 3]], tets[:, [0, 2, 3]], tets[:, [0, 1, 3]], tets[:, [0, 1, 2]]])
    faces = np.sort(faces, axis=1).astype(np.int64)
    n = int(faces.max()) + 1
    key = (faces[:, 0] * n + faces[:, 1]) * n + faces[:, 2]  # n < 2**21 keeps this in int64
    if n >= 2**21:
        _, inv, counts = np.unique(faces, axis=0, return_inverse=True, return_counts=True)
        return np.unique(faces[counts[inv.ravel()] == 1])
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    return np.unique(faces[counts[inv] == 1])


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    # A pairwise sum, not BLAS: numpy's threaded ddot costs more than it gains for vectors of
    # ~1e5 entries on a loaded machine (2-3x slower CG on 2 busy cores).
    return float(np.add.reduce(a * b))


def _pcg(A, b: np.ndarray, M, rtol: float, maxiter: int) -> tuple[np.ndarray, int, bool]:
    """Preconditioned conjugate gradients from x = 0; stops at ‖r‖ <= rtol ‖b‖."""
    x = np.zeros_like(b)
    r = b.copy()
    bnorm = np.sqrt(_dot(b, b))
    if bnorm == 0.0:
        return x, 0, True
    z = M @ r
    p = z.copy()
    rz = _dot(r, z)
    for it in range(1, maxiter + 1):
        q = A @ p
        alpha = rz / _dot(p, q)
        x += alpha * p
        r -= alpha * q
        if np.sqrt(_dot(r, r)) <= rtol * bnorm:
            return x, it, True
        z = M @ r
        rz_new = _dot(r, z)
        p *= rz_new / rz
        p += z
        rz = rz_new
    return x, maxiter, False


class _VCycle:
    """One V-cycle of a pyamg hierarchy as a preconditioner ``M @ r``.

    The same cycle as ``ml.aspreconditioner(cycle='V')``, without its per-call residual norm
    (``np.linalg.norm``, a threaded BLAS call that dominated the cost on a loaded machine).
    """

    def __init__(self, ml) -> None:
        self.ml = ml

    def __matmul__(self, b: np.ndarray) -> np.ndarray:
        return self._cycle(0, b)

    def _cycle(self, lvl: int, b: np.ndarray) -> np.ndarray:
        levels = self.ml.levels
        A = levels[lvl].A
        if lvl == len(levels) - 1:
            return np.asarray(self.ml.coarse_solver(A, b)).reshape(b.shape)
        x = np.zeros_like(b)
        levels[lvl].presmoother(A, x, b)
        coarse = self._cycle(lvl + 1, levels[lvl].R @ (b - A @ x))
        x += levels[lvl].P @ coarse
        levels[lvl].postsmoother(A, x, b)
        return x


def solve(
    mesh: TetMesh,
    materials: Any,
    *,
    channels: Sequence[int] | None = None,
    rtol: float = DEFAULT_RTOL,
    maxiter: int = 2000,
) -> Solution:
    """Solve the monopolar unit-current problem of every requested contact.

    Parameters
    ----------
    mesh : TetMesh
        Labelled mesh (mm) with contact labels named ``contact_k``.
    materials : MaterialTable, MaterialsFile or Mapping[str, float]
        Conductivity of every label (S/m).
    channels : sequence of int, optional
        Contacts to use as sources (default: every contact label of the mesh). All contacts
        of the mesh are equipotential bodies whether or not they are sources.
    rtol : float
        Relative residual of conjugate gradients.
    maxiter : int
        Iteration limit per solve.

    Returns
    -------
    Solution

    Raises
    ------
    ConfigError
        If the mesh has no contact labels, a channel is not one of them, or a conductivity
        is missing.
    GeometryError
        If a contact touches the outer (grounded) boundary or two contacts share nodes.
    """
    if not isinstance(mesh, TetMesh):
        raise ConfigError(f"mesh: expected a TetMesh, got {type(mesh).__name__}")
    rtol = float(rtol)
    if not 0 < rtol < 1:
        raise ConfigError(f"rtol: expected a number in (0, 1), got {rtol!r}")
    all_contacts = contact_channels(mesh.label_names, mesh.labels)
    if not all_contacts:
        raise ConfigError(
            f"mesh: expected contact labels named contact_k, got labels {dict(mesh.label_names)}"
        )
    if channels is None:
        chans = list(all_contacts)
    else:
        chans = [int(c) for c in channels]
        bad = [c for c in chans if c not in all_contacts]
        if bad or not chans or len(set(chans)) != len(chans):
            raise ConfigError(
                f"channels: expected distinct contacts of the mesh {list(all_contacts)}, got {list(channels)}"
            )
    points = np.asarray(mesh.points)
    tets = np.asarray(mesh.tets).copy()
    neg = tet_volumes(points, tets) < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    sigma = conductivity_per_cell(mesh, materials)
    n = len(points)

    t0 = time.perf_counter()
    K = _stiffness(points, tets, sigma)
    t_asm = time.perf_counter() - t0

    # Prolongation: free nodes -> own unknown; contact nodes -> one unknown per contact;
    # grounded nodes -> no column (φ = 0).
    ground = _boundary_nodes(tets)
    owner = np.full(n, -1, dtype=np.int64)  # contact index (into contact_list) of each node
    contact_list = list(all_contacts)
    for ci, ch in enumerate(contact_list):
        nodes = np.unique(tets[mesh.labels == all_contacts[ch]])
        if np.any(owner[nodes] >= 0):
            other = contact_list[int(owner[nodes][owner[nodes] >= 0][0])]
            raise GeometryError(f"mesh: contacts {other} and {ch} share nodes; expected separate bodies")
        owner[nodes] = ci
    is_ground = np.zeros(n, dtype=bool)
    is_ground[ground] = True
    touching = sorted({contact_list[int(c)] for c in owner[is_ground & (owner >= 0)]})
    if touching:
        raise GeometryError(
            f"mesh: contact(s) {touching} touch the outer (grounded) boundary; expected contacts "
            "inside the volume"
        )
    free = ~is_ground & (owner < 0)
    n_free = int(free.sum())
    col = np.full(n, -1, dtype=np.int64)
    col[free] = np.arange(n_free)
    col[owner >= 0] = n_free + owner[owner >= 0]
    rows = np.flatnonzero(col >= 0)
    n_red = n_free + len(contact_list)
    P = sp.csr_matrix((np.ones(len(rows)), (rows, col[rows])), shape=(n, n_red))
    Kc = (P.T @ K @ P).tocsr()

    t0 = time.perf_counter()
    # splu on the coarsest level: the default dense pseudo-inverse is a threaded BLAS product
    # per V-cycle, slow on a loaded machine.
    ml = pyamg.smoothed_aggregation_solver(Kc, symmetry="hermitian", max_coarse=500, coarse_solver="splu")
    M = _VCycle(ml)
    t_pc = time.perf_counter() - t0

    t0 = time.perf_counter()
    pots = np.zeros((n, len(chans)), dtype=np.float64)
    iters = np.zeros(len(chans), dtype=np.int64)
    balance = np.zeros(len(chans), dtype=np.float64)
    for j, ch in enumerate(chans):
        b = np.zeros(n_red)
        b[n_free + contact_list.index(ch)] = 1.0  # 1 A into the contact's single unknown
        x, its, ok = _pcg(Kc, b, M, rtol, maxiter)
        if not ok:
            logger.warning("CG for contact %d did not reach rtol %.1e in %d iterations", ch, rtol, maxiter)
        phi = P @ x
        pots[:, j] = phi
        iters[j] = its
        # Current leaving through the ground: minus the reaction of the Dirichlet rows.
        balance[j] = -float((K[ground] @ phi).sum()) / 1.0
    t_solve = time.perf_counter() - t0

    contact_cols = [n_free + contact_list.index(ch) for ch in chans]
    node_of_contact = [int(np.flatnonzero(col == c)[0]) for c in contact_cols]
    Z = pots[node_of_contact, :]
    logger.info(
        "solved %d contacts on %d nodes / %d tets: assembly %.2f s, AMG %.2f s, CG %.2f s (%s its)",
        len(chans), n, len(tets), t_asm, t_pc, t_solve, iters.tolist(),
    )
    return Solution(
        points=points,
        tets=tets,
        labels=mesh.labels,
        label_names=mesh.label_names,
        channels=np.asarray(chans, dtype=np.int64),
        contact_labels=np.asarray([all_contacts[c] for c in chans], dtype=np.int64),
        potentials=pots,
        transimpedance=Z,
        current_balance=balance,
        sigma=sigma,
        iterations=iters,
        timing_s={"assembly": t_asm, "preconditioner": t_pc, "solve": t_solve},
    )
