"""Openings: widths (eq. 9), SVD and exact minimum-width openings (eq. 11), direct fitting
of openings to a pool (eq. 10) and fitting into a convex polytope (eq. 8).

An opening is the slab between two parallel planes with unit normal ``a`` and gap ``h``; a
configuration (n, 3) fits when its width ``max_k a.r_k - min_k a.r_k`` is at most ``h``.
Directions need not be unit length (they are normalised) but must be nonzero and finite.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import flags, floats, real, structure_arg
from tensegrity_rs._checks import threads as _threads
from tensegrity_rs._summary import Summary, share, span
from tensegrity_rs.structure import Structure

Criterion = Literal["rest_lengths", "shape"]


def _error(message: str) -> _core.TensegrityInputError:
    return _core.TensegrityInputError(message)


def _configurations(positions: ArrayLike, name: str = "positions") -> NDArray[np.float64]:
    """Positions as a float64 array of shape (n, 3) or (B, n, 3), n >= 1."""
    x = floats(positions, name)
    if x.ndim not in (2, 3) or x.shape[-1] != 3 or x.shape[-2] == 0:
        raise _error(f"{name}: must have shape (n, 3) or (B, n, 3) with n >= 1, got {x.shape}")
    return x


def _directions(direction: ArrayLike, name: str = "direction") -> NDArray[np.float64]:
    """Directions as a float64 array of shape (3,) or (D, 3)."""
    d = floats(direction, name)
    if d.ndim not in (1, 2) or d.shape[-1] != 3:
        raise _error(f"{name}: must have shape (3,) or (D, 3), got {d.shape}")
    return d


def unit_directions(directions: ArrayLike, name: str = "directions") -> NDArray[np.float64]:
    """Normalised (K, 3) directions; a zero or non-finite direction is an error naming
    the argument ``name`` (the rule is the core's, ``geometry::unit_directions``).

    Example:
        >>> unit_directions([[0, 0, 2.0]]).tolist()
        [[0.0, 0.0, 1.0]]
    """
    return _core.unit_directions(_rows(directions, name), name)


def check_openings(
    directions: ArrayLike, widths: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validated openings: unit normals (K, 3) and widths (K,) from (K, 3)|(3,) and (K,)|().

    A zero or non-finite normal, a count mismatch, or a non-finite or non-positive width
    raises :class:`TensegrityInputError` (the rule is the core's,
    ``fitting::check_openings``).

    Example:
        >>> a, h = check_openings([[0.0, 0.0, 2.0]], [0.4])
        >>> a.tolist(), h.tolist()
        ([[0.0, 0.0, 1.0]], [0.4])
    """
    a = _rows(directions, "directions")
    h = np.atleast_1d(floats(widths, "widths"))
    if h.ndim != 1:
        raise _error(f"widths: must have shape ({a.shape[0]},), got {h.shape}")
    return _core.check_openings(a, h), h


def _rows(directions: ArrayLike, name: str) -> NDArray[np.float64]:
    """(K, 3) float rows from (K, 3) or (3,)."""
    a = np.atleast_2d(floats(directions, name))
    if a.ndim != 2 or a.shape[1] != 3:
        raise _error(f"{name}: must have shape (K, 3), got {a.shape}")
    return a


def width(
    positions: ArrayLike,
    direction: ArrayLike,
    *,
    paired: bool = False,
    threads: int | None = None,
) -> float | NDArray[np.float64]:
    """Width of configurations along directions (eq. 9): ``max a.r - min a.r``.

    ``positions`` is (n, 3) or (B, n, 3) and ``direction`` (3,) or (D, 3) (normalised
    here). The result has shape ``batch(positions) + batch(direction)``: a float for one
    configuration and one direction, (B,), (D,) or (B, D) otherwise. With ``paired=True``
    configuration b is measured along direction b only: (B, n, 3) and (B, 3) give (B,).

    Example:
        >>> import numpy as np, tensegrity_rs as tr
        >>> cube = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        >>> round(tr.width(cube, [0, 0, 2]), 12), round(tr.width(cube, [1, 1, 0]), 12)
        (1.0, 1.414213562373)
        >>> tr.width(np.stack([cube, 2 * cube]), [[0, 0, 1], [1, 0, 0]], paired=True).tolist()
        [1.0, 2.0]
    """
    x, d = _configurations(positions), _directions(direction)
    if paired:  # the count check (one direction per configuration) is the core's
        return _core.widths(x, x.shape[-2], d.reshape(-1, 3), _threads(threads), paired=True)
    out = _core.widths(x, x.shape[-2], d.reshape(-1, 3), _threads(threads))
    shape = x.shape[:-2] + d.shape[:-1]
    return float(out[0, 0]) if shape == () else out.reshape(shape)


def fits(
    positions: ArrayLike, direction: ArrayLike, h: ArrayLike, *, threads: int | None = None
) -> bool | NDArray[np.bool_]:
    """Whether configurations pass through openings of normal ``direction`` and gap ``h``.

    Shapes as for :func:`width`; ``h`` (finite, > 0) broadcasts against the result.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> tr.fits(s.nominal_positions, [0, 0, 1], [0.4, 0.6]).tolist()
        [False, True]
    """
    gap = floats(h, "h")
    if not np.all(np.isfinite(gap) & (gap > 0)):
        raise _error(f"h: every gap must be finite and > 0, got {gap}")
    w = np.asarray(width(positions, direction, threads=threads))
    try:
        result = w <= gap
    except ValueError:  # shapes that do not broadcast
        raise _error(
            f"h: shape {gap.shape} does not broadcast against the widths' shape {w.shape}"
        ) from None
    return bool(result) if result.ndim == 0 else result


def _opening(
    positions: ArrayLike, threads: int | None, core: object
) -> tuple[NDArray[np.float64], float | NDArray[np.float64]]:
    x = _configurations(positions)
    dirs, widths = core(x, x.shape[-2], _threads(threads))  # type: ignore[operator]
    if x.ndim == 2:
        return dirs[0], float(widths[0])
    return dirs, widths


def svd_opening(
    positions: ArrayLike, *, threads: int | None = None
) -> tuple[NDArray[np.float64], float | NDArray[np.float64]]:
    """The SVD opening (eq. 11): the direction of least spread of the centred positions
    (smallest singular value) and the width along it.

    ``positions`` (n, 3) gives ((3,), float); (B, n, 3) gives ((B, 3), (B,)). Directions
    are unit, signed so that their first nonzero component is positive. Not the narrowest
    opening in general: see :func:`min_width_opening`.

    Example:
        >>> import numpy as np, tensegrity_rs as tr
        >>> slab = np.array([[x, y, 0.1 * z] for x in (0, 2) for y in (0, 1) for z in (0, 1)])
        >>> a, w = tr.svd_opening(slab)
        >>> a.tolist(), round(w, 12)
        ([0.0, 0.0, 1.0], 0.1)
    """
    return _opening(positions, threads, _core.svd_openings)


def min_width_opening(
    positions: ArrayLike, *, threads: int | None = None
) -> tuple[NDArray[np.float64], float | NDArray[np.float64]]:
    """The exact narrowest opening: the direction of minimum width and that width.

    Exact, not sampled: the minimum is attained at a face normal of the convex hull or at
    the cross product of two hull edges, and every such candidate is checked. Shapes and
    signs as for :func:`svd_opening`.

    Example:
        >>> import numpy as np, tensegrity_rs as tr
        >>> s = 2 ** -0.5  # regular tetrahedron of edge 1: width 1/sqrt(2)
        >>> tet = [[0, 0, 0], [s, s, 0], [s, 0, s], [0, s, s]]
        >>> round(tr.min_width_opening(tet)[1], 12) == round(s, 12)
        True
        >>> round(tr.min_width_opening(tr.six_bar().nominal_positions)[1], 4)
        0.4226
    """
    return _opening(positions, threads, _core.min_width_openings)


@dataclass(frozen=True, repr=False)
class PolytopeFit(Summary):
    """Result of :func:`fit_polytope`.

    ``fits`` says whether some translation places every node in ``A y <= b``;
    ``translation`` (3,) is the shortest such translation (None when it does not fit) and
    ``max_constraint`` the largest ``A_i (r_k + t) - b_i`` after translating (<= 0 up to
    rounding; NaN when it does not fit).
    """

    fits: bool
    translation: NDArray[np.float64] | None
    max_constraint: float

    def _summary(self) -> dict[str, object]:
        if self.translation is None:
            return {"fits": False}
        t = self.translation
        return {
            "fits": True,
            "translation": f"({t[0]:+.4g}, {t[1]:+.4g}, {t[2]:+.4g})",
            "distance": f"{np.linalg.norm(t):.4g}",
            "max_constraint": f"{self.max_constraint:.2g}",
        }


def fit_polytope(positions: ArrayLike, A: ArrayLike, b: ArrayLike) -> PolytopeFit:  # noqa: N803
    """Fit a configuration (n, 3) into the convex polytope ``{y : A y <= b}`` by the
    shortest translation, orientation kept (eq. 8).

    ``A`` is (r, 3) and ``b`` (r,). The QP ``min |t|^2 s.t. A t <= b - max_k A r_k`` is solved
    exactly in Rust by enumerating active sets of at most three faces (see the Rust
    ``fit_polytope`` for why this beats an iterative solver here).

    Example:
        >>> import numpy as np, tensegrity_rs as tr
        >>> A = np.vstack([np.eye(3), -np.eye(3)])  # the unit box [-1, 1]^3
        >>> fit = tr.fit_polytope([[1.5, 0, 0], [0, 0, 0]], A, np.ones(6))
        >>> fit.fits, fit.translation.tolist()
        (True, [-0.5, 0.0, 0.0])
        >>> tr.fit_polytope([[-1.5, 0, 0], [1.5, 0, 0]], A, np.ones(6)).fits
        False
    """
    x = _configurations(positions)
    if x.ndim != 2:
        raise _error(f"positions: must have shape (n, 3), got {x.shape}")
    a = floats(A, "A")
    if a.ndim != 2 or a.shape[1] != 3:
        raise _error(f"A: must have shape (r, 3), got {a.shape}")
    bb = floats(b, "b")
    if bb.shape != (a.shape[0],):
        raise _error(f"b: must have shape ({a.shape[0]},) to match A, got {bb.shape}")
    t = _core.fit_polytope(x, a, bb)
    if t is None:
        return PolytopeFit(False, None, float("nan"))
    return PolytopeFit(True, t, float(((x + t) @ a.T - bb).max()))


@dataclass(frozen=True, repr=False)
class BestFit(Summary):
    """Result of :func:`best_fit` for K openings.

    ``index`` (K,) is the chosen pool configuration (-1 where nothing fits), ``width`` (K,)
    its width along the opening's normal (NaN where nothing fits), ``fitted`` (K,) whether
    something fits and ``num_unfitted`` how many openings found nothing.
    """

    index: NDArray[np.int64]
    width: NDArray[np.float64]
    fitted: NDArray[np.bool_]
    num_unfitted: int

    def _summary(self) -> dict[str, object]:
        return {
            "openings": len(self.fitted),
            "fitted": share(self.fitted),
            "configurations": len(np.unique(self.index[self.fitted])),
            "width": span(self.width[self.fitted]),
        }


def _pool(
    structure: Structure, pool_rest_lengths: ArrayLike, pool_positions: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n, m = structure_arg(structure).num_nodes, structure.num_members
    x = floats(pool_positions, "pool_positions")
    if x.ndim != 3 or x.shape[1:] != (n, 3):
        raise _error(f"pool_positions: must have shape (N, {n}, 3), got {x.shape}")
    if x.shape[0] == 0:
        raise _error("pool_positions: the pool is empty")
    rest = floats(pool_rest_lengths, "pool_rest_lengths")
    if rest.shape != (x.shape[0], m):
        raise _error(
            f"pool_rest_lengths: must have shape ({x.shape[0]}, {m}) to match "
            f"pool_positions, got {rest.shape}"
        )
    return rest, x


def _usable(usable: ArrayLike | None, count: int) -> NDArray[np.bool_] | None:
    if usable is None:
        return None
    u = flags(usable, "usable")
    if u.shape != (count,):
        raise _error(f"usable: must be a bool array of shape ({count},), got {u.shape}")
    return u


def criterion_costs(
    structure: Structure,
    pool_rest_lengths: ArrayLike,
    pool_positions: ArrayLike,
    criterion: Criterion = "rest_lengths",
) -> NDArray[np.float64]:
    """(N,) cost of each pool configuration under the best-fit criterion (lower is better).

    ``"rest_lengths"``: Euclidean distance of the actuated rest lengths to nominal (the
    authors' published code); ``"shape"``: Frobenius distance of the body-frame positions
    to the nominal shape (the paper's text).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> rest = s.full_rest_lengths([[0.25] * 24, [0.26] * 24])
        >>> x = tr.solve_equilibrium(s, rest).positions
        >>> tr.criterion_costs(s, rest, x).round(6).tolist()
        [0.0, 0.04899]
    """
    rest, x = _pool(structure, pool_rest_lengths, pool_positions)
    return _core.criterion_costs(structure._core, rest, x, criterion)


def best_fit(
    structure: Structure,
    pool_rest_lengths: ArrayLike,
    pool_positions: ArrayLike,
    directions: ArrayLike,
    widths: ArrayLike,
    *,
    criterion: Criterion = "rest_lengths",
    usable: ArrayLike | None = None,
    clearance: float = 0.0,
    threads: int | None = None,
) -> BestFit:
    """Direct fitting (eq. 10): label each opening with the lowest-cost pool configuration
    that fits it.

    ``pool_rest_lengths`` (N, m) and ``pool_positions`` (N, n, 3) (body frame) are the pool;
    ``usable`` (N,) bool (default all) masks it, e.g. ``Equilibrium.ok``. ``directions``
    (K, 3) and ``widths`` (K,) (finite, > 0) are the openings. A configuration fits opening
    k when its width along the normal is at most ``(1 - clearance) * widths[k]``. Ties in
    cost go to the lower pool index. Runs in Rust on ``threads`` threads without the GIL.

    Example:
        >>> import numpy as np, tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> rest = s.full_rest_lengths(np.linspace(0.22, 0.28, 5)[:, None].repeat(24, 1))
        >>> x = tr.solve_equilibrium(s, rest).positions
        >>> tr.width(x, [0, 0, 1]).round(3).tolist()
        [0.463, 0.466, 0.47, 0.473, 0.476]
        >>> fit = tr.best_fit(s, rest, x, [[0, 0, 1], [0, 0, 1], [0, 0, 1]], [0.6, 0.468, 0.45])
        >>> fit.index.tolist(), fit.num_unfitted
        ([2, 1, -1], 1)
    """
    rest, x = _pool(structure, pool_rest_lengths, pool_positions)
    d = floats(directions, "directions")
    if d.ndim != 2 or d.shape[1] != 3:
        raise _error(f"directions: must have shape (K, 3), got {d.shape}")
    h = floats(widths, "widths")
    if h.shape != (d.shape[0],):
        raise _error(f"widths: must have shape ({d.shape[0]},) to match directions, got {h.shape}")
    c = real(clearance, "clearance")
    if not 0.0 <= c < 1.0:
        raise _error(f"clearance: must be in [0, 1), got {clearance}")
    if not np.all(np.isfinite(h) & (h > 0)):
        raise _error("widths: every width must be finite and > 0")
    index, width_along = _core.best_fit(
        structure._core,
        rest,
        x,
        d,
        np.ascontiguousarray((1.0 - c) * h),
        criterion,
        _usable(usable, x.shape[0]),
        _threads(threads),
    )
    fitted = index >= 0
    return BestFit(index, width_along, fitted, int((~fitted).sum()))


def narrowest_along(
    pool_positions: ArrayLike,
    directions: ArrayLike,
    usable: ArrayLike | None = None,
    *,
    threads: int | None = None,
) -> float | NDArray[np.float64]:
    """The smallest width any usable pool configuration (N, n, 3) reaches along each
    direction (3,) or (K, 3): a float or (K,).

    Exact pruning by each configuration's exact minimum width makes it much faster than
    the full N x K scan.

    Example:
        >>> import numpy as np, tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> rest = s.full_rest_lengths(np.linspace(0.22, 0.28, 5)[:, None].repeat(24, 1))
        >>> x = tr.solve_equilibrium(s, rest).positions
        >>> bool(tr.narrowest_along(x, [0, 0, 1]) == tr.width(x, [0, 0, 1]).min())
        True
    """
    x = _configurations(pool_positions, "pool_positions")
    if x.ndim != 3:
        raise _error(f"pool_positions: must have shape (N, n, 3), got {x.shape}")
    if x.shape[0] == 0:
        raise _error("pool_positions: the pool is empty")
    d = _directions(directions, "directions")
    out = _core.narrowest_along(
        x, x.shape[1], d.reshape(-1, 3), _usable(usable, x.shape[0]), _threads(threads)
    )
    return float(out[0]) if d.ndim == 1 else out


@dataclass(frozen=True, repr=False)
class RotationFit(Summary):
    """Result of :func:`fit_with_rotation` (the paper's eq. 7, rotations allowed).

    ``rotation`` (..., 3, 3) turns the configuration's narrowest direction onto ``a`` (the
    smallest such rotation); ``rotated`` holds the turned positions, whose width along ``a``
    is ``min_width``.
    """

    fits: NDArray[np.bool_]
    min_width: NDArray[np.float64]
    rotation: NDArray[np.float64]
    rotated: NDArray[np.float64]

    def _summary(self) -> dict[str, object]:
        turn = np.trace(self.rotation, axis1=-2, axis2=-1)
        angle = np.degrees(np.arccos(np.clip((turn - 1) / 2, -1.0, 1.0)))
        head = {"fits": share(self.fits)}
        if np.ndim(self.fits):
            head = {"configurations": self.fits.size, **head}
        return head | {"min_width": span(self.min_width), "rotation_deg": span(angle, ".3g")}


def _axis(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """One unit (3,) direction; any other shape, zero or non-finite is an error."""
    a = floats(value, name)
    if a.shape != (3,):
        raise _error(f"{name}: must have shape (3,), got {a.shape}")
    return unit_directions(a, name)[0]


def rotation_between(source: ArrayLike, target: ArrayLike) -> NDArray[np.float64]:
    """The smallest rotation (3, 3) taking the unit axis ``source`` to ``+-target``.

    An opening's normal has no sign, so the nearer of ``target`` and ``-target`` is used.

    Example:
        >>> r = rotation_between([1.0, 0, 0], [0, 0, 1.0])
        >>> np.round(r @ [1.0, 0, 0], 12).tolist()
        [0.0, 0.0, 1.0]
    """
    u, v = (_axis(value, name) for value, name in ((source, "source"), (target, "target")))
    if u @ v < 0:
        v = -v
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(u @ v)
    if s < 1e-15:
        return np.eye(3)
    return _rodrigues(axis / s, s, c)


def rotation_about(axis: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    """The rotation (3, 3) by ``angle`` (radians) about the unit ``axis``.

    Example:
        >>> np.round(rotation_about(np.array([0.0, 0, 1]), np.pi / 2) @ [1.0, 0, 0], 12).tolist()
        [0.0, 1.0, 0.0]
    """
    return _rodrigues(axis, np.sin(angle), np.cos(angle))


def _rodrigues(k: NDArray[np.float64], sin: float, cos: float) -> NDArray[np.float64]:
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + sin * kx + (1 - cos) * kx @ kx


def fit_with_rotation(
    positions: ArrayLike, direction: ArrayLike, h: float, *, threads: int | None = None
) -> RotationFit:
    """Whether configurations pass an opening when they may also turn (eq. 7).

    A configuration passes when its exact minimum width is at most ``h``; the rotation
    aligns its narrowest direction with the opening normal ``direction``.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> a = np.array([0.0, 0.0, 1.0])
        >>> fit = fit_with_rotation(s.nominal_positions, a, 0.43)
        >>> bool(tr.fits(s.nominal_positions, a, 0.43)), bool(fit.fits)
        (False, True)
        >>> round(tr.width(fit.rotated, a), 4)
        0.4226
    """
    x = _configurations(positions)
    a = _axis(direction, "direction")
    gap = real(h, "h")
    if not (np.isfinite(gap) and gap > 0):
        raise _error(f"h: must be finite and > 0, got {h}")
    narrow, w = min_width_opening(x, threads=threads)
    narrow, w = np.atleast_2d(narrow), np.atleast_1d(w)
    rotations = np.array([rotation_between(d, a) for d in narrow])
    flat = x.reshape(-1, x.shape[-2], 3)
    centred = flat - flat.mean(axis=1, keepdims=True)
    rotated = np.einsum("bij,bnj->bni", rotations, centred).reshape(x.shape)
    shape = x.shape[:-2]
    return RotationFit(
        fits=(w <= gap).reshape(shape),
        min_width=w.reshape(shape),
        rotation=rotations.reshape(shape + (3, 3)),
        rotated=rotated,
    )
