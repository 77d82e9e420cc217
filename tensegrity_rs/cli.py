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
from typing import TYPE_CHECKING, Any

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


def positive_int(text: str) -> int:
    """An argparse type: a positive integer (``--shards``, ``--num-cpus``).

    Example:
        >>> positive_int("4")
        4
    """
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def add_ray_options(p: argparse.ArgumentParser) -> None:
    """``--ray [ADDRESS]`` and ``--num-cpus``: run on Ray (docs/cluster.md)."""
    p.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run as Ray tasks (pip install tensegrity_rs[cluster]): alone, on a local Ray "
        "instance started for the run (or the cluster named by RAY_ADDRESS); with ADDRESS "
        "(HOST:PORT of `ray start --head`, ray://HOST:PORT, auto), on that cluster",
    )
    p.add_argument(
        "--num-cpus",
        type=positive_int,
        default=None,
        help="CPUs of the local Ray instance of --ray (default: all cores)",
    )


def ray_session(args: argparse.Namespace) -> Any:
    """The Ray session of ``--ray [ADDRESS]``; ``--num-cpus`` sizes a local instance only
    (refused otherwise rather than ignored)."""
    from tensegrity_rs import cluster

    check_num_cpus(args)
    return cluster.session(args.ray or None, num_cpus=args.num_cpus)


def check_num_cpus(args: argparse.Namespace) -> None:
    if args.num_cpus is not None and args.ray not in ("", "local"):
        raise _core.TensegrityInputError(
            "--num-cpus: sizes the local Ray instance of --ray alone; "
            + ("a cluster has its own CPUs" if args.ray else "pass --ray too")
        )


def _shard_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--shards",
        type=positive_int,
        default=None,
        metavar="N",
        help="make the job as N shards and write OUT as a dataset folder (one Parquet file "
        "per shard and manifest.json); with --ray the shards run as Ray tasks",
    )
    add_ray_options(p)


def _output_options(p: argparse.ArgumentParser, sharded: bool = False) -> None:
    threads = "worker threads (default: all cores" + ("; per task with --ray, default 1)"
                                                       if sharded else ")")  # fmt: skip
    p.add_argument("--threads", type=int, default=None, help=threads)
    p.add_argument("--force", action="store_true", help="replace OUT if it exists")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    if not sharded:
        p.add_argument("out", type=Path, metavar="OUT.parquet", help="output Parquet file")
        return
    # Optional for argparse only: in `--ray OUT` the option takes OUT as its address, and
    # _ray_out gives it back.
    p.add_argument(
        "out",
        type=Path,
        nargs="?",
        metavar="OUT",
        help="output Parquet file (a folder with --shards)",
    )


def _ray_out(args: argparse.Namespace) -> None:
    """OUT is required: where it is missing, ``--ray`` took it for an address, unless it
    is written as one (then OUT was left off, and the job must not run on a local
    instance into a folder named after the address)."""
    from tensegrity_rs.cluster import looks_like_address

    if args.out is None:
        if not args.ray or looks_like_address(args.ray):
            raise _core.TensegrityInputError("OUT: the output path is missing")
        args.out, args.ray = Path(args.ray), ""
    check_num_cpus(args)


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


def _sharded(
    args: argparse.Namespace, job: Callable, source: object, read: Callable, **kwargs: object
) -> int:
    """``--shards N`` (with ``--ray`` or not): the job's shards written as a dataset folder,
    then read back with ``read`` for the counts. Without Ray the shards run one after
    another in this process, with Ray as tasks; the folders are the same."""
    from tensegrity_rs.datasets import _check_folder_destination, local_shards, write_folder

    if args.shard is not None:
        raise _core.TensegrityInputError("--shard: is one shard; --shards N makes all N")
    _check_folder_destination(args.out, args.force)
    if args.shards > args.count:
        raise _core.TensegrityInputError(
            f"--shards: {args.shards} shards of a job of {args.count} would leave some empty"
        )
    write = lambda parts: write_folder(  # noqa: E731
        args.out, args.shards, parts, overwrite=args.force, progress=not args.quiet
    )
    if args.ray is None:
        write(local_shards(job, source, args.count, shards=args.shards, threads=args.threads,
                           **kwargs))  # fmt: skip
    else:
        from tensegrity_rs import cluster

        with ray_session(args):
            cpus = args.threads or 1  # a task's solver threads, and the CPUs it reserves
            shards = cluster.map_shards(
                job, source, args.count, shards=args.shards, cpus_per_task=cpus, **kwargs
            )
            write(shards)
    return _done(args, read(args.out).counts)


def _run_pool(args: argparse.Namespace) -> int:
    from tensegrity_rs.datasets import Pool, generate_pool

    settings = {
        "spread": args.spread,
        "seed": args.seed,
        "tol": args.tol,
        "max_iter": args.max_iter,
        "keep_slack": args.keep_slack,
    }
    _ray_out(args)
    if args.shards is not None or args.ray is not None:
        _need_shards(args)
        return _sharded(args, generate_pool, _structure(args.structure), Pool.read, **settings)
    _check_out(args)
    pool = generate_pool(
        _structure(args.structure),
        args.count,
        shard=args.shard,
        threads=args.threads,
        progress=not args.quiet,
        **settings,
    )
    pool.write(args.out, overwrite=args.force)
    return _done(args, pool.counts)


def _need_shards(args: argparse.Namespace) -> None:
    if args.shards is None:
        raise _core.TensegrityInputError("--ray: runs a job's shards; pass --shards N too")


def _run_openings(args: argparse.Namespace) -> int:
    from tensegrity_rs.datasets import Openings, Pool, label_openings

    _ray_out(args)
    sharded = args.shards is not None or args.ray is not None
    if sharded:
        _need_shards(args)
        from tensegrity_rs.datasets import _check_folder_destination

        _check_folder_destination(args.out, args.force)
    else:
        _check_out(args)
    width_range = None if args.width_range is None else _core.parse_width_range(args.width_range)
    settings = {
        "seed": args.seed,
        "distribution": args.distribution,
        "width_range": width_range,
        "max_draws": args.max_draws,
        "criterion": args.criterion,
        "clearance": args.clearance,
    }
    pool = Pool.read(args.pool, _expected(args))
    if sharded:
        return _sharded(args, label_openings, pool, Openings.read, **settings)
    labels = label_openings(
        pool,
        args.count,
        shard=args.shard,
        threads=args.threads,
        progress=not args.quiet,
        **settings,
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
    _shard_options(pool)
    _output_options(pool, sharded=True)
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
    openings.add_argument(
        "--pool", type=Path, required=True, help="the pool file or folder to label against"
    )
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
    _shard_options(openings)
    _output_options(openings, sharded=True)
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
    if args.mujoco is not None:  # MuJoCo installed and a good speed, before the run
        from tensegrity_rs import mujoco

        speed = mujoco.parse_speed(args.mujoco)
        try:
            mujoco._mujoco()
        except ImportError as e:
            raise _core.TensegrityInputError(f"--mujoco: {e}") from None
    scene = None
    if args.scene not in ("random", "slots", "windows"):
        from tensegrity_rs.scene import read_scene

        scene = read_scene(args.scene)  # a course file: refused before any work
    structure = _structure(args.structure or (scene and scene.structure) or "six-bar")
    bounds = actuator_bounds(structure, args.spread)  # bad --spread: refused before any work
    if scene is not None:
        course = scene.course
    elif args.scene == "random":
        course = random_course(structure, args.count, args.seed)
    else:
        course = preset_course(structure, args.scene)
    proposer = fallbacks = None
    if args.predictor is not None:
        from tensegrity_rs.predictor import Predictor

        predictor = Predictor.load(args.predictor)
        predictor.check_structure(structure)
        proposer = predictor_proposer(predictor)
    if args.pool is not None:
        fallbacks = pool_proposer(Pool.read(args.pool, structure))
    result = run_course(structure, course, proposer, fallbacks=fallbacks, bounds=bounds)
    if args.mujoco is not None:  # replayed before anything is written: it may refuse the speed
        lines, replay = mujoco.course_report(result, speed)
    args.out.mkdir(exist_ok=True)
    print(result.table())
    figures = [plot_course(result, args.out / f"{course.name}.png")]
    figures += [plot_opening(result, k, args.out / f"{course.name}-opening-{k}.png")
                for k in range(len(course.openings))]  # fmt: skip
    if not args.no_animation:
        figures.append(animate_course(result, args.out / f"{course.name}.gif"))
    if args.html:
        figures.append(view_course(result, args.out / f"{course.name}.html"))
    passed = result.passed
    if args.mujoco is not None:
        if replay is not None:
            lines += mujoco.frame_lines(replay, args.out)
        print("\n".join(lines))
        passed = passed and replay is not None and replay.passed
    print("\n".join(f"wrote {f}" for f in figures), file=sys.stderr)
    return 0 if passed else 1


def add_course(subparsers: argparse._SubParsersAction) -> None:
    """``tensegrity course``: run a robot (``--structure``) through an obstacle course."""
    course = subparsers.add_parser(
        "course",
        help="run the robot through a course of plate pairs and windows; figures and an animation",
        description="Certify a configuration for every obstacle of a course (network proposal "
        "with --predictor, for a window its most restrictive slab, else the nominal rest "
        "lengths; repair; nearest fitting --pool configuration as the fallback), morph "
        "quasi-statically between them, check every frame against every plate and wall, and "
        "write the figures. Exit code 1 when the robot does not get through.",
    )
    course.add_argument("--structure", default=None, metavar="SPEC",
                        help=STRUCTURE_HELP + " (default: the course file's structure, else "
                        "six-bar)")  # fmt: skip
    course.add_argument(
        "--scene",
        default="slots",
        help="slots or windows (presets), random, or a course file PATH.json|PATH.toml "
        "(docs/courses.md)",
    )
    course.add_argument("--count", type=int, default=6, help="openings of a random scene")
    course.add_argument("--seed", type=int, default=0, help="seed of a random scene")
    course.add_argument("--predictor", type=Path, default=None, help="checkpoint directory")
    course.add_argument("--pool", type=Path, default=None, help="pool file for fallbacks")
    course.add_argument(
        "--spread",
        type=float,
        default=None,
        help="actuator range: every actuated rest length within [smallest actuated nominal "
        "rest length - spread, largest + spread] (default: the structure's actuator_limits, "
        "(0.15, 0.35) for the six-bar)",
    )
    course.add_argument("--no-animation", action="store_true", help="skip the GIF")
    course.add_argument(
        "--html",
        action="store_true",
        help="also write OUT/COURSE.html, an interactive 3-D view (the view extra: plotly)",
    )
    course.add_argument(
        "--mujoco",
        metavar="SPEED",
        default=None,
        help="also replay the run in MuJoCo at SPEED rest length per second, or 'fastest': "
        "find the fastest speed that passes (the mujoco extra; docs/mujoco.md)",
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
    lo, hi = n["actuator_limits"]
    print(f"  rules: cables {n['cable_law']}, rod radius {n['rod_radius']:g}, actuator "
          f"limits {lo:g} .. {hi:g}")  # fmt: skip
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
    # SIGTERM (timeout, Slurm, Kubernetes) unwinds like Ctrl-C, so that temporary outputs
    # are removed by the same clean-up; only where this runs in the main thread.
    terminate = _Terminated.install()
    try:
        return int(args.run(args))
    except (_core.TensegrityInputError, OSError) as e:
        print(f"tensegrity: error: {e}", file=sys.stderr)
        return 2
    except _Terminated:
        print("tensegrity: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("tensegrity: interrupted", file=sys.stderr)
        return 130
    finally:
        terminate()


class _Terminated(BaseException):
    """Raised in the main thread on SIGTERM (a BaseException, like KeyboardInterrupt, so that
    no `except Exception` swallows it)."""

    @classmethod
    def install(cls) -> Callable[[], None]:
        """Installs the SIGTERM handler; returns what restores the previous one."""
        import signal
        import threading

        if threading.current_thread() is not threading.main_thread():
            return lambda: None

        def handler(signum: int, frame: object) -> None:
            raise cls()

        previous = signal.signal(signal.SIGTERM, handler)
        return lambda: signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    raise SystemExit(main())
