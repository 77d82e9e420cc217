"""The ``tensegrity`` command: ``tensegrity generate pool|openings|inverse ...``, ``train``,
``evaluate``, ``course`` and ``structure``.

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


STRUCTURE_HELP = (
    "the robot: six-bar, prism:P (P >= 3 struts), a structure file (.json, "
    "docs/structure-file.md) or the authors' MATLAB robot file (.mat)"
)


def _structure(spec: str) -> Structure:
    """The structure of ``--structure SPEC`` (see :data:`STRUCTURE_HELP`)."""
    from tensegrity_rs.structure import load_structure

    return load_structure(spec, "--structure")


def add_structure_option(p: argparse.ArgumentParser, default: str | None = "six-bar") -> None:
    """``--structure``; without a default it is a check: inputs must be of that structure."""
    check = f" (default: {default})" if default else "; inputs of another structure are refused"
    p.add_argument("--structure", default=default, metavar="SPEC", help=STRUCTURE_HELP + check)


def _expected(args: argparse.Namespace) -> Structure | None:
    return None if args.structure is None else _structure(args.structure)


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
        keep_slack=args.keep_slack,
        progress=not args.quiet,
    )
    pool.write(args.out, overwrite=args.force)
    return _done(args, pool.counts)


def _run_openings(args: argparse.Namespace) -> int:
    from tensegrity_rs.datasets import Pool, label_openings

    _check_out(args)
    width_range = None if args.width_range is None else _core.parse_width_range(args.width_range)
    labels = label_openings(
        Pool.read(args.pool, _expected(args)),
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
        Pool.read(args.pool, _expected(args)),
        args.method,
        threads=args.threads,
        progress=not args.quiet,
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
    add_structure_option(pool)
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
    pool.add_argument(
        "--keep-slack",
        action="store_true",
        help="count samples with a slack cable (shorter than its rest length) usable; by "
        "default they stay in the pool, flagged, but labelling does not use them",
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
    add_structure_option(openings, None)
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
    add_structure_option(inverse, None)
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
    if args.html:  # before the run, not after it
        from tensegrity_rs.view import require_plotly, view_course

        try:
            require_plotly()
        except ImportError as e:
            raise _core.TensegrityInputError(f"--html: {e}") from None
    structure = _structure(args.structure)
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
    if args.html:
        figures.append(view_course(result, args.out / f"{course.name}.html"))
    print("\n".join(f"wrote {f}" for f in figures), file=sys.stderr)
    return 0 if result.passed else 1


def add_course(subparsers: argparse._SubParsersAction) -> None:
    """``tensegrity course``: run a robot (``--structure``) through an obstacle course."""
    course = subparsers.add_parser(
        "course",
        help="run the robot through a course of plate pairs; figures and an animation",
        description="Certify a configuration for every opening of a course (network proposal "
        "with --predictor, else the nominal rest lengths; repair; nearest fitting --pool "
        "configuration as the fallback), morph quasi-statically between them, check every "
        "frame against every plate, and write the figures. Exit code 1 when the robot does "
        "not get through.",
    )
    add_structure_option(course)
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
    course.add_argument(
        "--html",
        action="store_true",
        help="also write OUT/COURSE.html, an interactive 3-D view (the view extra: plotly)",
    )
    course.add_argument("--out", type=Path, default=Path("runs/course"), help="output folder")
    course.set_defaults(run=_run_course)


def _run_structure(args: argparse.Namespace) -> int:
    from tensegrity_rs.card import nominal_summary

    s = _structure(args.structure)
    if args.write is not None:
        _check_out(argparse.Namespace(out=args.write, force=args.force))
    n = nominal_summary(s)
    rods = int(s.is_rod.sum())
    print(f"{args.structure}: nodes {s.num_nodes}, rods {rods}, cables {s.num_members - rods}, "
          f"actuated {len(s.actuated_indices)}")  # fmt: skip
    print(f"  digest {s.digest}")
    print(f"  nominal equilibrium: stable={n['stable']}, residual {n['residual']:.1e}, "
          f"stability margin {n['stability_margin']:.3e} (smallest non-rigid Hessian "
          "eigenvalue)")  # fmt: skip
    for kind in ("rods", "cables"):
        mask = s.is_rod if kind == "rods" else ~s.is_rod
        if mask.any():
            length, rest = n[f"{kind[:-1]}_lengths"], s.rest_lengths[mask]
            print(f"  {kind}: lengths {length['min']:.4f} .. {length['max']:.4f}, "
                  f"rest lengths {rest.min():g} .. {rest.max():g}")  # fmt: skip
    print(f"  width: exact minimum {n['min_width']:.4f}, largest node distance "
          f"{n['max_width']:.4f}")  # fmt: skip
    if args.write is not None:
        print(f"wrote {s.write(args.write, overwrite=args.force)}", file=sys.stderr)
    return 0


def add_structure(subparsers: argparse._SubParsersAction) -> None:
    """``tensegrity structure SPEC [--write OUT.json]``: check a robot, convert its file."""
    p = subparsers.add_parser(
        "structure",
        help="check a robot (nominal equilibrium, stability, widths); convert it to JSON",
        description="Solve and check the nominal equilibrium of a robot and print its "
        "summary; with --write, store it as a structure file (docs/structure-file.md), e.g. "
        "to convert the authors' MATLAB file for tensegrity-gen.",
    )
    p.add_argument("structure", metavar="SPEC", help=STRUCTURE_HELP)
    p.add_argument("--write", type=Path, default=None, metavar="OUT.json",
                   help="write the structure file")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace OUT.json if it exists")
    p.set_defaults(run=_run_structure)


COMMANDS: list[Callable[..., None]] = [
    add_generate,
    add_train_commands,
    add_course,
    add_structure,
    add_card,
]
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
