"""The paper's authors' MATLAB robot files (``data_robot_*.mat``) as Structure arrays."""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import NDArray

from tensegrity_rs import _core

MATRICES = ("Cables", "Rods", "rest_lengths", "stiffness_coef")


FILE_FIELDS = {
    "members": "Cables",
    "stiffness": "stiffness_coef",
    "rest_lengths": "rest_lengths",
    "initial_guess": "nodes_position",
    "num_nodes": "nodes_position",
}
"""The file's key for each argument of ``Structure(...)``, to name it in the model's errors."""


def robot_arrays(path: str | os.PathLike[str]) -> dict[str, NDArray]:
    """The keyword arguments of ``Structure(...)`` for the robot in ``path`` (see
    :meth:`tensegrity_rs.Structure.from_matlab` for the layout).

    Example:
        >>> try:
        ...     robot_arrays("no-such.mat")
        ... except _core.TensegrityInputError as e:
        ...     print(e)
        structure: no-such.mat does not exist
    """
    try:
        import scipy.io
        import scipy.sparse
    except ImportError as e:
        raise _core.TensegrityInputError(
            f"{os.fspath(path)}: reading MATLAB files needs scipy "
            "(pip install tensegrity_rs[matlab])"
        ) from e
    name = os.fspath(path)

    def fail(field: str, problem: str) -> _core.TensegrityInputError:
        return _core.TensegrityInputError(f"{name}: {field}: {problem}")

    _core.check_regular_file("structure", name)  # a FIFO would block loadmat
    try:
        data = scipy.io.loadmat(name)
    except (OSError, ValueError, NotImplementedError, TypeError, scipy.io.matlab.MatReadError) as e:
        # what scipy raises on files that are not (readable) .mat files
        raise _core.TensegrityInputError(f"{name}: cannot be read ({e})") from None
    matrices = {}
    for key in (*MATRICES, "nodes_position"):
        if key not in data:
            raise fail(key, "is missing (the authors' files hold " + ", ".join(MATRICES)
                       + " and nodes_position)")  # fmt: skip
        value = data[key]
        if scipy.sparse.issparse(value):  # MATLAB's sparse() matrices
            value = value.toarray()
        if value.dtype.kind not in "biuf" or not np.isfinite(value).all():
            raise fail(key, "must be a matrix of finite numbers")
        matrices[key] = np.asarray(value, dtype=np.float64)
    n = matrices["Cables"].shape[0]
    for key in MATRICES:
        if matrices[key].shape != (n, n):
            raise fail(key, f"must be {n} x {n} (node by node), got {matrices[key].shape}")
    guess = matrices["nodes_position"]
    if guess.shape == (3, n):
        guess = guess.T
    elif guess.shape != (n, 3):
        raise fail("nodes_position", f"must be 3 x {n} or {n} x 3, got {guess.shape}")
    upper = np.triu_indices(n, 1)

    def joined(key: str) -> NDArray[np.bool_]:
        m = matrices[key] != 0
        if np.diag(m).any():
            raise fail(key, f"node {int(np.flatnonzero(np.diag(m))[0])} is joined to itself")
        return (m | m.T)[upper]

    cables, rods = joined("Cables"), joined("Rods")
    both = cables & rods
    if both.any():
        k = int(np.flatnonzero(both)[0])
        raise fail("Rods", f"nodes ({upper[0][k]}, {upper[1][k]}) are a cable and a rod")
    i = np.concatenate([upper[0][cables], upper[0][rods]])
    j = np.concatenate([upper[1][cables], upper[1][rods]])
    values = {}
    for key in ("rest_lengths", "stiffness_coef"):
        a, b = matrices[key][i, j], matrices[key][j, i]
        clash = (a != 0) & (b != 0) & (a != b)
        if clash.any():
            k = int(np.flatnonzero(clash)[0])
            raise fail(key, f"({i[k]}, {j[k]}) and ({j[k]}, {i[k]}) differ: {a[k]} and {b[k]}")
        missing = (a == 0) & (b == 0)
        if missing.any():  # a zero here is a forgotten entry far more often than a value
            k = int(np.flatnonzero(missing)[0])
            raise fail(key, f"no value for the member ({i[k]}, {j[k]})")
        values[key] = np.where(a != 0, a, b)
    is_rod = np.arange(len(i)) >= int(cables.sum())
    return {
        "members": np.column_stack([i, j]).astype(np.int64),
        "is_rod": is_rod,
        "stiffness": values["stiffness_coef"],
        "rest_lengths": values["rest_lengths"],
        "initial_guess": guess,
        "actuated": ~is_rod,
    }
