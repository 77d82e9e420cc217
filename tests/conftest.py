"""Shared fixtures and an independent numpy model of the tensegrity mechanics."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

import tensegrity_rs as tr


@pytest.fixture(scope="session")
def robot() -> tr.Structure:
    return tr.six_bar()


@pytest.fixture(scope="session")
def gen() -> Path:
    """The Rust CLI tensegrity-gen, built (incrementally) for this session."""
    root = Path(__file__).resolve().parent.parent
    subprocess.run(
        ["cargo", "build", "--release", "--features", "cli", "--bin", "tensegrity-gen"],
        cwd=root,
        check=True,
        capture_output=True,
    )
    return root / "target" / "release" / "tensegrity-gen"


@pytest.fixture(scope="session")
def random_rest(robot: tr.Structure) -> np.ndarray:
    """64 full rest-length vectors with cables uniform in 0.25 +/- 0.05."""
    rng = np.random.default_rng(7)
    return robot.full_rest_lengths(rng.uniform(0.20, 0.30, (64, 24)))


THREE_PRISM_FILE = Path(__file__).parent / "data" / "robots" / "three_prism.json"


def three_prism() -> tr.Structure:
    """The paper's authors' three-prism, read from its structure file (the same robot as
    their data_robot_three_prism.mat: tests/test_structure_file.py)."""
    return tr.Structure.from_file(THREE_PRISM_FILE)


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
