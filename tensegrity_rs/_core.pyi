"""Type stubs of the compiled module tensegrity_rs._core (opening geometry and fitting)."""

import numpy as np
from numpy.typing import NDArray

class TensegrityInputError(ValueError): ...

class Structure: ...

def widths(
    positions: NDArray[np.float64],
    num_nodes: int,
    directions: NDArray[np.float64],
    threads: int | None,
) -> NDArray[np.float64]:
    """(B, D) widths of (B, n, 3) positions along (D, 3) directions (normalised)."""

def svd_openings(
    positions: NDArray[np.float64], num_nodes: int, threads: int | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """((B, 3) directions, (B,) widths) of the SVD openings of (B, n, 3) positions."""

def min_width_openings(
    positions: NDArray[np.float64], num_nodes: int, threads: int | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """((B, 3) directions, (B,) widths) of the exact minimum-width openings."""

def fit_polytope(
    positions: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """Shortest translation (3,) placing every node in ``A y <= b``, or None."""

def criterion_costs(
    structure: Structure,
    pool_rest_lengths: NDArray[np.float64],
    pool_positions: NDArray[np.float64],
    criterion: str,
) -> NDArray[np.float64]:
    """(N,) best-fit costs ('rest_lengths' or 'shape')."""

def best_fit(
    structure: Structure,
    pool_rest_lengths: NDArray[np.float64],
    pool_positions: NDArray[np.float64],
    directions: NDArray[np.float64],
    widths: NDArray[np.float64],
    criterion: str,
    usable: NDArray[np.bool_] | None,
    threads: int | None,
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """((K,) pool index or -1, (K,) width along the normal or NaN) for K openings."""

def narrowest_along(
    pool_positions: NDArray[np.float64],
    num_nodes: int,
    directions: NDArray[np.float64],
    usable: NDArray[np.bool_] | None,
    threads: int | None,
) -> NDArray[np.float64]:
    """(K,) smallest width any usable pool configuration reaches along each direction."""
