"""Type stubs of the compiled module ``tensegrity_rs._core`` (rust/src/python/)."""

from typing import Any

import numpy as np
from numpy.typing import NDArray

MAX_THREADS: int
"""The most worker threads a call takes (1024)."""
MAX_PRISM_STRUTS: int
"""The largest ``p`` of ``prism(p)`` (510): beyond it the prism is not stable for the solver."""

class TensegrityInputError(ValueError):
    """Bad input: the message names the argument and what is wrong with it."""

class Structure:
    def __init__(
        self,
        members: NDArray[np.int64],
        is_rod: NDArray[np.bool_],
        stiffness: NDArray[np.float64],
        rest_lengths: NDArray[np.float64],
        actuated: NDArray[np.bool_],
        initial_guess: NDArray[np.float64],
    ) -> None: ...
    @property
    def num_nodes(self) -> int: ...
    @property
    def num_members(self) -> int: ...
    @property
    def members(self) -> NDArray[np.int64]: ...
    @property
    def is_rod(self) -> NDArray[np.bool_]: ...
    @property
    def actuated(self) -> NDArray[np.bool_]: ...
    @property
    def stiffness(self) -> NDArray[np.float64]: ...
    @property
    def rest_lengths(self) -> NDArray[np.float64]: ...
    @property
    def nominal_positions(self) -> NDArray[np.float64]: ...
    def with_actuated(self, actuated: NDArray[np.bool_]) -> Structure: ...

def six_bar() -> Structure: ...
def prism(p: int) -> Structure: ...
def energy(
    structure: Structure, positions: NDArray[np.float64], rest_lengths: NDArray[np.float64]
) -> float: ...
def forces(
    structure: Structure, positions: NDArray[np.float64], rest_lengths: NDArray[np.float64]
) -> NDArray[np.float64]: ...
def stiffness_matrix(
    structure: Structure, positions: NDArray[np.float64], rest_lengths: NDArray[np.float64]
) -> NDArray[np.float64]: ...
def solve_equilibrium(
    structure: Structure,
    rest_lengths: NDArray[np.float64],
    initial: NDArray[np.float64] | None,
    tol: float,
    max_iter: int,
    threads: int | None,
    frame: str,
    dense_max_nodes: int,
) -> dict[str, Any]: ...
def equilibrium_jacobian(
    structure: Structure,
    rest_lengths: NDArray[np.float64],
    positions: NDArray[np.float64],
    members: list[int],
) -> NDArray[np.float64]: ...
def inverse_kinematics(
    structure: Structure,
    target: NDArray[np.float64],
    output_matrix: NDArray[np.float64],
    initial_rest_lengths: NDArray[np.float64],
    tol: float,
    max_iter: int,
    min_rest_length: float,
) -> dict[str, Any]: ...
def certify(
    structure: Structure,
    proposals: NDArray[np.float64],
    fallbacks: NDArray[np.float64] | None,
    directions: NDArray[np.float64],
    widths: NDArray[np.float64],
    margin: float,
    max_iter: int,
    bounds: tuple[float, float],
    threads: int | None,
) -> dict[str, Any]: ...
def replay_path(
    structure: Structure,
    path: NDArray[np.float64],
    direction: NDArray[np.float64],
    bounds: tuple[float, float],
) -> dict[str, Any]: ...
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

# Datasets (rust/src/python/dataset.rs). Pool columns: a dict with sample_id (N,) uint64,
# rest_lengths (N, m), positions (N, 3n), converged, stable (N,) bool, iterations (N,)
# uint32, residual, energy (N,) float64.
def structure_preset(name: str) -> Structure: ...
def shard_range(count: int, spec: str | None = None) -> tuple[int, int]: ...
def generate_pool_chunk(
    structure: Structure,
    spread: float,
    seed: int,
    start: int,
    stop: int,
    tol: float,
    max_iter: int,
    threads: int | None,
) -> dict[str, NDArray[Any]]: ...
def check_destination(argument: str, path: str, overwrite: bool) -> None: ...
def check_regular_file(argument: str, path: str) -> None: ...
def create_temp(argument: str, path: str) -> str: ...
def publish(argument: str, tmp: str, path: str, overwrite: bool) -> None: ...
def dataset_schema(kind: str, structure: Structure) -> list[tuple[str, str, bool]]: ...
def check_columns(
    argument: str, file: str, kind: str, structure: Structure, columns: list[tuple[str, str]]
) -> None: ...

# A table's columns by name (list columns 2-D, strings as lists), and the row-presence masks
# of the columns that have nulls.
_Columns = dict[str, Any]
_Valid = dict[str, NDArray[np.bool_]]

def seal_metadata(
    argument: str, text: str, structure: Structure, columns: _Columns, valid: _Valid
) -> str: ...
def verify_content(
    argument: str, file: str, text: str, structure: Structure, columns: _Columns, valid: _Valid
) -> None: ...
def pool_metadata(
    structure: Structure,
    spread: float,
    seed: int,
    count: int,
    shard_spec: str | None,
    tol: float,
    max_iter: int,
) -> str: ...
def parse_metadata(
    argument: str, file: str, text: str, kind: str, structure: Structure | None = None
) -> Structure: ...
def check_pool_identity(argument: str, labels: str, pool: str) -> None: ...
def sample_openings(
    structure: Structure,
    pool_positions: NDArray[np.float64],
    usable: NDArray[np.bool_],
    seed: int,
    start: int,
    stop: int,
    threads: int | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
def openings_settings(
    distribution: str,
    count: int,
    width_range: tuple[float, float] | None = None,
    max_draws: int | None = None,
) -> tuple[tuple[float, float], int] | None: ...
def parse_width_range(text: str) -> tuple[float, float]: ...
def sample_authors_openings(
    structure: Structure,
    pool_positions: NDArray[np.float64],
    usable: NDArray[np.bool_],
    seed: int,
    width_range: tuple[float, float],
    max_draws: int,
    clearance: float,
    cursor: tuple[int, int],
    start: int,
    stop: int,
    threads: int | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int, tuple[int, int]]: ...
def label_openings(
    structure: Structure,
    pool_rest_lengths: NDArray[np.float64],
    pool_positions: NDArray[np.float64],
    usable: NDArray[np.bool_],
    directions: NDArray[np.float64],
    widths: NDArray[np.float64],
    criterion: str,
    clearance: float,
    threads: int | None,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]: ...
def inverse_openings(
    structure: Structure, positions: NDArray[np.float64], method: str, threads: int | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
def openings_metadata(
    structure: Structure,
    pool_metadata: str,
    count: int,
    seed: int,
    shard_spec: str | None,
    criterion: str,
    clearance: float,
    distribution: str,
    width_range: tuple[float, float] | None = None,
    max_draws: int | None = None,
    candidates: tuple[int, int] | None = None,
) -> str: ...
def inverse_metadata(structure: Structure, pool_metadata: str, method: str) -> str: ...
