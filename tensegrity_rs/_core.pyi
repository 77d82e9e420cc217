"""Type stubs of the compiled module ``tensegrity_rs._core`` (rust/src/python/)."""

import os
from collections.abc import Callable
from typing import Any, Literal, final

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAX_PRISM_STRUTS",
    "MAX_THREADS",
    "SPREAD_FRACTION",
    "Structure",
    "TensegrityInputError",
    "best_fit",
    "certify",
    "certify_windows",
    "check_columns",
    "check_destination",
    "check_openings",
    "check_pool_identity",
    "check_regular_file",
    "create_temp",
    "criterion_costs",
    "dataset_schema",
    "default_settings",
    "energy",
    "equilibrium_jacobian",
    "fit_polytope",
    "forces",
    "inverse_job",
    "inverse_kinematics",
    "min_rod_distance",
    "min_width_openings",
    "narrowest_along",
    "narrowest_reachable",
    "openings_job",
    "parse_metadata",
    "parse_width_range",
    "pool_job",
    "prism",
    "publish",
    "read_dataset",
    "read_structure_file",
    "replay_path",
    "seal_metadata",
    "six_bar",
    "slack_flags",
    "solve_equilibrium",
    "stiffness_matrix",
    "structure_from_spec",
    "svd_openings",
    "unit_directions",
    "verify_content",
    "widths",
    "window_excess",
    "write_structure_file",
]

MAX_THREADS: int
"""The most worker threads a call takes (1024)."""
MAX_PRISM_STRUTS: int
"""The largest ``p`` of ``prism(p)`` (510): beyond it the prism is not stable for the solver."""

SPREAD_FRACTION: float
"""Default actuator range and pool spread, a fraction of the smallest actuated rest length."""

class TensegrityInputError(ValueError):
    """Bad input: the message names the argument and what is wrong with it."""

@final
class Structure:
    def __new__(
        cls,
        members: NDArray[np.int64],
        is_rod: NDArray[np.bool_],
        stiffness: NDArray[np.float64],
        rest_lengths: NDArray[np.float64],
        actuated: NDArray[np.bool_],
        initial_guess: NDArray[np.float64],
        rod_radius: float | None = None,
        actuator_limits: tuple[float, float] | None = None,
    ) -> Structure: ...
    @staticmethod
    def from_nominal(
        members: NDArray[np.int64],
        is_rod: NDArray[np.bool_],
        stiffness: NDArray[np.float64],
        rest_lengths: NDArray[np.float64],
        actuated: NDArray[np.bool_],
        nominal_positions: NDArray[np.float64],
    ) -> Structure: ...
    def difference(self, other: Structure) -> str | None: ...
    @property
    def digest(self) -> str: ...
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
    @property
    def cable_law(self) -> Literal["linear", "tension_only"]: ...
    def with_cable_law(self, cable_law: Literal["linear", "tension_only"]) -> Structure: ...
    def with_rules(
        self, rod_radius: float | None = None, actuator_limits: tuple[float, float] | None = None
    ) -> Structure: ...
    @property
    def rod_radius(self) -> float: ...
    @property
    def actuator_limits(self) -> tuple[float, float]: ...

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
    frame: Literal["body", "solver"],
    dense_max_nodes: int,
    method: Literal["lockstep", "reference"],
) -> dict[str, Any]: ...
def slack_flags(
    structure: Structure, rest_lengths: NDArray[np.float64], positions: NDArray[np.float64]
) -> NDArray[np.bool_]: ...
def default_settings() -> dict[str, dict[str, Any]]:
    """The Rust defaults of every settings struct, by struct and field."""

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
    bounds: tuple[float, float] | None = None,
) -> dict[str, Any]: ...
def certify(
    structure: Structure,
    proposals: NDArray[np.float64],
    fallbacks: NDArray[np.float64] | None,
    directions: NDArray[np.float64],
    widths: NDArray[np.float64],
    margin: float,
    max_iter: int,
    bounds: tuple[float, float] | None,
    threads: int | None,
) -> dict[str, Any]: ...
def certify_windows(
    structure: Structure,
    proposals: NDArray[np.float64],
    fallbacks: NDArray[np.float64] | None,
    normals: NDArray[np.float64],
    faces: list[NDArray[np.float64]],
    offsets: list[NDArray[np.float64]],
    margin: float,
    max_iter: int,
    bounds: tuple[float, float] | None,
    threads: int | None,
) -> dict[str, Any]: ...
def window_excess(
    positions: NDArray[np.float64],
    nodes: int,
    normal: NDArray[np.float64],
    faces: NDArray[np.float64],
    offsets: NDArray[np.float64],
) -> dict[str, Any]: ...
def replay_path(
    structure: Structure,
    path: NDArray[np.float64],
    direction: NDArray[np.float64],
    bounds: tuple[float, float] | None,
) -> dict[str, Any]: ...
def narrowest_reachable(
    structure: Structure,
    directions: NDArray[np.float64],
    starts: NDArray[np.float64],
    margin: float,
    max_iter: int,
    bounds: tuple[float, float] | None,
    threads: int | None,
) -> dict[str, Any]: ...
def min_rod_distance(
    structure: Structure, positions: NDArray[np.float64], threads: int | None
) -> NDArray[np.float64]:
    """(B,) smallest distance between two rods' axes (segments) of (B, n, 3) positions."""

def widths(
    positions: NDArray[np.float64],
    num_nodes: int,
    directions: NDArray[np.float64],
    threads: int | None,
    paired: bool = False,
) -> NDArray[np.float64]:
    """(B, D) widths of (B, n, 3) positions along (D, 3) directions (normalised);
    ``paired``: (B,) widths of configuration b along direction b (D == B)."""

def unit_directions(directions: NDArray[np.float64], argument: str) -> NDArray[np.float64]:
    """(K, 3) unit directions; a zero or non-finite one is an error naming ``argument``."""

def check_openings(
    directions: NDArray[np.float64], widths: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(K, 3) unit normals of openings ((K, 3) directions, (K,) finite positive widths)."""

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
    criterion: Literal["rest_lengths", "shape"],
) -> NDArray[np.float64]:
    """(N,) best-fit costs ('rest_lengths' or 'shape')."""

def best_fit(
    structure: Structure,
    pool_rest_lengths: NDArray[np.float64],
    pool_positions: NDArray[np.float64],
    directions: NDArray[np.float64],
    widths: NDArray[np.float64],
    criterion: Literal["rest_lengths", "shape"],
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
def structure_from_spec(argument: str, spec: str) -> Structure:
    """``six-bar``, ``prism:P`` or a structure file's path; errors name ``argument``."""

def read_structure_file(path: str | os.PathLike[str]) -> Structure: ...
def write_structure_file(
    structure: Structure, path: str | os.PathLike[str], overwrite: bool
) -> None: ...
def read_dataset(
    argument: str,
    path: str,
    kinds: list[Literal["pool", "openings", "inverse"]],
    structure: Structure | None = None,
) -> tuple[Structure, _Made]:
    """Reads and checks a dataset file with the one Rust reader: (structure, made)."""

def check_destination(argument: str, path: str, overwrite: bool) -> None: ...
def check_regular_file(argument: str, path: str) -> None: ...
def create_temp(argument: str, path: str) -> str: ...
def publish(argument: str, tmp: str, path: str, overwrite: bool) -> None: ...
def dataset_schema(
    kind: Literal["pool", "openings", "inverse"], structure: Structure
) -> list[tuple[str, str, bool]]: ...
def check_columns(
    argument: str,
    file: str,
    kind: Literal["pool", "openings", "inverse"],
    structure: Structure,
    columns: list[tuple[str, str]],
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
def parse_metadata(
    argument: str, file: str, text: str, kind: str, structure: Structure | None = None
) -> Structure: ...
def check_pool_identity(argument: str, labels: str, pool: str) -> None: ...
def parse_width_range(text: str) -> tuple[float, float]: ...

# What a dataset job hands back: its columns, their row-presence masks and the metadata JSON
# sealed from them; the callback it calls with (done, total) after every chunk.
_Made = tuple[_Columns, _Valid, str]
_ProgressCallback = Callable[[int, int], object] | None

def pool_job(
    structure: Structure,
    count: int,
    spread: float,
    seed: int,
    shard: str | None,
    tol: float,
    max_iter: int,
    threads: int | None,
    keep_slack: bool,
    progress: _ProgressCallback = None,
) -> _Made: ...
def openings_job(
    structure: Structure,
    pool_columns: _Columns,
    pool_valid: _Valid,
    pool_metadata: str,
    count: int,
    seed: int,
    distribution: Literal["tight", "authors"],
    width_range: tuple[float, float] | None,
    max_draws: int | None,
    criterion: Literal["rest_lengths", "shape"],
    clearance: float,
    shard: str | None,
    directions: NDArray[np.float64] | None,
    widths: NDArray[np.float64] | None,
    threads: int | None,
    progress: _ProgressCallback = None,
) -> _Made: ...
def inverse_job(
    structure: Structure,
    pool_columns: _Columns,
    pool_valid: _Valid,
    pool_metadata: str,
    method: Literal["svd", "exact"],
    threads: int | None,
    progress: _ProgressCallback = None,
) -> _Made: ...
