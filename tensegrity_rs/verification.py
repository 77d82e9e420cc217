"""FK verification (the paper's criterion 9), below training and evaluation.

A prediction is accurate when its rest lengths, solved from the nominal configuration, give
a converged, stable equilibrium whose width along the opening's normal is at most ``h``.
Training measures it during training (early stopping) and evaluation reports it.

Example:
    >>> import numpy as np, tensegrity_rs as tr
    >>> s = tr.six_bar()
    >>> u = np.full((2, 24), 0.25)
    >>> chk = fk_verify(s, u, [[0, 0, 1.0], [0, 0, 1.0]], [0.6, 0.3])
    >>> chk.accurate.tolist()
    [True, False]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs.equilibrium import solve_equilibrium
from tensegrity_rs.openings import check_openings, width
from tensegrity_rs.structure import Structure


@dataclass(frozen=True)
class FitCheck:
    """Per-opening result of :func:`fk_verify`: the solved shape and the criterion parts."""

    accurate: NDArray[np.bool_]
    converged: NDArray[np.bool_]
    stable: NDArray[np.bool_]
    width: NDArray[np.float64]
    positions: NDArray[np.float64]


def fk_verify(
    structure: Structure,
    rest_lengths: ArrayLike,
    directions: ArrayLike,
    widths: ArrayLike,
    *,
    threads: int | None = None,
) -> FitCheck:
    """Solve FK from the nominal shape for actuated rest lengths (B, k) and test the fit.

    Identical rest-length rows are solved once (a classifier predicts few distinct ones);
    all the rest go to a single batched :func:`solve_equilibrium` call.

    Example: see the module docstring.
    """
    u = np.atleast_2d(np.asarray(rest_lengths, dtype=np.float64))
    a, h = check_openings(directions, widths)
    k = len(structure.actuated_indices)
    if u.shape != (len(h), k):
        raise _core.TensegrityInputError(
            f"rest_lengths: must have shape ({len(h)}, {k}) (one actuated row per opening), "
            f"got {u.shape}"
        )
    if not np.isfinite(u).all():
        raise _core.TensegrityInputError("rest_lengths: must be finite")
    unique, inverse = np.unique(u, axis=0, return_inverse=True)
    eq = solve_equilibrium(structure, structure.full_rest_lengths(unique), threads=threads)
    inverse = inverse.reshape(-1)
    pos = eq.positions[inverse]
    w = width(pos, a, paired=True, threads=threads)
    conv, stab = eq.converged[inverse], eq.stable[inverse]
    return FitCheck(conv & stab & (w <= h), conv, stab, w, pos)


def fk_accuracy(
    structure: Structure, rest_lengths: ArrayLike, directions: ArrayLike, widths: ArrayLike
) -> NDArray[np.float64]:
    """FK-verified accuracy of each of R predictors: rest lengths (R, K, k) on K openings.

    All R*K solves go to one :func:`fk_verify` call.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> fk_accuracy(s, np.full((1, 2, 24), 0.25), [[0, 0, 1.0]] * 2, [0.6, 0.3]).tolist()
        [0.5]
    """
    u = np.asarray(rest_lengths, dtype=np.float64)
    if u.ndim != 3:
        raise _core.TensegrityInputError(f"rest_lengths: must be (R, K, k), got {u.shape}")
    r, kk = u.shape[:2]
    a, h = check_openings(directions, widths)
    chk = fk_verify(structure, u.reshape(r * kk, -1), np.tile(a, (r, 1)), np.tile(h, r))
    return chk.accurate.reshape(r, kk).mean(axis=1)


def difficulty(
    structure: Structure,
    directions: ArrayLike,
    widths: ArrayLike,
    tightest_width: ArrayLike | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Slack ``h / w_nominal(a)`` and tightness ``h / w_tightest(a)`` of openings.

    ``tightest_width`` (K,) is the narrowest width any pool configuration reaches along
    each normal (:func:`~tensegrity_rs.openings.narrowest_along`); without it the
    tightness is NaN.

    Example:
        >>> import tensegrity_rs as tr
        >>> d = difficulty(tr.six_bar(), [[0, 0, 1.0]], [0.3], tightest_width=[0.25])
        >>> round(float(d["tightness"][0]), 2), bool(d["slack"][0] < 1)
        (1.2, True)
    """
    a, h = check_openings(directions, widths)
    nominal = width(structure.nominal_positions, a)
    tight = np.full(len(h), np.nan) if tightest_width is None else np.asarray(tightest_width, float)
    if tight.shape != h.shape:
        raise _core.TensegrityInputError(
            f"tightest_width: must have shape {h.shape}, got {tight.shape}"
        )
    return {"slack": h / nominal, "tightness": h / tight}
