"""Certified morphing: configurations verified to fit an opening, or a clear "cannot fit".

A certificate is a rest-length path from the nominal shape, ``path`` (K, m) of full
rest-length vectors starting at the nominal ones: step 0 is solved from the nominal
positions, step k warm-started from step k-1's equilibrium, as a controller replays it
quasi-statically. Every step converged, is stable, has every cable taut (length at least
rest length) and every rest length within the actuator range; the last step fits the
opening. :func:`replay_path` re-checks a certificate from the path alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import DEFAULTS, flag, floats, integer, pair, real
from tensegrity_rs._checks import threads as _threads
from tensegrity_rs._summary import Summary, share, span, tally
from tensegrity_rs.openings import check_openings
from tensegrity_rs.structure import Structure

if TYPE_CHECKING:
    from tensegrity_rs.datasets import Pool
    from tensegrity_rs.predictor import Predictor

DEFAULT_BOUNDS: tuple[float, float] = DEFAULTS["morph"]["bounds"]
"""The Rust settings' widest actuator range (positive, unbounded); with ``bounds=None``
certification takes the structure's ``actuator_limits`` instead."""

SPREAD_FRACTION: float = _core.SPREAD_FRACTION
"""Default half-range of the actuated rest lengths as a fraction of the smallest actuated
nominal rest length: the six-bar's 0.25 +/- 0.1 (see :func:`default_spread`)."""

Proposer = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
"""Maps openings, directions (K, 3) and widths (K,), to full rest lengths (K, m)."""


@dataclass(frozen=True, repr=False)
class MorphResult(Summary):
    """Per opening: the verified configuration, or the narrowest valid one when unfit.

    ``source`` says where it came from: ``proposal`` (fitted as proposed), ``repaired``
    (including a proposal moved into the actuator range), ``fallback``,
    ``fallback_repaired`` or ``cannot_fit``. ``clearance`` is ``h - width``. ``path[i]``
    is opening i's certificate, (K_i, m) full rest lengths from nominal whose last row is
    ``rest_lengths[i]``; :func:`replay_path` reproduces ``positions[i]`` from it.
    ``stable`` says that every step of the path is valid (converged, stable, cables taut,
    within the bounds). ``slack`` (K, m) flags, per member, the cables of ``positions``
    shorter than their rest length (as in :class:`~tensegrity_rs.Equilibrium`; a certified
    configuration has none). ``limit`` (K,), filled by ``certify(..., explain=True)``: for
    each opening that could not fit, the narrowest width along its direction that any valid
    stable equilibrium within the rules was found to reach
    (:func:`~tensegrity_rs.passability.narrowest_reachable`), NaN where it fitted; empty
    when not asked for.
    """

    rest_lengths: NDArray[np.float64]
    positions: NDArray[np.float64]
    width: NDArray[np.float64]
    clearance: NDArray[np.float64]
    fitted: NDArray[np.bool_]
    stable: NDArray[np.bool_]
    source: NDArray[np.str_]
    iterations: NDArray[np.int64]
    path: tuple[NDArray[np.float64], ...]
    slack: NDArray[np.bool_]
    limit: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))

    def _summary(self) -> dict[str, object]:
        out = {
            "openings": len(self.fitted),
            "fitted": share(self.fitted),
            "stable": share(self.stable),
            "source": tally(self.source),
            "clearance": span(self.clearance, "+.3g"),
            "iterations": span(self.iterations),
            "path_steps": span([len(p) - 1 for p in self.path]),
        }
        if np.isfinite(self.limit).any():
            out["cannot_fit_limit"] = span(self.limit[np.isfinite(self.limit)], ".4f")
        return out

    def _details(self) -> list[dict[str, object]]:
        return [
            {
                "opening": i,
                "fitted": bool(self.fitted[i]),
                "source": str(self.source[i]),
                "width": f"{self.width[i]:.4f}",
                "clearance": f"{self.clearance[i]:+.4f}",
                "path_steps": len(self.path[i]) - 1,
            }
            for i in range(len(self.fitted))
        ]


def certify(
    structure: Structure,
    proposals: ArrayLike,
    directions: ArrayLike,
    widths: ArrayLike,
    *,
    fallbacks: ArrayLike | None = None,
    margin: float = DEFAULTS["morph"]["margin"],
    bounds: tuple[float, float] | None = None,
    max_iter: int = DEFAULTS["morph"]["max_iter"],
    threads: int | None = None,
    explain: bool = False,
    pool: Pool | None = None,
) -> MorphResult:
    """Verifies or repairs proposed full rest lengths (K, m) for openings (a, h).

    Each proposal is moved into the actuator range (actuated rest lengths clamped into
    ``bounds``, passive ones at the structure's), solved from the nominal shape and checked
    (converged, stable, cables taut, width along ``a`` at most ``h``). A failed check is
    repaired: Levenberg-Marquardt on the actuated rest lengths with implicit-function
    sensitivities, each accepted step the next step of the path (solved warm-started,
    quasi-static), aiming at ``(1 - margin) h``. Then the same from ``fallbacks`` (e.g. the
    nearest fitting pool configuration). Every returned path is replayed from the nominal
    shape before it is returned. ``bounds`` is the range of every actuated rest length
    (default the structure's ``actuator_limits``). Every step also keeps the rods at least
    two ``rod_radius`` apart; the repair pushes rod pairs nearing that apart. Runs in Rust
    on ``threads`` std threads. With ``explain``, every opening that cannot fit gets its
    ``limit``: the narrowest width along its direction that the search for the narrowest
    passable gap reaches (from ``pool``'s narrowest configurations and nominal, under the
    same rules), so "cannot fit" comes with the robot's limit: a gap below it is narrower
    than anything found reachable, one above it was missed by the repair.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> a = np.array([0.0, 0.0, 1.0])
        >>> h = 0.9 * tr.width(s.nominal_positions, a)
        >>> out = certify(s, s.rest_lengths[None], a[None], [h])
        >>> bool(out.fitted[0]), str(out.source[0]), bool(out.clearance[0] >= 0)
        (True, 'repaired', True)
        >>> bool(replay_path(s, out.path[0], a, h).fits)
        True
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
    out = _core.certify(
        structure._core, rest, back, a, h, real(margin, "margin"),
        integer(max_iter, "max_iter"), _bounds(bounds), _threads(threads),
    )  # fmt: skip
    source, path = np.array(out.pop("source")), tuple(out.pop("path"))
    slack = _core.slack_flags(structure._core, out["rest_lengths"], out["positions"])
    result = MorphResult(clearance=h - out["width"], source=source, path=path, slack=slack, **out)
    if not flag(explain, "explain"):
        return result
    from tensegrity_rs.passability import cannot_fit_limits

    limit = cannot_fit_limits(structure, result, a, pool, bounds=bounds, margin=margin,
                              max_iter=max_iter, threads=threads)  # fmt: skip
    return replace(result, limit=limit)


def _actuated_nominal(structure: Structure) -> NDArray[np.float64]:
    """The actuated members' nominal rest lengths; an empty actuated set is an error."""
    rest = structure.rest_lengths[structure.actuated_indices]
    if rest.size == 0:
        raise _core.TensegrityInputError(
            "actuated: the structure has no actuated members (nothing can morph)"
        )
    return rest


def default_spread(structure: Structure, fraction: float = SPREAD_FRACTION) -> float:
    """Half-range of the actuated rest lengths: ``fraction`` of the smallest actuated
    nominal rest length, so every sampled rest length stays positive and the range
    scales with the robot (six-bar: 0.4 x 0.25 = 0.1).

    Example:
        >>> import tensegrity_rs as tr
        >>> default_spread(tr.six_bar()), round(default_spread(tr.prism(4)), 4)
        (0.1, 0.7873)
    """
    f = real(fraction, "fraction")
    if not 0 < f < 1:
        raise _core.TensegrityInputError(f"fraction: must be in (0, 1), got {fraction}")
    return f * float(_actuated_nominal(structure).min())


def actuator_bounds(structure: Structure, spread: float | None = None) -> tuple[float, float]:
    """The actuator range ``(lo, hi)`` of :func:`certify` for a rest-length ``spread``: the
    smallest actuated nominal rest length minus the spread to the largest plus the spread.
    One range holds for every actuated member, so with actuated rest lengths that differ it
    is wider than nominal +/- spread for some. Without a ``spread``, the structure's own
    ``actuator_limits`` (by default the range of :func:`default_spread`).

    Example:
        >>> import tensegrity_rs as tr
        >>> actuator_bounds(tr.six_bar(), 0.05)
        (0.2, 0.3)
        >>> actuator_bounds(tr.six_bar().with_rules(actuator_limits=(0.2, 0.32)))
        (0.2, 0.32)
    """
    if spread is None:
        return structure.actuator_limits
    rest = _actuated_nominal(structure)
    s = real(spread, "spread")
    lo, hi = float(rest.min()) - s, float(rest.max()) + s
    if not (np.isfinite(s) and s >= 0 and lo > 0):
        raise _core.TensegrityInputError(
            f"spread: must be in [0, {float(rest.min())}) (the smallest actuated nominal rest "
            f"length), got {spread}"
        )
    return lo, hi


def _bounds(bounds: tuple[float, float] | None) -> tuple[float, float] | None:
    """Explicit bounds checked; None lets Rust take the structure's actuator limits."""
    return None if bounds is None else pair(bounds, "bounds")


@dataclass(frozen=True)
class PathReplay:
    """A rest-length path replayed from the nominal shape, per step (K steps).

    ``positions`` (K, n, 3) body-frame equilibria, ``width`` (K,) along the direction, and
    per step ``converged``, ``stable``, ``taut`` (every cable at least its rest length) and
    ``actuatable`` (actuated rest lengths within the bounds, passive ones unchanged) and
    ``clear`` (no two rods closer than two rod radii). ``gap`` is the opening's width h.
    ``valid``: every step passes all five; ``fits``: valid and the last width at most
    ``gap``.
    """

    positions: NDArray[np.float64]
    width: NDArray[np.float64]
    converged: NDArray[np.bool_]
    stable: NDArray[np.bool_]
    taut: NDArray[np.bool_]
    actuatable: NDArray[np.bool_]
    clear: NDArray[np.bool_]
    gap: float

    @property
    def valid(self) -> bool:
        ok = self.converged & self.stable & self.taut & self.actuatable & self.clear
        return bool(ok.all())

    @property
    def fits(self) -> bool:
        return self.valid and bool(self.width[-1] <= self.gap)


def replay_path(
    structure: Structure,
    path: ArrayLike,
    direction: ArrayLike,
    width: float,
    *,
    bounds: tuple[float, float] | None = None,
) -> PathReplay:
    """Re-checks a certificate: replays ``path`` (K, m) for the opening (``direction``, ``width``).

    Step 0 is solved from the nominal positions, step k warm-started from step k-1's
    equilibrium; each step is checked as :func:`certify` checks it, with the same
    ``bounds`` (default the structure's ``actuator_limits``) and rod radius. Independent
    of how the path was found.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> path = [s.rest_lengths, s.full_rest_lengths(np.full(24, 0.24))]
        >>> r = replay_path(s, path, [0.0, 0.0, 1.0], 0.6, bounds=(0.2, 0.3))
        >>> r.positions.shape, bool(r.valid), bool(r.fits)
        ((2, 12, 3), True, True)
    """
    m = structure.num_members
    steps = np.atleast_2d(floats(path, "path"))
    if steps.ndim != 2 or steps.shape[1] != m:
        raise _core.TensegrityInputError(f"path: must have shape (K, {m}), got {steps.shape}")
    h = real(width, "width")
    if not (np.isfinite(h) and h > 0):
        raise _core.TensegrityInputError(f"width: must be finite and > 0, got {width}")
    direction = floats(direction, "direction").reshape(-1)
    out = _core.replay_path(structure._core, steps, direction, _bounds(bounds))
    return PathReplay(gap=h, **out)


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

    rest, positions, usable = pool.rest_lengths, pool.positions, pool.usable
    structure = pool.structure

    def propose(directions: NDArray[np.float64], widths: NDArray[np.float64]) -> NDArray:
        fit = best_fit(structure, rest, positions, directions, widths, criterion=criterion,
                       usable=usable, clearance=clearance)  # fmt: skip
        out = np.tile(structure.rest_lengths, (len(fit.index), 1))
        out[fit.fitted] = rest[fit.index[fit.fitted]]
        return out

    return propose


def predictor_proposer(predictor: Predictor) -> Proposer:
    """Proposes the predictor's rest lengths for each opening (full (K, m) vectors, the
    passive members nominal): the network proposal of :func:`certify` and of a course.

    Example:
        >>> import tensegrity_rs as tr
        >>> from tensegrity_rs.predictor import OutputCodec, Predictor, StackedMLP
        >>> codec = OutputCodec(np.zeros(7), np.ones(7), np.full(60, 0.25), np.ones(60))
        >>> p = Predictor(tr.six_bar(), StackedMLP([0], 7, (3,), 60), codec, "sign_invariant",
        ...               "regression")
        >>> predictor_proposer(p)(np.array([[0.0, 0, 1]]), np.array([0.5])).shape
        (1, 30)
    """
    structure = predictor.structure
    return lambda a, h: structure.full_rest_lengths(predictor.predict(a, h)[0])
