"""Equilibrium sensitivities and inverse kinematics (paper eq. 4-6)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import DEFAULTS, floats, indices, integer, pair, real, structure_arg
from tensegrity_rs._summary import Summary, span
from tensegrity_rs.structure import Structure


def equilibrium_jacobian(
    structure: Structure,
    rest_lengths: ArrayLike,
    positions: ArrayLike,
    members: Sequence[int] | None = None,
) -> NDArray[np.float64]:
    """Sensitivity ``d r / d rho`` (n, 3, k) of a stable body-frame equilibrium.

    By the implicit function theorem, ``dr/drho = -H^-1 dg/drho`` with the Hessian ``H``
    of the energy, then moved into the body frame (centroid fixed, Kabsch alignment kept).
    ``members`` defaults to the actuated members. ``positions`` must be an equilibrium of
    ``rest_lengths`` (as :func:`solve_equilibrium` returns it): a largest net node force
    above ``max(1e-6 * largest member force |mu (l - rho)|, 1e-9)`` raises
    :class:`TensegrityInputError` naming ``positions``, as does an unstable equilibrium.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> tr.equilibrium_jacobian(s, s.rest_lengths, s.nominal_positions).shape
        (12, 3, 24)
    """
    structure = structure_arg(structure)
    chosen = structure.actuated_indices if members is None else indices(members, "members")
    if chosen.ndim != 1 or (chosen < 0).any():
        raise _core.TensegrityInputError("members: must be a 1-D sequence of indices >= 0")
    jac = _core.equilibrium_jacobian(
        structure._core,
        floats(rest_lengths, "rest_lengths"),
        floats(positions, "positions"),
        [int(k) for k in chosen],
    )
    return jac.reshape(structure.num_nodes, 3, len(chosen))


@dataclass(frozen=True, repr=False)
class IKResult(Summary):
    """Outcome of :func:`inverse_kinematics`: the closest stable result when unreachable."""

    rest_lengths: NDArray[np.float64]
    positions: NDArray[np.float64]
    output: NDArray[np.float64]
    residual: float
    iterations: int
    converged: bool
    stable: bool

    def _summary(self) -> dict[str, object]:
        return {
            "converged": bool(self.converged),
            "stable": bool(self.stable),
            "residual": f"{float(self.residual):.2g}",
            "iterations": int(self.iterations),
            "outputs": np.size(self.output),
            "rest_lengths": span(self.rest_lengths),
        }


def inverse_kinematics(
    structure: Structure,
    target: ArrayLike,
    output_matrix: ArrayLike,
    initial_rest_lengths: ArrayLike | None = None,
    *,
    tol: float = DEFAULTS["ik"]["tol"],
    max_iter: int = DEFAULTS["ik"]["max_iter"],
    min_rest_length: float = DEFAULTS["ik"]["min_rest_length"],
    bounds: tuple[float, float] | None = None,
) -> IKResult:
    """Actuated rest lengths whose stable equilibrium brings ``y = C r`` to ``target``.

    ``output_matrix`` C is (p, 3n) over the flat body-frame positions (see
    :meth:`Structure.output_matrix`); only actuated members change (``u = B rho``), the rest
    stay at ``initial_rest_lengths`` (nominal by default). Damped least squares
    (Levenberg-Marquardt) with implicit-function sensitivities; every trial is solved
    warm-started from the last equilibrium so the robot stays on one branch, and accepted
    only when converged, stable, with every cable taut and no two rods closer than two
    ``rod_radius``. Actuated rest lengths stay within ``bounds`` (default the structure's
    ``actuator_limits``) and at least ``min_rest_length``. An unreachable target returns
    the closest valid result with its residual; ``stable`` is False when the start itself
    is not valid (then nothing moves).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> c = s.output_matrix([0], axes=[2])
        >>> z0 = s.nominal_positions[0, 2]
        >>> result = tr.inverse_kinematics(s, [z0 - 0.02], c)
        >>> bool(result.converged), bool(result.stable)
        (True, True)
    """
    structure = structure_arg(structure)
    rest = structure.rest_lengths if initial_rest_lengths is None else initial_rest_lengths
    c = floats(output_matrix, "output_matrix")
    y = floats(target, "target").reshape(-1)
    if c.ndim != 2 or c.shape != (y.size, 3 * structure.num_nodes):
        raise _core.TensegrityInputError(
            f"output_matrix: must have shape ({y.size}, {3 * structure.num_nodes}), got {c.shape}"
        )
    out = _core.inverse_kinematics(
        structure._core,
        y,
        c,
        floats(rest, "initial_rest_lengths"),
        real(tol, "tol"),
        integer(max_iter, "max_iter"),
        real(min_rest_length, "min_rest_length"),
        None if bounds is None else pair(bounds, "bounds"),
    )
    return IKResult(**out)
