"""Shared fixtures and an independent numpy model of the tensegrity mechanics."""

from __future__ import annotations

import numpy as np
import pytest

import tensegrity_rs as tr


@pytest.fixture(scope="session")
def robot() -> tr.Structure:
    return tr.six_bar()


@pytest.fixture(scope="session")
def random_rest(robot: tr.Structure) -> np.ndarray:
    """64 full rest-length vectors with cables uniform in 0.25 +/- 0.05."""
    rng = np.random.default_rng(7)
    return robot.full_rest_lengths(rng.uniform(0.20, 0.30, (64, 24)))


def three_prism() -> tr.Structure:
    """The paper's authors' three-prism, from their published model (1-based pairs there):
    cables (1,2) (1,3) (2,3) (1,4) (2,5) (3,6) (4,5) (4,6) (5,6), rest length 0.5, stiffness
    10, all actuated; rods (1,6) (2,4) (3,5), rest length 3, stiffness 100."""
    cables = [(1, 2), (1, 3), (2, 3), (1, 4), (2, 5), (3, 6), (4, 5), (4, 6), (5, 6)]
    rods = [(1, 6), (2, 4), (3, 5)]
    is_rod = np.array([False] * len(cables) + [True] * len(rods))
    guess = [(0.866, 0.5, 0), (-0.866, 0.5, 0), (0, -1, 0), (1, 0, 1), (-0.5, -0.866, 1),
             (-0.5, 0.866, 1)]  # fmt: skip
    return tr.Structure(
        np.array(cables + rods) - 1,
        is_rod,
        np.where(is_rod, 100.0, 10.0),
        np.where(is_rod, 3.0, 0.5),
        guess,
        ~is_rod,
    )


def numpy_energy(s: tr.Structure, x: np.ndarray, rest: np.ndarray) -> float:
    """Independent energy: sum 1/2 mu (l - rho)^2."""
    d = x[s.members[:, 0]] - x[s.members[:, 1]]
    length = np.linalg.norm(d, axis=1)
    return float(0.5 * np.sum(s.stiffness * (length - rest) ** 2))


def numpy_forces(s: tr.Structure, x: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Independent net node forces: f_ij = -mu (l - rho) (r_i - r_j)/l on node i."""
    d = x[s.members[:, 0]] - x[s.members[:, 1]]
    length = np.linalg.norm(d, axis=1)
    pull = (s.stiffness * (length - rest) / length)[:, None] * d
    f = np.zeros_like(x)
    np.add.at(f, s.members[:, 0], -pull)
    np.add.at(f, s.members[:, 1], pull)
    return f


def kabsch_align(x: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Independent Kabsch: centre x and rotate it onto the centred reference."""
    p = x - x.mean(axis=0)
    q = reference - reference.mean(axis=0)
    u, _, vt = np.linalg.svd(q.T @ p)
    d = np.sign(np.linalg.det(u @ vt))
    r = u @ np.diag([1.0, 1.0, d]) @ vt
    return p @ r.T
