"""tensegrity_rs: tensegrity morphing with a Rust core.

Example:
    >>> import tensegrity_rs as tr
    >>> s = tr.six_bar()
    >>> eq = tr.solve_equilibrium(s, s.rest_lengths)
    >>> bool(eq.converged)
    True
"""

from importlib.metadata import PackageNotFoundError, version

from tensegrity_rs._core import TensegrityInputError
from tensegrity_rs.datasets import (
    Openings,
    Pool,
    generate_pool,
    inverse_openings,
    label_openings,
    training_arrays,
)
from tensegrity_rs.equilibrium import (
    Equilibrium,
    energy,
    forces,
    solve_equilibrium,
    stiffness_matrix,
)
from tensegrity_rs.kinematics import IKResult, equilibrium_jacobian, inverse_kinematics
from tensegrity_rs.openings import (
    BestFit,
    PolytopeFit,
    RotationFit,
    best_fit,
    criterion_costs,
    fit_polytope,
    fit_with_rotation,
    fits,
    min_width_opening,
    narrowest_along,
    rotation_between,
    svd_opening,
    width,
)
from tensegrity_rs.passability import Reachable, min_rod_distance, narrowest_reachable
from tensegrity_rs.structure import Structure, load_structure, prism, six_bar

try:
    __version__ = version("tensegrity_rs")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0"

__all__ = [
    "BestFit",
    "Equilibrium",
    "IKResult",
    "Openings",
    "PolytopeFit",
    "Pool",
    "Reachable",
    "RotationFit",
    "Structure",
    "TensegrityInputError",
    "best_fit",
    "criterion_costs",
    "energy",
    "equilibrium_jacobian",
    "fit_polytope",
    "fit_with_rotation",
    "fits",
    "forces",
    "generate_pool",
    "inverse_kinematics",
    "inverse_openings",
    "label_openings",
    "load_structure",
    "min_rod_distance",
    "min_width_opening",
    "narrowest_along",
    "narrowest_reachable",
    "prism",
    "rotation_between",
    "six_bar",
    "solve_equilibrium",
    "stiffness_matrix",
    "svd_opening",
    "training_arrays",
    "width",
]
