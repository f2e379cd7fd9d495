"""Analytic oracles of the volume-conduction solver: spheres with a central spherical electrode.

A sphere of radius ``R`` (grounded surface, φ(R) = 0) with an equipotential spherical
electrode of radius ``a`` at its centre carrying a current ``I``:

* homogeneous, resistivity ρ (the point source of the issue, shifted by its boundary value):
  φ(r) = I ρ / (4π) · (1/r − 1/R) for a ≤ r ≤ R;
* two concentric shells, ρ₁ for a ≤ r ≤ b and ρ₂ for b ≤ r ≤ R (the radial current I/(4πr²)
  is continuous, so the field is piecewise):
  φ(r) = I ρ₂/(4π) (1/r − 1/R) for r ≥ b, and φ(b) + I ρ₁/(4π) (1/r − 1/b) for r ≤ b.

Lengths are in mm (converted to m inside), ρ in Ω·m, I in A, φ in V.

:func:`sphere_mesh` meshes such a sphere with gmsh, graded towards the electrode
(``h(r) = h_factor · (0.25 a + 0.1 r)``), with labels 4 = ``contact_1`` (the electrode),
2 = ``cochlea`` (the inner shell, if any) and 1 = ``bone``.
"""

from __future__ import annotations

import numpy as np
from skfem import Basis, ElementTetP1

from .._validation import as_points, check_positive
from ..errors import ConfigError, MeshingError
from ..geometry.gmsh_session import gmsh_session
from ..geometry.quality import tet_volumes
from ..geometry.tetmesh import TetMesh
from .solver import skfem_mesh

__all__ = ["sphere_mesh", "ball_with_electrodes", "sphere_potential", "l2_error"]


def sphere_potential(
    r_mm: np.ndarray,
    current_a: float,
    rho_ohm_m: float,
    outer_mm: float,
    *,
    shell_mm: float | None = None,
    rho_inner_ohm_m: float | None = None,
) -> np.ndarray:
    """Closed-form potential ``(n,) float64`` V at radii ``r_mm`` (mm) of the sphere problem.

    Parameters
    ----------
    r_mm : (n,) float, mm
        Radii, ``a <= r <= R``.
    current_a : float
        Injected current (A).
    rho_ohm_m : float
        Resistivity (Ω·m) of the outer shell (of the whole sphere if ``shell_mm`` is None).
    outer_mm : float
        Radius ``R`` (mm) of the grounded surface.
    shell_mm, rho_inner_ohm_m : float, optional
        Radius ``b`` (mm) of the inner shell and its resistivity ρ₁ (Ω·m).
    """
    r = np.asarray(r_mm, dtype=np.float64) * 1e-3
    R = float(outer_mm) * 1e-3
    k2 = current_a * rho_ohm_m / (4 * np.pi)
    phi = k2 * (1.0 / r - 1.0 / R)
    if shell_mm is None:
        return phi
    if rho_inner_ohm_m is None:
        raise ConfigError("rho_inner_ohm_m: expected a resistivity (Ω·m) with shell_mm, got None")
    b = float(shell_mm) * 1e-3
    k1 = current_a * rho_inner_ohm_m / (4 * np.pi)
    inner = k2 * (1.0 / b - 1.0 / R) + k1 * (1.0 / r - 1.0 / b)
    return np.where(r < b, inner, phi)


def sphere_mesh(
    outer_mm: float = 10.0,
    electrode_mm: float = 0.5,
    *,
    shell_mm: float | None = None,
    h_factor: float = 1.0,
) -> TetMesh:
    """A tetrahedral ball of radius ``outer_mm`` with a spherical electrode at its centre.

    Parameters
    ----------
    outer_mm : float
        Radius ``R`` of the sphere (mm).
    electrode_mm : float
        Radius ``a`` of the electrode (mm), ``< R``.
    shell_mm : float, optional
        Radius ``b`` of an inner shell (label 2, ``cochlea``), ``a < b < R``.
    h_factor : float
        Scales the element size ``h(r) = h_factor · (0.25 a + 0.1 r)`` (mm); the default gives
        about 25 000 nodes for R = 10, a = 0.5.

    Returns
    -------
    TetMesh
        Labels 4 (``contact_1``), 2 (``cochlea``, with a shell) and 1 (``bone``).
    """
    R = check_positive(outer_mm, "outer_mm", unit="mm")
    a = check_positive(electrode_mm, "electrode_mm", unit="mm")
    f = check_positive(h_factor, "h_factor")
    if a >= R:
        raise ConfigError(f"electrode_mm: expected a radius < outer_mm = {R}, got {a}")
    if shell_mm is not None and not a < float(shell_mm) < R:
        raise ConfigError(f"shell_mm: expected a radius in ({a}, {R}), got {shell_mm!r}")
    radii = [a] + ([float(shell_mm)] if shell_mm is not None else []) + [R]
    names = {4: "contact_1", 2: "cochlea", 1: "bone"}
    with gmsh_session("cimodel-verification") as (gmsh, set_option):
        occ = gmsh.model.occ
        balls = [occ.addSphere(0, 0, 0, r) for r in radii]
        out, _ = occ.fragment([(3, balls[-1])], [(3, b) for b in balls[:-1]])
        occ.synchronize()
        # Each volume is a ball or a shell; the half-width of its bounding box is its outer radius.
        vols = [tag for dim, tag in out if dim == 3]
        shell_labels = [4, 2, 1] if len(radii) == 3 else [4, 1]
        lab_of: dict[int, int] = {}
        for tag in vols:
            xmin, _, _, xmax, _, _ = gmsh.model.getBoundingBox(3, tag)
            ext = 0.5 * (xmax - xmin)
            lab_of[tag] = shell_labels[int(np.argmin([abs(ext - r) for r in radii]))]
        fld = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(fld, "F", f"{f}*({0.25 * a}+0.1*Sqrt(x*x+y*y+z*z))")
        return _generate(gmsh, set_option, fld, lab_of, names, "sphere_mesh")


def l2_error(solution, channel: int, exact, *, r_min_mm: float) -> float:
    """Relative L2 error ‖φ_h − φ‖ / ‖φ‖ over the elements whose centroid lies beyond ``r_min_mm``.

    Parameters
    ----------
    solution : Solution
    channel : int
        The solved channel whose unit-current field is compared.
    exact : callable
        ``exact(r_mm) -> φ`` (V per A) at radii in mm.
    r_min_mm : float
        Elements nearer to the origin are left out (the electrode and its neighbourhood).
    """
    pts, tets = solution.points, solution.tets
    cent = pts[tets].mean(axis=1)
    sel = np.flatnonzero(np.linalg.norm(cent, axis=1) > r_min_mm)
    basis = Basis(skfem_mesh(pts, tets), ElementTetP1(), elements=sel, intorder=4)
    uh = np.asarray(basis.interpolate(solution.potentials[:, solution.column(channel)]))
    x = np.asarray(basis.global_coordinates())
    ue = exact(np.sqrt((x**2).sum(axis=0)))
    w = basis.dx
    return float(np.sqrt(((uh - ue) ** 2 * w).sum() / ((ue**2) * w).sum()))


def ball_with_electrodes(
    outer_mm: float,
    centres_mm: np.ndarray,
    radius_mm: float,
    *,
    h_mm: float | None = None,
) -> TetMesh:
    """A homogeneous ball (label 1, ``bone``) holding small spherical electrodes.

    Parameters
    ----------
    outer_mm : float
        Radius of the ball (mm), centred at the origin.
    centres_mm : (k, 3) float, mm
        Centres of the electrodes; labels ``3 + i`` = ``contact_i`` (i = 1..k).
    radius_mm : float
        Radius of every electrode (mm).
    h_mm : float, optional
        Element size far from the electrodes (default ``outer_mm / 6``); it shrinks linearly
        to ``radius_mm / 2`` at the electrodes.

    Returns
    -------
    TetMesh
    """
    R = check_positive(outer_mm, "outer_mm", unit="mm")
    a = check_positive(radius_mm, "radius_mm", unit="mm")
    c = as_points(centres_mm, "centres_mm")
    if np.any(np.linalg.norm(c, axis=1) + a >= R):
        raise ConfigError(f"centres_mm: expected electrodes inside the ball of radius {R}, got {c.tolist()}")
    h = R / 6 if h_mm is None else check_positive(h_mm, "h_mm", unit="mm")
    with gmsh_session("cimodel-verification") as (gmsh, set_option):
        occ = gmsh.model.occ
        ball = occ.addSphere(0, 0, 0, R)
        elec = [occ.addSphere(*map(float, x), a) for x in c]
        out, _ = occ.fragment([(3, ball)], [(3, e) for e in elec])
        occ.synchronize()
        lab_of: dict[int, int] = {}
        for dim, tag in out:
            if dim != 3:
                continue
            b = np.asarray(gmsh.model.getBoundingBox(3, tag))
            mid, ext = 0.5 * (b[:3] + b[3:]), 0.5 * (b[3] - b[0])
            if ext > 2 * a:
                lab_of[tag] = 1
            else:
                lab_of[tag] = 4 + int(np.argmin(np.linalg.norm(c - mid, axis=1)))
        surfs = [t for _, t in gmsh.model.getBoundary([(3, e) for e in lab_of if lab_of[e] > 1],
                                                      oriented=False)]
        dist = gmsh.model.mesh.field.add("Distance")
        gmsh.model.mesh.field.setNumbers(dist, "SurfacesList", [abs(t) for t in surfs])
        thr = gmsh.model.mesh.field.add("Threshold")
        gmsh.model.mesh.field.setNumber(thr, "InField", dist)
        gmsh.model.mesh.field.setNumber(thr, "SizeMin", a / 2)
        gmsh.model.mesh.field.setNumber(thr, "SizeMax", h)
        gmsh.model.mesh.field.setNumber(thr, "DistMin", 0.0)
        gmsh.model.mesh.field.setNumber(thr, "DistMax", R / 2)
        names = {1: "bone", **{4 + i: f"contact_{i + 1}" for i in range(len(c))}}
        return _generate(gmsh, set_option, thr, lab_of, names, "ball_with_electrodes")


def _generate(gmsh, set_option, size_field: int, lab_of: dict[int, int], names: dict[int, str],
              caller: str) -> TetMesh:
    """Mesh the current gmsh model with ``size_field`` as the only element size; read it back.

    Parameters
    ----------
    gmsh, set_option
        What :func:`~cimodel.geometry.gmsh_session.gmsh_session` yields.
    size_field : int
        Tag of the gmsh field that gives the element size everywhere.
    lab_of : dict of int to int
        Label of every gmsh volume.
    names : dict of int to str
        Name of every label (those that occur are kept).
    caller : str
        Named in the error message.

    Returns
    -------
    TetMesh

    Raises
    ------
    MeshingError
        If gmsh fails.
    """
    set_option("Mesh.MeshSizeExtendFromBoundary", 0)
    set_option("Mesh.MeshSizeFromPoints", 0)
    set_option("Mesh.MeshSizeFromCurvature", 0)
    set_option("Mesh.Algorithm3D", 1)
    gmsh.model.mesh.field.setAsBackgroundMesh(size_field)
    try:
        gmsh.model.mesh.generate(3)
    except Exception as exc:  # gmsh raises a bare Exception
        raise MeshingError(f"{caller}: gmsh failed ({exc})") from exc
    points, tets, labels = _gmsh_tets(gmsh, lab_of)
    present = {int(k): names[int(k)] for k in np.unique(labels)}
    return TetMesh(points=points, tets=tets, labels=labels, label_names=present)


def _gmsh_tets(gmsh, lab_of: dict[int, int]):
    """Nodes, positively oriented tetrahedra and labels of the current gmsh model."""
    tags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.zeros(int(tags.max()) + 1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    points = coords.reshape(-1, 3)
    tets, labels = [], []
    for tag, lab in lab_of.items():
        etypes, _, enodes = gmsh.model.mesh.getElements(3, tag)
        for et, en in zip(etypes, enodes):
            if et == 4:  # 4-node tetrahedra
                t = index[en.astype(np.int64)].reshape(-1, 4)
                tets.append(t)
                labels.append(np.full(len(t), lab, dtype=np.int32))
    tets_a = np.concatenate(tets)
    labels_a = np.concatenate(labels)
    used, inv = np.unique(tets_a, return_inverse=True)
    points = points[used]
    tets_a = inv.reshape(-1, 4)
    neg = tet_volumes(points, tets_a) < 0
    tets_a[neg] = tets_a[neg][:, [0, 2, 1, 3]]
    return points, tets_a, labels_a
