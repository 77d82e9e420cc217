"""The narrowest passable gap: per direction, the smallest width a valid equilibrium reaches.

:func:`narrowest_reachable` optimises the actuated rest lengths within the actuator limits
(certified morphing's repair asked for ever narrower gaps, from the best pool
configurations along the direction and from nominal), so every result is a certificate: a
rest-length path from nominal, replayed, every step converged, stable, taut, rods clear
and within the limits. :func:`passability_map` draws it over the sphere of directions
against the pool's narrowest configuration. ``python -m tensegrity_rs.passability`` writes
the map and the rule measurement of docs/physics.md.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import DEFAULTS, floats, integer, pair, real, structure_arg
from tensegrity_rs._checks import threads as _threads
from tensegrity_rs._summary import Summary, span
from tensegrity_rs.openings import narrowest_along, width
from tensegrity_rs.structure import Structure

if TYPE_CHECKING:
    from tensegrity_rs.datasets import Pool
    from tensegrity_rs.morphing import MorphResult

CHUNK = 16
"""Directions per Rust call: the progress bar's step."""


@dataclass(frozen=True, repr=False)
class Reachable(Summary):
    """Per direction (K): the narrowest certified ``width``, its ``rest_lengths`` (K, m),
    ``positions`` (K, n, 3) and certificate ``path[k]`` (K_k, m) from nominal; ``start``
    the pool start it came from (index into the pool, -1 for nominal); ``pool_width`` the
    pool's narrowest usable configuration along the direction (NaN without a pool)."""

    directions: NDArray[np.float64]
    width: NDArray[np.float64]
    pool_width: NDArray[np.float64]
    rest_lengths: NDArray[np.float64]
    positions: NDArray[np.float64]
    start: NDArray[np.int64]
    path: tuple[NDArray[np.float64], ...]

    def _summary(self) -> dict[str, object]:
        ratio = self.width / self.pool_width
        return {
            "directions": len(self.width),
            "width": span(self.width, ".4f"),
            "pool_width": span(self.pool_width, ".4f"),
            "reachable/pool": span(ratio, ".3f"),
            "path_steps": span([len(p) - 1 for p in self.path]),
        }


def min_rod_distance(
    structure: Structure, positions: ArrayLike, *, threads: int | None = None
) -> float | NDArray[np.float64]:
    """Smallest distance between the axes of two rods (exact closest points of segments;
    rods sharing a node are not compared) of (n, 3) or (B, n, 3) positions: a float or
    (B,). Rods closer than ``2 * structure.rod_radius`` collide.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> d = min_rod_distance(s, s.nominal_positions)
        >>> round(d, 4), d > 2 * s.rod_radius
        (0.122, True)
    """
    structure = structure_arg(structure)
    x = floats(positions, "positions")
    n = structure.num_nodes
    if x.shape[-2:] != (n, 3) or x.ndim not in (2, 3):
        raise _core.TensegrityInputError(
            f"positions: must have shape ({n}, 3) or (B, {n}, 3), got {x.shape}"
        )
    out = _core.min_rod_distance(structure._core, np.ascontiguousarray(x), _threads(threads))
    return float(out[0]) if x.ndim == 2 else out


def best_starts(pool: Pool, directions: NDArray[np.float64], count: int) -> NDArray[np.int64]:
    """Indices (K, count) of the usable pool configurations narrowest along each direction.

    Example:
        >>> import tensegrity_rs as tr
        >>> pool = tr.generate_pool(tr.six_bar(), 32, progress=False)
        >>> best_starts(pool, np.eye(3), 2).shape
        (3, 2)
    """
    usable = np.flatnonzero(pool.usable)
    if usable.size == 0:
        raise _core.TensegrityInputError("pool: has no usable configuration")
    w = np.asarray(width(pool.positions[usable], directions)).reshape(len(usable), -1)
    order = np.argsort(w, axis=0, kind="stable")[: min(count, len(usable))]
    return usable[order.T]


def narrowest_reachable(
    structure: Structure,
    directions: ArrayLike,
    pool: Pool | None = None,
    *,
    starts: int = 3,
    bounds: tuple[float, float] | None = None,
    margin: float = DEFAULTS["morph"]["margin"],
    max_iter: int = DEFAULTS["morph"]["max_iter"],
    threads: int | None = None,
    progress: bool = False,
) -> Reachable:
    """The narrowest width a valid stable equilibrium reaches along each direction (K, 3).

    From the ``starts`` usable ``pool`` configurations narrowest along the direction and
    from the nominal shape, certified morphing's repair (Levenberg-Marquardt with implicit
    sensitivities, every step valid and narrower) is asked for a gap 3% narrower than the
    width reached, until it cannot fit. ``bounds`` default to the structure's
    ``actuator_limits``. The result is a local optimum, so an upper bound of the true limit,
    and never wider than the best start (a valid pool configuration replayed from nominal).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> r = narrowest_reachable(s, [[0.0, 0.0, 1.0]])
        >>> bool(r.width[0] < 0.8 * tr.width(s.nominal_positions, [0, 0, 1]))
        True
    """
    structure = structure_arg(structure)
    d = np.atleast_2d(floats(directions, "directions"))
    if d.ndim != 2 or d.shape[1] != 3 or len(d) == 0:
        raise _core.TensegrityInputError(f"directions: must have shape (K, 3), got {d.shape}")
    d = _core.unit_directions(d, "directions")
    count = integer(starts, "starts", 0)
    m = structure.num_members
    # The pool only gives starts: its structure may have other rules, not another model
    # (the rules are compared last, so a first difference there means the rest is equal).
    differs = None if pool is None else pool.structure.difference(structure)
    if differs not in (None, "rod_radius", "actuator_limits"):
        raise _core.TensegrityInputError(f"pool: is of another structure (its {differs} differ)")
    index = (
        best_starts(pool, d, count) if pool is not None and count else np.zeros((len(d), 0), int)
    )
    rest = pool.rest_lengths[index] if pool is not None else np.zeros((len(d), 0, m))
    limits = None if bounds is None else pair(bounds, "bounds")
    args = (real(margin, "margin"), integer(max_iter, "max_iter"), limits, _threads(threads))
    parts: list[dict] = []
    chunks = range(0, len(d), CHUNK)
    if progress:
        from tqdm.auto import tqdm

        chunks = tqdm(chunks, desc="narrowest reachable", unit="chunk", leave=False)
    for lo in chunks:
        part = slice(lo, lo + CHUNK)
        starts_part = np.ascontiguousarray(rest[part], dtype=np.float64)
        parts.append(_core.narrowest_reachable(structure._core, d[part], starts_part, *args))
    start = np.concatenate([p["start"] for p in parts])
    # Rust numbers the starts 0..K-1, then K for nominal (-1: none valid).
    picked = np.full(len(d), -1, dtype=np.int64)
    from_pool = (start >= 0) & (start < index.shape[1])
    picked[from_pool] = index[np.flatnonzero(from_pool), start[from_pool]]
    pool_width = (
        np.asarray(narrowest_along(pool.positions, d, pool.usable)).reshape(-1)
        if pool is not None
        else np.full(len(d), np.nan)
    )
    return Reachable(
        directions=d,
        width=np.concatenate([p["width"] for p in parts]),
        pool_width=pool_width,
        rest_lengths=np.concatenate([p["rest_lengths"] for p in parts]),
        positions=np.concatenate([p["positions"] for p in parts]),
        start=picked,
        path=tuple(q for p in parts for q in p["path"]),
    )


def cannot_fit_limits(
    structure: Structure,
    result: MorphResult,
    directions: ArrayLike,
    pool: Pool | None = None,
    **options: object,
) -> NDArray[np.float64]:
    """For the openings a :class:`~tensegrity_rs.morphing.MorphResult` could not fit: the
    narrowest certified width along each one's direction (:func:`narrowest_reachable`;
    NaN where it fitted). A gap below it is narrower than anything the search reaches
    within the rules; a gap above it was missed by the repair from the proposals.

    Example:
        >>> import tensegrity_rs as tr
        >>> from tensegrity_rs.morphing import certify
        >>> s = tr.six_bar()
        >>> out = certify(s, s.rest_lengths[None], [[0.0, 0, 1]], [0.01])
        >>> limit = cannot_fit_limits(s, out, [[0.0, 0, 1]])
        >>> str(out.source[0]), bool(limit[0] > 0.01)
        ('cannot_fit', True)
    """
    a = np.atleast_2d(floats(directions, "directions"))
    out = np.full(len(result.fitted), np.nan)
    missed = np.flatnonzero(~result.fitted)
    if missed.size:
        reach = narrowest_reachable(structure, a[missed], pool, **options)  # type: ignore[arg-type]
        out[missed] = reach.width
    return out


def sphere_directions(count: int) -> NDArray[np.float64]:
    """``count`` unit directions spread evenly over the upper hemisphere (a Fibonacci
    lattice, equal area per point); the width along ``-a`` is the width along ``a``.

    Example:
        >>> a = sphere_directions(100)
        >>> a.shape, bool(np.allclose(np.linalg.norm(a, axis=1), 1)), bool((a[:, 2] > 0).all())
        ((100, 3), True, True)
    """
    k = np.arange(integer(count, "count", 1)) + 0.5
    z = 1.0 - k / len(k)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def passability_map(reach: Reachable, path: str | Path, *, title: str = "six-bar") -> Path:
    """Writes the passability map: narrowest width over the sphere of directions, in
    Mollweide's equal-area projection, for the pool, the reachable limit and their ratio
    (each direction drawn with its opposite, which has the same width).

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> pool = tr.generate_pool(tr.six_bar(), 64, progress=False)
        >>> r = narrowest_reachable(tr.six_bar(), sphere_directions(4), pool, max_iter=2)
        >>> passability_map(r, tempfile.mkdtemp() + "/map.png").suffix
        '.png'
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = np.concatenate([reach.directions, -reach.directions])
    lon, lat = np.arctan2(a[:, 1], a[:, 0]), np.arcsin(np.clip(a[:, 2], -1, 1))
    twice = lambda v: np.concatenate([v, v])  # noqa: E731
    panels = [
        ("pool: narrowest configuration", twice(reach.pool_width), "viridis"),
        ("reachable: narrowest certified", twice(reach.width), "viridis"),
        ("reachable / pool", twice(reach.width / reach.pool_width), "magma"),
    ]
    shared = (
        np.nanmin(np.concatenate([reach.pool_width, reach.width])),
        np.nanmax(np.concatenate([reach.pool_width, reach.width])),
    )
    fig = plt.figure(figsize=(15, 4.2))
    for i, (name, value, cmap) in enumerate(panels):
        ax = fig.add_subplot(1, 3, i + 1, projection="mollweide")
        limits = shared if i < 2 else (np.nanmin(value), np.nanmax(value))
        dots = ax.scatter(lon, lat, c=value, s=14, cmap=cmap, vmin=limits[0], vmax=limits[1])
        ax.set_title(name, fontsize=10)
        ax.set_xticklabels([])
        ax.grid(True, alpha=0.3)
        fig.colorbar(dots, ax=ax, orientation="horizontal", pad=0.05, shrink=0.8)
    fig.suptitle(f"{title}: narrowest passable width by direction (equal-area projection)")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def rule_costs(
    structure: Structure,
    directions: ArrayLike,
    widths: ArrayLike,
    proposals: ArrayLike,
    fallbacks: ArrayLike | None = None,
) -> list[dict[str, object]]:
    """What the validity rules cost certified morphing on openings (K, 3), (K,) from full
    rest-length ``proposals`` (K, m): one row each for no rules (rod radius 0, actuator range
    (1e-3, inf)), the actuator limits alone, and limits with rod clearance (the structure's
    rules), with the certified share and time per opening; the first row also counts the
    rule-free certificates that break a rule on some step of their path (``outside``: an
    actuated rest length beyond the limits, ``close``: rods closer than ``2 rod_radius``).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> rows = rule_costs(s, [[0.0, 0, 1]], [0.4], s.rest_lengths[None])
        >>> [r["rules"] for r in rows][-1], rows[-1]["certified"]
        ('limits and rod clearance', 1.0)
    """
    from tensegrity_rs.morphing import DEFAULT_BOUNDS, certify, replay_path

    a = np.atleast_2d(floats(directions, "directions"))
    gaps = np.atleast_1d(floats(widths, "widths"))
    free = structure.with_rules(rod_radius=0.0)
    runs = {
        "none": (free, DEFAULT_BOUNDS),
        "actuator limits": (free, structure.actuator_limits),
        "limits and rod clearance": (structure, None),
    }
    lo, hi = structure.actuator_limits
    cols = structure.actuated_indices
    rows: list[dict[str, object]] = []
    for name, (model, bounds) in runs.items():
        t0 = time.perf_counter()
        out = certify(model, proposals, a, gaps, fallbacks=fallbacks, bounds=bounds)
        row: dict[str, object] = {
            "rules": name,
            "certified": float(out.fitted.mean()),
            "ms": 1e3 * (time.perf_counter() - t0) / len(gaps),
        }
        if name == "none":
            outside = np.array([((p[:, cols] < lo) | (p[:, cols] > hi)).any()
                                for p in out.path])  # fmt: skip
            close = np.array([
                (_core.min_rod_distance(structure._core, r.positions, None)
                 < 2 * structure.rod_radius).any()
                for r in (replay_path(free, p, ai, gi, bounds=DEFAULT_BOUNDS)
                          for p, ai, gi in zip(out.path, a, gaps))
            ])  # fmt: skip
            outside, close = outside & out.fitted, close & out.fitted
            row |= {"outside": int(outside.sum()), "close": int(close.sum()),
                    "either": int((outside | close).sum())}  # fmt: skip
        rows.append(row)
    return rows


def rule_cost_lines(openings: str, rows: list[dict[str, object]], header: bool = True) -> list[str]:
    """Markdown rows of :func:`rule_costs` for the openings described by ``openings``."""
    lines = [
        "| openings | rules | certified | ms / opening | outside the limits | rods closer "
        "than 2r | either |",
        "|---|---|---|---|---|---|---|",
    ] if header else []  # fmt: skip
    for r in rows:
        binds = f"{r['outside']} | {r['close']} | {r['either']}" if "outside" in r else " | | "
        lines.append(f"| {openings} | {r['rules']} | {r['certified']:.2%} | {r['ms']:.2f} | "
                     f"{binds} |")  # fmt: skip
    return lines


def _rules_table(args: argparse.Namespace) -> list[str]:
    """Certified share of the demo's held-out openings without and with the new rules."""
    import tensegrity_rs as tr
    from tensegrity_rs.morphing import pool_proposer
    from tensegrity_rs.training import get_profile, split_indices

    robot = tr.six_bar()
    pool = tr.generate_pool(robot, args.pool, spread=0.1, seed=args.seed, progress=True)
    labels = tr.label_openings(pool, args.openings, seed=args.seed + 1, clearance=0.03,
                               progress=True)  # fmt: skip
    arrays = tr.training_arrays(labels, pool)
    profile = get_profile("default", repeats=1, test_fraction=0.1)  # only its split is used
    test = split_indices(len(arrays["widths"]), profile).report
    a, h = arrays["directions"][test], arrays["widths"][test]
    propose = pool_proposer(pool)
    tight = 0.75 * np.asarray(width(robot.nominal_positions, a))
    nominal = np.tile(robot.rest_lengths, (len(h), 1))
    lines = [
        f"{len(h)} held-out openings of the demo (pool {args.pool}, {args.openings} openings, "
        f"seed {args.seed}); no network is trained here: the proposal is the pool's best fit "
        f"(the demo's fallback) or nominal. Rod radius {robot.rod_radius:g}, actuator limits "
        f"{robot.actuator_limits}. The last three columns count the rule-free certificates "
        "that break a rule on some step of their path.",
        "",
    ]
    lines += rule_cost_lines("demo held-out openings, pool proposal",
                             rule_costs(robot, a, h, propose(a, h)))  # fmt: skip
    lines += rule_cost_lines(
        "same directions at 0.75 w_nominal, nominal proposal, pool fallback",
        rule_costs(robot, a, tight, nominal, propose(a, tight)), header=False)  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> None:
    """``python -m tensegrity_rs.passability {map,rules}``: the figure and the rule table.

    Example:
        >>> main(["map", "--pool", "64", "--directions", "4", "--max-iter", "2",
        ...       "--out", __import__("tempfile").mkdtemp() + "/m.png", "--quiet"])
        ... # doctest: +ELLIPSIS
        Reachable(directions=4, ...
    """
    import tensegrity_rs as tr

    parser = argparse.ArgumentParser(prog="python -m tensegrity_rs.passability")
    sub = parser.add_subparsers(dest="command", required=True)
    fig = sub.add_parser("map", help="the passability map, pool against reachable")
    fig.add_argument("--pool", type=int, default=2000)
    fig.add_argument("--directions", type=int, default=200, help="over the hemisphere")
    fig.add_argument("--starts", type=int, default=3)
    fig.add_argument("--max-iter", type=int, default=DEFAULTS["morph"]["max_iter"])
    fig.add_argument("--seed", type=int, default=0)
    fig.add_argument("--out", default="docs/figures/passability.png")
    fig.add_argument("--quiet", action="store_true")
    rules = sub.add_parser("rules", help="certified share before and after the rules")
    rules.add_argument("--pool", type=int, default=10_000)
    rules.add_argument("--openings", type=int, default=20_000)
    rules.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.command == "rules":
        print("\n".join(_rules_table(args)))
        return
    robot = tr.six_bar()
    pool = tr.generate_pool(robot, args.pool, spread=0.1, seed=args.seed,
                            progress=not args.quiet)  # fmt: skip
    t0 = time.perf_counter()
    reach = narrowest_reachable(robot, sphere_directions(args.directions), pool,
                                starts=args.starts, max_iter=args.max_iter,
                                progress=not args.quiet)  # fmt: skip
    seconds = time.perf_counter() - t0
    out = passability_map(reach, args.out)
    ratio = reach.width / reach.pool_width
    print(f"{reach!r}\n{seconds:.1f} s; reachable/pool median {np.median(ratio):.3f}, "
          f"min {ratio.min():.3f}, max {ratio.max():.3f}; figure {out}")  # fmt: skip
    print("\n".join(_narrowest_lines(robot, pool, reach)))


def _narrowest_lines(robot: Structure, pool: Pool, reach: Reachable) -> list[str]:
    """What the pool's rods keep, and what the narrowest certified configuration looks like
    (the numbers docs/physics.md quotes)."""
    k = int(np.argmin(reach.width))
    x, u = reach.positions[k], reach.rest_lengths[k][robot.actuated_indices]
    i, j = robot.members[robot.is_rod].T
    rods = np.linalg.norm(x[i] - x[j], axis=1)
    nominal = np.linalg.norm(robot.nominal_positions[i] - robot.nominal_positions[j], axis=1)
    at_limit = int(np.isclose(u[:, None], robot.actuator_limits, rtol=0, atol=1e-9).sum())
    spread = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)  # a flat shape: one ~0
    kept = min_rod_distance(robot, pool.positions[pool.usable]).min()
    return [
        f"pool: closest rod pair {kept:.4f} (2r = {2 * robot.rod_radius:.4f})",
        f"narrowest certified configuration (width {reach.width[k]:.4f}): rods "
        f"{rods.min():.3f} to {rods.max():.3f} long (nominal {nominal.mean():.3f}), closest "
        f"rod pair {min_rod_distance(robot, x):.4f}, {at_limit} of {len(u)} actuated rest "
        f"lengths at a limit, singular values of the centred nodes {np.round(spread, 3)}",
    ]

if __name__ == "__main__":
    main()
