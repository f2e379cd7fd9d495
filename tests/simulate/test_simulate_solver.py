"""The solver's pieces: its V-cycle against pyamg's, CG against a direct solve, the warnings."""

import logging

import numpy as np
import pyamg
import pytest
from scipy.sparse.linalg import spsolve

from cimodel.simulate import solve
from cimodel.simulate.solver import (
    _prolongation,
    _stiffness,
    _VCycle,
    conductivity_per_cell,
    contact_channels,
)
from cimodel.simulate.verification import ball_with_electrodes

SIGMA = {"bone": 0.3, "contact_1": 1000.0, "contact_2": 1000.0}


@pytest.fixture(scope="module")
def two_contacts():
    mesh = ball_with_electrodes(4.0, np.array([[-1.2, 0.0, 0.0], [1.2, 0.3, 0.0]]), 0.3)
    return mesh, solve(mesh, SIGMA)


def test_vcycle_is_the_pyamg_preconditioner():
    A = pyamg.gallery.poisson((40, 40, 40), format="csr")
    ml = pyamg.smoothed_aggregation_solver(A, symmetry="hermitian", max_coarse=500, coarse_solver="splu")
    r = np.random.default_rng(0).standard_normal(A.shape[0])
    ours = _VCycle(ml) @ r
    np.testing.assert_allclose(ours, ml.aspreconditioner(cycle="V") @ r, rtol=1e-12, atol=1e-12 * np.abs(ours).max())


def test_cg_agrees_with_a_direct_solve(two_contacts):
    mesh, sol = two_contacts
    tets = np.array(mesh.tets)
    neg = mesh.volumes < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    K = _stiffness(mesh.points, tets, conductivity_per_cell(mesh, SIGMA))
    ground = np.unique(mesh.facets[mesh.boundary_facets])
    P, column = _prolongation(tets, mesh.labels, len(mesh.points), contact_channels(mesh.label_names), ground)
    Kc = (P.T @ K @ P).tocsc()
    for j, ch in enumerate(sol.channels):
        b = np.zeros(Kc.shape[0])
        b[column[int(ch)]] = 1.0
        direct = P @ spsolve(Kc, b)
        np.testing.assert_allclose(sol.potentials[:, j], direct, rtol=0, atol=1e-8 * np.abs(direct).max())
    assert np.all(sol.potentials[ground] == 0.0)
    assert np.all((sol.iterations > 0) & (sol.iterations < 100))


def test_iteration_limit_is_reported(two_contacts, caplog):
    mesh, sol = two_contacts
    with caplog.at_level(logging.WARNING, logger="cimodel.simulate.solver"):
        short = solve(mesh, SIGMA, channels=[2], maxiter=2)
    assert "CG for contact 2 did not reach rtol" in caplog.text
    assert short.iterations.tolist() == [2]
    assert not np.allclose(short.potentials[:, 0], sol.potentials[:, 1], rtol=1e-6)
