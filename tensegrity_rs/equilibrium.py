"""Forward kinematics: stable static equilibria by damped Newton in Rust (eq. 2-3)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import DEFAULTS, floats, integer, real, structure_arg
from tensegrity_rs._checks import threads as _threads
from tensegrity_rs._summary import Summary, share, span, tally
from tensegrity_rs.structure import Structure

SOLVER_DEFAULTS: dict[str, Any] = DEFAULTS["solver"]
"""The solver's defaults, as the Rust core defines them (``tol``, ``max_iter``, ...)."""

Frame = Literal["body", "solver"]
Method = Literal["lockstep", "reference"]


@dataclass(frozen=True, repr=False)
class Equilibrium(Summary):
    """Result of :func:`solve_equilibrium`; per-sample failure is data, not an exception.

    Batched input gives ``positions`` (B, n, 3) and the rest (B,); unbatched input gives
    (n, 3) and scalars. ``status`` is one of ``converged``, ``max_iterations``,
    ``line_search_failed``, ``diverged`` or ``cancelled``. ``slack`` is per member, (B, m)
    or (m,): True for a cable shorter than its rest length at ``positions`` (under the
    linear law it pushes, which no real cable does; under the tension-only law it is slack
    and carries nothing; rods are never flagged, and every cable of a diverged sample is);
    :attr:`taut` is True where no cable is. It prints as a summary (counts, shares,
    ranges), in a notebook as a table.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> tr.solve_equilibrium(s, s.rest_lengths)  # doctest: +ELLIPSIS
        Equilibrium(nodes=12, converged=True, stable=True, iterations=0, residual=..., energy=3.294)
    """

    positions: NDArray[np.float64]
    converged: NDArray[np.bool_]
    stable: NDArray[np.bool_]
    iterations: NDArray[np.int64]
    residual: NDArray[np.float64]
    energy: NDArray[np.float64]
    status: NDArray[np.str_]
    slack: NDArray[np.bool_]

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Converged and stable."""
        return self.converged & self.stable

    @property
    def taut(self) -> NDArray[np.bool_]:
        """No cable shorter than its rest length (see ``slack``), per sample."""
        return ~self.slack.any(axis=-1)

    def _summary(self) -> dict[str, object]:
        nodes = self.positions.shape[-2]
        if np.ndim(self.converged) == 0:
            slack = np.flatnonzero(self.slack).tolist()
            return (
                {
                    "nodes": nodes,
                    "converged": bool(self.converged),
                    "stable": bool(self.stable),
                    "iterations": int(self.iterations),
                    "residual": f"{float(self.residual):.2g}",
                    "energy": f"{float(self.energy):.4g}",
                }
                | ({"slack": slack} if slack else {})
                | ({} if self.status == "converged" else {"status": str(self.status)})
            )
        return {
            "samples": len(self.converged),
            "nodes": nodes,
            "converged": share(self.converged),
            "stable": share(self.stable),
            "iterations": span(self.iterations),
            "residual": span(self.residual, ".2g"),
            "energy": span(self.energy),
            "taut": share(self.taut),
            "status": tally(self.status),
        }


def solve_equilibrium(
    structure: Structure,
    rest_lengths: ArrayLike,
    initial: ArrayLike | None = None,
    *,
    tol: float = SOLVER_DEFAULTS["tol"],
    max_iter: int = SOLVER_DEFAULTS["max_iter"],
    threads: int | None = None,
    frame: Frame = SOLVER_DEFAULTS["frame"],
    dense_max_nodes: int = SOLVER_DEFAULTS["dense_max_nodes"],
    method: Method = SOLVER_DEFAULTS["method"],
) -> Equilibrium:
    """Stable equilibria for full rest-length vectors (m,) or (B, m), in member order.

    Damped Newton on the elastic energy with a rigid-body gauge, Levenberg shifts when the
    Hessian is indefinite and a backtracking line search; batches run on ``threads`` std
    threads (default: all cores) with the GIL released, and the result does not depend on
    the thread count. ``initial`` is None (the nominal shape), (n, 3) shared, or (B, n, 3).
    ``tol`` bounds the largest net node force. Positions come back in the body frame
    (centroid at the origin, rotated onto the nominal shape by Kabsch) unless
    ``frame="solver"``. Structures with more than ``dense_max_nodes`` nodes use the sparse
    Cholesky; the dense one takes at most 2048 nodes. ``max_iter`` is in ``[1, 2**32 - 1]``
    and ``threads`` None or in ``[1, 1024]``. Ctrl-C stops a long solve within about 50 ms
    (KeyboardInterrupt). ``method`` picks the dense path's linear algebra: ``"lockstep"``
    (the default) factors the samples of a batch four at a time, one per SIMD lane, for
    structures of at most 24 nodes (larger ones run the reference); ``"reference"`` is the
    one-sample faer factorisation it replaced. Both run the same Newton iteration and agree
    to round-off (positions within 1e-10, the same flags), not bit for bit.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> eq = tr.solve_equilibrium(s, s.rest_lengths)
        >>> bool(eq.converged), bool(eq.stable), eq.positions.shape
        (True, True, (12, 3))
    """
    structure = structure_arg(structure)
    rest = floats(rest_lengths, "rest_lengths")
    batched = rest.ndim == 2
    if rest.ndim not in (1, 2) or rest.shape[-1] != structure.num_members:
        raise _core.TensegrityInputError(
            f"rest_lengths: must have shape ({structure.num_members},) or "
            f"(B, {structure.num_members}), got {rest.shape}"
        )
    start = None
    if initial is not None:
        start = floats(initial, "initial")
        n = structure.num_nodes
        if start.shape not in ((n, 3),) and not (start.ndim == 3 and start.shape[1:] == (n, 3)):
            raise _core.TensegrityInputError(
                f"initial: must have shape ({n}, 3) or (B, {n}, 3), got {start.shape}"
            )
    out = _core.solve_equilibrium(
        structure._core,
        rest.reshape(-1, structure.num_members),
        start,
        real(tol, "tol"),
        integer(max_iter, "max_iter"),
        _threads(threads),
        frame,
        integer(dense_max_nodes, "dense_max_nodes"),
        method,
    )
    out["status"] = np.array(out["status"])
    if not batched:
        out = {k: v[0] for k, v in out.items()}
    return Equilibrium(**out)


def energy(structure: Structure, positions: ArrayLike, rest_lengths: ArrayLike) -> float:
    """Elastic energy ``sum 1/2 mu (l - rho)^2`` of one configuration (n, 3).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> round(tr.energy(s, s.nominal_positions, s.rest_lengths), 4)
        3.2941
    """
    return _core.energy(structure_arg(structure)._core, *_single(positions, rest_lengths))


def forces(
    structure: Structure, positions: ArrayLike, rest_lengths: ArrayLike
) -> NDArray[np.float64]:
    """Net force on every node (n, 3): minus the energy gradient (eq. 2-3).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> bool(abs(tr.forces(s, s.nominal_positions, s.rest_lengths)).max() < 1e-9)
        True
    """
    return _core.forces(structure_arg(structure)._core, *_single(positions, rest_lengths))


def stiffness_matrix(
    structure: Structure, positions: ArrayLike, rest_lengths: ArrayLike
) -> NDArray[np.float64]:
    """Tangent stiffness: the (3n, 3n) Hessian of the energy, node-major.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> tr.stiffness_matrix(s, s.nominal_positions, s.rest_lengths).shape
        (36, 36)
    """
    return _core.stiffness_matrix(structure_arg(structure)._core, *_single(positions, rest_lengths))


def _single(positions: ArrayLike, rest_lengths: ArrayLike) -> tuple[NDArray, NDArray]:
    return floats(positions, "positions"), floats(rest_lengths, "rest_lengths")
