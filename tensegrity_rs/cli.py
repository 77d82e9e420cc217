"""The ``tensegrity`` command: ``tensegrity generate pool|openings|inverse ...``.

Subcommands register themselves: each is a function ``add_NAME(subparsers)`` in
:data:`COMMANDS` that adds its parser and sets ``run=`` to a function taking the parsed
arguments and returning the exit code. Bad input (the library's
:class:`TensegrityInputError`) and files that cannot be read or written (``OSError``) exit
with code 2 and one line on stderr, ``tensegrity: error: ...``; Ctrl-C exits with 130.

Example:
    >>> from tensegrity_rs.cli import build_parser
    >>> build_parser().parse_args(["generate", "pool", "--count", "8", "p.parquet"]).count
    8
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from tensegrity_rs import _core
from tensegrity_rs._checks import DEFAULTS
from tensegrity_rs.card import add_card
from tensegrity_rs.cli_train import add_subcommands as add_train_commands

if TYPE_CHECKING:
    from tensegrity_rs.structure import Structure


def _structure(name: str) -> Structure:
    from tensegrity_rs.structure import Structure

    return Structure._wrap(_core.structure_preset(name))


def _job_options(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the job: the same seed gives the same file whatever the threads or "
        "shards (default: 0)",
    )
    p.add_argument(
        "--shard",
        metavar="I/N",
        default=None,
        help=f"make only shard I of N (0-based) of the job's {what}; the shards together "
        "equal the unsharded run",
    )


def _output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=int, default=None, help="worker threads (default: all cores)")
    p.add_argument("--force", action="store_true", help="replace OUT if it exists")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("out", type=Path, metavar="OUT.parquet", help="output Parquet file")


def _check_out(args: argparse.Namespace, folder: bool = False) -> None:
    """Fails fast, before any work, on a destination that cannot be written: its directory
    must exist and, unless ``--force``, nothing may be in its place. With ``folder`` (an
    output folder such as ``course --out``) an existing directory is fine: it is written
    into; otherwise the folder is made in an existing directory."""
    from tensegrity_rs.datasets import _check_destination

    if folder and args.out.is_dir():
        return
    if folder and args.out.exists():  # the file check would offer --force: no folder has it
        raise _core.TensegrityInputError(f"path: {args.out} exists and is not a directory")
    _check_destination(args.out, getattr(args, "force", False))


def _done(args: argparse.Namespace, counts: dict) -> int:
    print(f"wrote {args.out}: {counts}", file=sys.stderr)
    return 0


def _run_pool(args: argparse.Namespace) -> int:
    from tensegrity_rs.datasets import generate_pool

    _check_out(args)
    pool = generate_pool(
        _structure(args.structure),
        args.count,
        spread=args.spread,
        seed=args.seed,
        shard=args.shard,
        threads=args.threads,
        tol=args.tol,
        max_iter=args.max_iter,
        progress=not args.quiet,
    )
    pool.write(args.out, overwrite=args.force)
    return _done(args, pool.counts)


def _run_openings(args: argparse.Namespace) -> int:
    from tensegrity_rs.datasets import Pool, label_openings

    _check_out(args)
    width_range = None if args.width_range is None else _core.parse_width_range(args.width_range)
    labels = label_openings(
        Pool.read(args.pool),
        args.count,
        seed=args.seed,
        distribution=args.distribution,
        width_range=width_range,
        max_draws=args.max_draws,
        criterion=args.criterion,
        clearance=args.clearance,
        shard=args.shard,
        threads=args.threads,
        progress=not args.quiet,
    )
    labels.write(args.out, overwrite=args.force)
    return _done(args, labels.counts)


def _run_inverse(args: argparse.Namespace) -> int:
    from tensegrity_rs.datasets import Pool, inverse_openings

    _check_out(args)
    labels = inverse_openings(
        Pool.read(args.pool), args.method, threads=args.threads, progress=not args.quiet
    )
    labels.write(args.out, overwrite=args.force)
    return _done(args, labels.counts)


def add_generate(subparsers: argparse._SubParsersAction) -> None:
    """``tensegrity generate pool|openings|inverse``: the same files as ``tensegrity-gen``."""
    gen = subparsers.add_parser(
        "generate",
        help="make datasets: pools of equilibria and labelled openings (Parquet)",
        description="Make datasets as Parquet files with provenance metadata. The files are "
        "identical to those of the Rust CLI tensegrity-gen for the same arguments.",
    )
    kinds = gen.add_subparsers(dest="kind", metavar="KIND", required=True)

    pool = kinds.add_parser(
        "pool",
        help="sample actuated rest lengths and solve their equilibria",
        description="Sample actuated rest lengths uniformly in nominal +/- spread, solve each "
        "equilibrium from the nominal configuration (body frame) and keep every sample with "
        "its converged/stable flags; unusable samples are counted and later excluded.",
    )
    pool.add_argument(
        "--structure",
        default="six-bar",
        help="structure preset: six-bar or prism-P with P >= 3 struts (default: six-bar)",
    )
    pool.add_argument(
        "--count",
        type=int,
        default=50_000,
        help="samples in the whole job, all shards together (default: 50000)",
    )
    pool.add_argument(
        "--spread",
        type=float,
        default=0.05,
        help="half-width of the uniform range of actuated rest lengths (default: 0.05)",
    )
    pool.add_argument(
        "--tol",
        type=float,
        default=DEFAULTS["solver"]["tol"],
        help="solver tolerance on the largest net node force (default: %(default)s)",
    )
    pool.add_argument(
        "--max-iter",
        type=int,
        default=DEFAULTS["solver"]["max_iter"],
        help="Newton iterations before a sample counts as not converged (default: %(default)s)",
    )
    _job_options(pool, "samples")
    _output_options(pool)
    pool.set_defaults(run=_run_pool)

    openings = kinds.add_parser(
        "openings",
        help="direct fitting: random openings labelled with the best-fitting configuration",
        description="Sample openings (directions uniform on the sphere; tight: widths uniform "
        "between the narrowest width any usable pool configuration reaches along the direction "
        "and the nominal width, openings nothing fits kept with fitted=false; authors: widths "
        "uniform in --width-range, only openings the pool fits kept) and label each with the "
        "best usable configuration that fits.",
    )
    openings.add_argument("--pool", type=Path, required=True, help="the pool file to label against")
    openings.add_argument(
        "--count",
        type=int,
        default=50_000,
        help="openings in the whole job, all shards together; with --distribution authors, the "
        "kept (fitted) openings (default: 50000)",
    )
    openings.add_argument(
        "--distribution",
        default="tight",
        help="tight: widths between the pool's narrowest width along the direction and the "
        "nominal width, every opening kept; authors (the paper's authors' code): widths "
        "uniform in --width-range, only openings some pool configuration fits kept "
        "(default: tight)",
    )
    openings.add_argument(
        "--width-range",
        metavar="LO,HI",
        default=None,
        help="widths of --distribution authors (default: 0.05,1.05)",
    )
    openings.add_argument(
        "--max-draws",
        type=int,
        default=None,
        help="candidates --distribution authors may draw for the whole job before it fails "
        "(default: max(10000, 100 x count))",
    )
    openings.add_argument(
        "--criterion",
        choices=["rest_lengths", "shape"],
        default="rest_lengths",
        help="best fit by actuated rest lengths closest to nominal (the authors' code) or by "
        "body-frame shape closest to nominal (the paper's text) (default: rest_lengths)",
    )
    openings.add_argument(
        "--clearance",
        type=float,
        default=0.0,
        help="label with the best configuration fitting (1 - clearance) x width (default: 0)",
    )
    _job_options(openings, "openings")
    _output_options(openings)
    openings.set_defaults(run=_run_openings)

    inverse = kinds.add_parser(
        "inverse",
        help="inverse fitting: each usable configuration with its tightest opening",
        description="Pair each usable pool configuration with its tightest opening: the "
        "direction of least spread (svd) or the exact minimum width (exact).",
    )
    inverse.add_argument("--pool", type=Path, required=True, help="the pool file")
    inverse.add_argument(
        "--method",
        choices=["svd", "exact"],
        default="svd",
        help="svd: direction of least spread; exact: minimum width of the convex hull "
        "(default: svd)",
    )
    _output_options(inverse)
    inverse.set_defaults(run=_run_inverse)


def _run_course(args: argparse.Namespace) -> int:
    from tensegrity_rs.course import preset_course, random_course, run_course
    from tensegrity_rs.datasets import Pool
    from tensegrity_rs.morphing import actuator_bounds, pool_proposer, predictor_proposer
    from tensegrity_rs.plotting import animate_course, plot_course, plot_opening

    _check_out(args, folder=True)
    structure = _structure("six-bar")
    bounds = actuator_bounds(structure, args.spread)  # bad --spread: refused before any work
    course = (
        random_course(structure, args.count, args.seed)
        if args.scene == "random"
        else preset_course(structure, args.scene)
    )
    proposer = fallbacks = None
    if args.predictor is not None:
        from tensegrity_rs.predictor import Predictor

        predictor = Predictor.load(args.predictor)
        predictor.check_structure(structure)
        proposer = predictor_proposer(predictor)
    if args.pool is not None:
        fallbacks = pool_proposer(Pool.read(args.pool, structure))
    result = run_course(structure, course, proposer, fallbacks=fallbacks, bounds=bounds)
    args.out.mkdir(exist_ok=True)
    print(result.table())
    figures = [plot_course(result, args.out / f"{course.name}.png")]
    figures += [plot_opening(result, k, args.out / f"{course.name}-opening-{k}.png")
                for k in range(len(course.openings))]  # fmt: skip
    if not args.no_animation:
        figures.append(animate_course(result, args.out / f"{course.name}.gif"))
    print("\n".join(f"wrote {f}" for f in figures), file=sys.stderr)
    return 0 if result.passed else 1


def add_course(subparsers: argparse._SubParsersAction) -> None:
    """``tensegrity course``: run the six-bar robot through an obstacle course."""
    course = subparsers.add_parser(
        "course",
        help="run the robot through a course of plate pairs; figures and an animation",
        description="Certify a configuration for every opening of a course (network proposal "
        "with --predictor, else the nominal rest lengths; repair; nearest fitting --pool "
        "configuration as the fallback), morph quasi-statically between them, check every "
        "frame against every plate, and write the figures. Exit code 1 when the robot does "
        "not get through.",
    )
    course.add_argument("--scene", default="slots", help="slots (preset) or random")
    course.add_argument("--count", type=int, default=6, help="openings of a random scene")
    course.add_argument("--seed", type=int, default=0, help="seed of a random scene")
    course.add_argument("--predictor", type=Path, default=None, help="checkpoint directory")
    course.add_argument("--pool", type=Path, default=None, help="pool file for fallbacks")
    course.add_argument(
        "--spread",
        type=float,
        default=None,
        help="actuator range: every actuated rest length within [smallest actuated nominal "
        "rest length - spread, largest + spread] (default: 40%% of the smallest actuated "
        "nominal rest length, 0.1 for the six-bar)",
    )
    course.add_argument("--no-animation", action="store_true", help="skip the GIF")
    course.add_argument("--out", type=Path, default=Path("runs/course"), help="output folder")
    course.set_defaults(run=_run_course)


COMMANDS: list[Callable[..., None]] = [add_generate, add_train_commands, add_course, add_card]
"""Subcommand registrars, in --help order."""


def build_parser() -> argparse.ArgumentParser:
    """The ``tensegrity`` argument parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="tensegrity",
        description="Tensegrity morphing: datasets of equilibria and openings, learned "
        "deformation predictors, evaluation.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS:
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the command line; returns the exit code (2 for bad input or an unusable file)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except (_core.TensegrityInputError, OSError) as e:
        print(f"tensegrity: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tensegrity: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
