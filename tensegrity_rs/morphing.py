"""Certified morphing: configurations verified to fit an opening, or a clear "cannot fit"."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import ITER_MAX, floats, integer
from tensegrity_rs._checks import threads as _threads
from tensegrity_rs.openings import check_openings
from tensegrity_rs.structure import Structure

if TYPE_CHECKING:
    from tensegrity_rs.datasets import Pool

Proposer = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
"""Maps openings, directions (K, 3) and widths (K,), to full rest lengths (K, m)."""


@dataclass(frozen=True)
class MorphResult:
    """Per opening: the verified configuration, or the narrowest stable one when unfit.

    ``source`` says where it came from: ``proposal`` (fitted as proposed), ``repaired``,
    ``fallback``, ``fallback_repaired`` or ``cannot_fit``. ``clearance`` is ``h - width``.
    """

    rest_lengths: NDArray[np.float64]
    positions: NDArray[np.float64]
    width: NDArray[np.float64]
    clearance: NDArray[np.float64]
    fitted: NDArray[np.bool_]
    stable: NDArray[np.bool_]
    source: NDArray[np.str_]
    iterations: NDArray[np.int64]


def certify(
    structure: Structure,
    proposals: ArrayLike,
    directions: ArrayLike,
    widths: ArrayLike,
    *,
    fallbacks: ArrayLike | None = None,
    margin: float = 0.01,
    bounds: tuple[float, float] | None = None,
    max_iter: int = 40,
    threads: int | None = None,
) -> MorphResult:
    """Verifies or repairs proposed full rest lengths (K, m) for openings (a, h).

    Each proposal is solved from the nominal shape and checked (converged, stable, width
    along ``a`` at most ``h``). A failed check is repaired: Levenberg-Marquardt on the
    actuated rest lengths with implicit-function sensitivities, each step solved
    warm-started (quasi-static), aiming at ``(1 - margin) h``. Then the same from
    ``fallbacks`` (e.g. the nearest fitting pool configuration). ``bounds`` limits every
    actuated rest length (actuator range; default: positive, unbounded). Runs in Rust on
    ``threads`` std threads.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> a = np.array([0.0, 0.0, 1.0])
        >>> h = 0.9 * tr.width(s.nominal_positions, a)
        >>> out = certify(s, s.rest_lengths[None], a[None], [h])
        >>> bool(out.fitted[0]), str(out.source[0]), bool(out.clearance[0] >= 0)
        (True, 'repaired', True)
    """
    m = structure.num_members
    rest = np.atleast_2d(floats(proposals, "proposals"))
    if rest.ndim != 2 or rest.shape[1] != m:
        raise _core.TensegrityInputError(f"proposals: must have shape (K, {m}), got {rest.shape}")
    a, h = check_openings(directions, widths)
    if a.shape[0] != rest.shape[0]:
        raise _core.TensegrityInputError(
            f"widths: need one opening per proposal ({rest.shape[0]}), got {a.shape[0]}"
        )
    back = None
    if fallbacks is not None:
        back = np.atleast_2d(floats(fallbacks, "fallbacks"))
    low, high = bounds if bounds is not None else (1e-3, np.inf)
    out = _core.certify(
        structure._core, rest, back, a, h, float(margin),
        integer(max_iter, "max_iter", 0, ITER_MAX), (float(low), float(high)), _threads(threads),
    )  # fmt: skip
    source = np.array(out.pop("source"))
    return MorphResult(clearance=h - out["width"], source=source, **out)


def pool_proposer(
    pool: Pool, *, clearance: float = 0.0, criterion: str = "rest_lengths"
) -> Proposer:
    """Proposes, for each opening, the best fitting usable pool configuration (eq. 10).

    Openings that nothing in the pool fits get the nominal rest lengths (certification
    then tries to repair them). Use it as the fallback of :func:`certify`.

    Example:
        >>> import tensegrity_rs as tr
        >>> pool = tr.generate_pool(tr.six_bar(), 64, progress=False)
        >>> propose = pool_proposer(pool)
        >>> propose(np.array([[0.0, 0, 1]]), np.array([0.5])).shape
        (1, 30)
    """
    from tensegrity_rs.openings import best_fit

    rest, positions, usable = pool.rest_lengths(), pool.positions(), pool.usable
    structure = pool.structure

    def propose(directions: NDArray[np.float64], widths: NDArray[np.float64]) -> NDArray:
        fit = best_fit(structure, rest, positions, directions, widths, criterion=criterion,
                       usable=usable, clearance=clearance)  # fmt: skip
        out = np.tile(structure.rest_lengths, (len(fit.index), 1))
        out[fit.fitted] = rest[fit.index[fit.fitted]]
        return out

    return propose
