"""The main job end to end on a small but real default (``make demo``).

Run as ``python -m tensegrity_rs.demo [--name NAME] [--samples N]``; writes
``runs/<name>/report.md`` and its figures.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import tensegrity_rs as tr
from tensegrity_rs.plotting import plot_configuration


def main(argv: list[str] | None = None) -> Path:
    """Runs the demo and returns the report's path.

    Example:
        >>> import tempfile
        >>> report = main(["--out", tempfile.mkdtemp(), "--samples", "200"])  # doctest: +ELLIPSIS
        ## Forward kinematics
        ...
        >>> report.name
        'report.md'
    """
    parser = argparse.ArgumentParser(prog="python -m tensegrity_rs.demo", description=__doc__)
    parser.add_argument("--name", default="demo", help="run name: output goes to OUT/NAME")
    parser.add_argument("--out", default="runs", help="output folder (default: runs)")
    parser.add_argument("--samples", type=int, default=20_000, help="random equilibria to solve")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    run = Path(args.out) / args.name
    run.mkdir(parents=True, exist_ok=True)

    robot = tr.six_bar()
    nominal = tr.solve_equilibrium(robot, robot.rest_lengths)
    rng = np.random.default_rng(args.seed)
    rest = robot.full_rest_lengths(rng.uniform(0.20, 0.30, (args.samples, 24)))
    start = time.perf_counter()
    batch = tr.solve_equilibrium(robot, rest)
    seconds = time.perf_counter() - start
    figure = plot_configuration(
        robot, nominal.positions, run / "nominal.png", title="six-bar robot at nominal rest lengths"
    )
    x = nominal.positions
    lengths = np.linalg.norm(x[robot.members[:, 0]] - x[robot.members[:, 1]], axis=1)
    lines = [
        f"# tensegrity_rs demo: {args.name}",
        "",
        "## Forward kinematics",
        "",
        f"- nominal equilibrium: converged={bool(nominal.converged)}, "
        f"stable={bool(nominal.stable)}, residual={float(nominal.residual):.2e}, "
        f"cable length {lengths[:24].mean():.4f}, rod length {lengths[24:].mean():.4f}",
        f"- {args.samples} random equilibria (cables uniform in 0.25 +/- 0.05): "
        f"{batch.converged.mean():.2%} converged, {batch.stable.mean():.2%} stable, "
        f"{batch.iterations.mean():.2f} Newton iterations on average, "
        f"{args.samples / seconds:,.0f} solves/s on all cores",
        "",
        f"![nominal]({figure.name})",
        "",
    ]
    report = run / "report.md"
    report.write_text("\n".join(lines))
    print("\n".join(lines[2:-3]))
    print(f"report: {report}")
    return report


if __name__ == "__main__":
    main()
