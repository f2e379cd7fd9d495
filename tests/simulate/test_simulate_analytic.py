"""Verification of the volume-conduction solver against closed forms (spheres meshed with gmsh)."""

import numpy as np
import pytest

from cimodel.errors import ConfigError, GeometryError
from cimodel.simulate import solve
from cimodel.simulate.verification import (
    ball_with_electrodes,
    l2_error,
    sphere_mesh,
    sphere_potential,
)
from cimodel.volume.mesh import TetMesh

R, A = 10.0, 0.5  # mm


@pytest.fixture(scope="module")
def homogeneous():
    mesh = sphere_mesh(R, A)
    return mesh, solve(mesh, {"bone": 1.0, "contact_1": 1000.0})


def test_point_source_homogeneous_sphere_within_2_percent(homogeneous):
    # φ = Iρ/(4π)(1/r − 1/R): a unit-current field in Ω for ρ = 1 Ω·m, r in m (units check).
    _, sol = homogeneous
    exact = lambda r: sphere_potential(r, 1.0, 1.0, R)  # noqa: E731
    err = l2_error(sol, 1, exact, r_min_mm=2 * A)
    assert err < 0.02
    # nodal values in the far field, including the absolute scale (a unit slip would be 1e3 off)
    r = np.linalg.norm(sol.points, axis=1)
    far = (r > 2.0) & (r < 8.0)
    np.testing.assert_allclose(sol.potentials[far, 0], exact(r[far]), rtol=0.03, atol=0.3)
    # the electrode potential: I ρ/(4π)(1/a − 1/R) = 151.2 Ω, within the faceting of the ball
    assert sol.transimpedance[0, 0] == pytest.approx(exact(np.array([A]))[0], rel=0.06)


def test_current_is_conserved(homogeneous):
    _, sol = homogeneous
    assert sol.current_balance[0] == pytest.approx(1.0, abs=1e-3)
    assert sol.current_balance[0] == pytest.approx(1.0, abs=1e-8)  # the discrete identity


def test_concentric_shells_two_conductivities_within_2_percent():
    b, rho1, rho2 = 3.0, 0.7, 6.41  # perilymph inside, bone outside (Ω·m)
    mesh = sphere_mesh(R, A, shell_mm=b)
    assert set(mesh.label_names.values()) == {"contact_1", "cochlea", "bone"}
    sol = solve(mesh, {"bone": 1 / rho2, "cochlea": 1 / rho1, "contact_1": 1000.0})
    exact = lambda r: sphere_potential(r, 1.0, rho2, R, shell_mm=b, rho_inner_ohm_m=rho1)  # noqa: E731
    assert l2_error(sol, 1, exact, r_min_mm=2 * A) < 0.02
    # the homogeneous answer is far off: the test sees the interface
    wrong = lambda r: sphere_potential(r, 1.0, rho2, R)  # noqa: E731
    assert l2_error(sol, 1, wrong, r_min_mm=2 * A) > 0.2
    assert sol.current_balance[0] == pytest.approx(1.0, abs=1e-6)


def test_second_order_convergence_under_refinement():
    hs, errs = [], []
    exact = lambda r: sphere_potential(r, 1.0, 1.0, R)  # noqa: E731
    for f in (1.6, 1.15, 0.85):
        mesh = sphere_mesh(R, A, h_factor=f)
        sol = solve(mesh, {"bone": 1.0, "contact_1": 1000.0})
        hs.append(len(mesh.points) ** (-1 / 3))  # a mean mesh size
        errs.append(l2_error(sol, 1, exact, r_min_mm=2 * A))
    assert errs[0] > errs[1] > errs[2]
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 1.7 < slope < 2.5, (slope, errs)


@pytest.fixture(scope="module")
def three_contacts():
    centres = np.array([[-1.5, 0.0, 0.0], [0.0, 0.5, 0.0], [1.5, 0.0, 0.3]])
    mesh = ball_with_electrodes(5.0, centres, 0.3)
    sigma = {"bone": 0.3, **{f"contact_{k}": 1000.0 for k in (1, 2, 3)}}
    return mesh, sigma, solve(mesh, sigma)


def test_transimpedance_symmetric_positive_and_diagonal_dominant(three_contacts):
    _, _, sol = three_contacts
    z = sol.transimpedance
    assert z.shape == (3, 3)
    np.testing.assert_allclose(z, z.T, rtol=1e-7)
    assert np.all(z > 0)
    assert np.all(np.diag(z)[:, None] >= z)
    np.testing.assert_allclose(sol.current_balance, 1.0, atol=1e-6)
    # reciprocity and superposition: the bipolar impedance
    zb = sol.stimulus_impedance(1, 3)
    assert zb == pytest.approx(z[0, 0] + z[2, 2] - 2 * z[0, 2])
    np.testing.assert_allclose(sol.field(1, 3), sol.potentials[:, 0] - sol.potentials[:, 2])


def test_contacts_are_equipotential_and_solve_subset_matches(three_contacts):
    mesh, sigma, sol = three_contacts
    for j, lab in enumerate(sol.contact_labels):
        nodes = np.unique(sol.tets[sol.labels == lab])
        assert np.ptp(sol.potentials[nodes, j]) < 1e-9 * sol.transimpedance[j, j]
    sub = solve(mesh, sigma, channels=[2])
    np.testing.assert_allclose(sub.potentials[:, 0], sol.potentials[:, 1], rtol=1e-6, atol=1e-6)
    assert not sol.potentials.flags.writeable  # frozen arrays


def test_conductivity_scales_the_field(three_contacts):
    mesh, sigma, sol = three_contacts
    twice = solve(mesh, {k: 2 * v for k, v in sigma.items()})
    np.testing.assert_allclose(twice.transimpedance, sol.transimpedance / 2, rtol=1e-6)


def test_solve_errors(three_contacts):
    mesh, sigma, _ = three_contacts
    with pytest.raises(ConfigError, match="channels"):
        solve(mesh, sigma, channels=[7])
    with pytest.raises(ConfigError, match="conductivity for label 'bone'"):
        solve(mesh, {"contact_1": 1.0, "contact_2": 1.0, "contact_3": 1.0})
    with pytest.raises(ConfigError, match="mesh: expected a TetMesh"):
        solve("mesh.vtu", sigma)
    no_contacts = TetMesh(mesh.points, mesh.tets, np.ones(len(mesh.tets), dtype=np.int32), {1: "bone"})
    with pytest.raises(ConfigError, match="contact labels"):
        solve(no_contacts, {"bone": 1.0})


def test_contact_touching_the_ground_is_rejected():
    mesh = sphere_mesh(R, A, h_factor=2.0)
    everything = TetMesh(mesh.points, mesh.tets, np.full(len(mesh.tets), 4, dtype=np.int32), {4: "contact_1"})
    with pytest.raises(GeometryError, match="touch the outer"):
        solve(everything, {"contact_1": 1.0})


def _line_bundle(d_mm: float, n: int = 31, length_mm: float = 6.0):
    from cimodel.fibers.fibers import FiberBundle

    x = np.linspace(-length_mm / 2, length_mm / 2, n)
    pts = np.stack([x, np.full_like(x, d_mm), np.zeros_like(x)], axis=1)[None]
    return FiberBundle(points=pts, n_nodes=[n], start=pts[:, 0], middle=pts[:, n // 2], end=pts[:, -1],
                       oc_fraction=[0.0], angle_deg=[0.0], cf_hz=[1e3], length_mm=[length_mm],
                       compartment_length_mm=[length_mm / (n - 1)])


def test_activating_function_of_a_point_source_along_a_straight_fibre(homogeneous):
    # φ = Iρ/(4π r): along a line at distance d, ∂²φ/∂x² = Iρ/(4π) (2x² − d²)/(x² + d²)^(5/2)
    from cimodel.simulate import fiber_response

    _, sol = homogeneous
    d = 1.5
    fb = _line_bundle(d)
    x = fb.points[0, :, 0]
    exact = 1e-3 * 1.0 / (4 * np.pi) * 1e3 * (2 * x**2 - d**2) / (x**2 + d**2) ** 2.5  # V/mm² at 1 mA
    rec = fiber_response(sol, fb, current_ma=1.0).activating_function[0, 0]
    ok = np.isfinite(rec)
    assert ok.sum() == len(x) - 2
    rms = lambda a: np.sqrt(np.mean((a[ok] - exact[ok]) ** 2)) / np.abs(exact).max()  # noqa: E731
    assert rms(rec) < 0.08
    assert rec[15] == pytest.approx(exact[15], rel=0.05)  # the peak, under the source
    # the plain second difference of the P1 field is dominated by the kinks at element faces
    diff = fiber_response(sol, fb, current_ma=1.0, method="difference").activating_function[0, 0]
    assert rms(diff) > 3 * rms(rec)
