"""Cables that cannot push: how much the tension-only cable law changes a pool.

Under the linear law (the default) every member is a bilateral spring, so a cable shorter
than its rest length pushes; under ``cable_law="tension_only"`` it goes slack and carries
nothing. :func:`compare_cable_laws` solves the same rest lengths under both laws from the
nominal shape and reports what changes (docs/cables.md). From the command line::

    python -m tensegrity_rs.cables --count 50000 --spread 0.05 --seed 0

Example:
    >>> import tensegrity_rs as tr
    >>> pool = tr.generate_pool(tr.six_bar(), 256, spread=0.1, seed=0, progress=False)
    >>> c = compare_cable_laws(tr.six_bar(), pool.rest_lengths)
    >>> c.samples, c.linear_slack, c.changed == c.linear_slack
    (256, 3, True)
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from tensegrity_rs._checks import floats, structure_arg
from tensegrity_rs._checks import threads as _threads
from tensegrity_rs._summary import Summary, fraction
from tensegrity_rs.equilibrium import solve_equilibrium
from tensegrity_rs.structure import Structure, load_structure

CHANGED_TOL = 1e-8
"""A sample's equilibrium changes under the tension-only law when some node moves by more
than this (length units): solves converge to a net node force of 1e-9, so equilibria of the
same branch agree to about 1e-11, and a slack cable moves nodes by far more."""


@dataclass(frozen=True, repr=False)
class CableLawComparison(Summary):
    """The same rest lengths solved under the linear and the tension-only cable law.

    Counts are of samples: ``*_ok`` converged and stable, ``*_slack`` with some cable
    shorter than its rest length at its equilibrium (linear: pushing; tension-only: slack,
    carrying nothing), ``changed`` whose equilibria differ by more than
    :data:`CHANGED_TOL` in some node (body frame), ``largest_displacement`` the largest
    such node displacement over the samples both laws solved (converged and stable).
    """

    samples: int
    linear_ok: int
    tension_only_ok: int
    linear_slack: int
    tension_only_slack: int
    changed: int
    largest_displacement: float
    linear_iterations: float
    tension_only_iterations: float

    def _summary(self) -> dict[str, object]:
        n = self.samples
        return {
            "samples": n,
            "linear_slack": fraction(self.linear_slack, n),
            "changed": fraction(self.changed, n),
            "largest_displacement": f"{self.largest_displacement:.3g}",
            "linear_ok": fraction(self.linear_ok, n),
            "tension_only_ok": fraction(self.tension_only_ok, n),
        }

    def markdown(self) -> str:
        """The comparison as a Markdown table (docs/cables.md).

        Example:
            >>> c = CableLawComparison(4, 4, 4, 1, 1, 1, 0.01, 7.0, 8.0)
            >>> c.markdown().splitlines()[2]
            '| samples | 4 | 4 |'
        """
        n = self.samples
        rows = [
            ("samples", n, n),
            ("converged and stable", fraction(self.linear_ok, n),
             fraction(self.tension_only_ok, n)),
            ("with a cable shorter than its rest length", fraction(self.linear_slack, n),
             fraction(self.tension_only_slack, n)),
            ("mean Newton iterations", f"{self.linear_iterations:.2f}",
             f"{self.tension_only_iterations:.2f}"),
            ("equilibrium changed (some node moved > 1e-8)", "", fraction(self.changed, n)),
            ("largest node displacement", "", f"{self.largest_displacement:.3g}"),
        ]  # fmt: skip
        lines = ["| | linear | tension-only |", "| --- | --- | --- |"]
        lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
        return "\n".join(lines)


def compare_cable_laws(
    structure: Structure, rest_lengths: ArrayLike, *, threads: int | None = None
) -> CableLawComparison:
    """Solves full rest lengths (B, m) from the nominal shape under both cable laws.

    ``structure``'s own law does not matter: it is solved as given with ``"linear"`` and
    with ``"tension_only"`` (the default solver settings; the tension-only law runs the
    reference method, docs/cables.md).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> compare_cable_laws(s, s.rest_lengths[None]).changed
        0
    """
    s = structure_arg(structure)
    rest = floats(rest_lengths, "rest_lengths")
    lin = solve_equilibrium(s.with_cable_law("linear"), rest, threads=_threads(threads))
    ten = solve_equilibrium(s.with_cable_law("tension_only"), rest, threads=_threads(threads))
    both = lin.ok & ten.ok
    moved = np.linalg.norm(ten.positions - lin.positions, axis=-1).max(axis=-1)
    return CableLawComparison(
        samples=len(rest),
        linear_ok=int(lin.ok.sum()),
        tension_only_ok=int(ten.ok.sum()),
        linear_slack=int((~lin.taut).sum()),
        tension_only_slack=int((~ten.taut).sum()),
        changed=int((both & (moved > CHANGED_TOL)).sum()),
        largest_displacement=float(moved[both].max(initial=0.0)),
        linear_iterations=float(lin.iterations.mean()),
        tension_only_iterations=float(ten.iterations.mean()),
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m tensegrity_rs.cables``: the comparison on a fresh pool, as Markdown."""
    from tensegrity_rs.datasets import generate_pool

    parser = argparse.ArgumentParser(
        prog="python -m tensegrity_rs.cables",
        description="Solve a pool's rest lengths under the linear and the tension-only "
        "cable law and print what changes (docs/cables.md).",
    )
    parser.add_argument("--structure", default="six-bar", help="six-bar, prism:P or a file")
    parser.add_argument("--count", type=int, default=50_000, help="samples (default: 50000)")
    parser.add_argument("--spread", type=float, default=0.05, help="default: 0.05")
    parser.add_argument("--seed", type=int, default=0, help="default: 0")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    structure = load_structure(args.structure, "--structure")
    pool = generate_pool(
        structure, args.count, spread=args.spread, seed=args.seed, threads=args.threads,
        progress=False,
    )  # fmt: skip
    comparison = compare_cable_laws(structure, pool.rest_lengths, threads=args.threads)
    print(
        f"{args.structure}, {args.count} samples, spread {args.spread}, seed {args.seed}; "
        f"pool usable (default keep_slack=False): {pool.counts['usable']}\n"
    )
    print(comparison.markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main())
