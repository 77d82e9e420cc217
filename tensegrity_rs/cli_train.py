"""``tensegrity train`` and ``tensegrity evaluate``: the Table-1 grid from the command line.

``tensegrity_rs/cli.py`` registers them through :func:`add_subcommands`; run them as
``tensegrity train ...`` or ``python -m tensegrity_rs.cli train ...``.

Data come either from ``--arrays`` (an ``.npz`` with the keys of
``tensegrity_rs.datasets.training_arrays``) or are generated with the datasets module
(``--pool-size``, ``--openings``, ``--spread``, ``--clearance``, ``--seed``).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import time
import zipfile
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tensegrity_rs import _core
from tensegrity_rs.structure import Structure

if TYPE_CHECKING:
    import torch

    from tensegrity_rs.training import Profile


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``train`` and ``evaluate`` to a ``tensegrity`` argument parser.

    Example:
        >>> p = argparse.ArgumentParser(); add_subcommands(p.add_subparsers(dest="cmd"))
        >>> p.parse_args(["train", "--profile", "quick"]).profile
        'quick'
    """
    from tensegrity_rs.cli import add_ray_options, add_structure_option

    train = subparsers.add_parser("train", help="train Table-1 layouts and evaluate them")
    add_structure_option(train)
    _data_arguments(train)
    train.add_argument("--profile", default="default", help="paper, default or quick")
    train.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a profile setting, e.g. --set epochs=60 (repeatable)",
    )
    train.add_argument("--layouts", default="80-80-60-50", help="comma-separated, or all")
    train.add_argument("--train-fractions", default="1.0", help="e.g. 0.1,0.25,0.5,1.0")
    train.add_argument("--label", default=None, help="protocol name in the results")
    train.add_argument("--out", default="runs/predictor", help="results directory")
    train.add_argument("--device", default=None, help="cpu or cuda (default: cuda if there)")
    train.add_argument("--no-progress", action="store_true")
    add_ray_options(train)
    train.set_defaults(run=train_command)

    ev = subparsers.add_parser("evaluate", help="FK-verified accuracy of a saved predictor")
    ev.add_argument("model", help="checkpoint directory written by `tensegrity train`")
    add_structure_option(ev, None)
    _data_arguments(ev)
    ev.add_argument("--no-progress", action="store_true")
    ev.set_defaults(run=evaluate_command)


def _data_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--arrays",
        default=None,
        help=".npz of training arrays (the keys of tensegrity_rs.training_arrays, optionally "
        "tightest_width); without it the data are generated from the options below",
    )
    p.add_argument("--pool-size", type=int, default=20_000, help="pool size (default: 20000)")
    p.add_argument("--openings", type=int, default=40_000, help="openings (default: 40000)")
    p.add_argument(
        "--spread",
        type=float,
        default=None,
        help="actuated rest lengths uniform in nominal +/- spread (default: 40%% of the "
        "smallest actuated nominal rest length, 0.1 for the six-bar)",
    )
    p.add_argument(
        "--clearance",
        type=float,
        default=0.03,
        help="label with the best configuration fitting (1 - clearance) h (default: 0.03)",
    )
    p.add_argument(
        "--distribution",
        default="tight",
        help="how openings are drawn: tight (widths between the narrowest pool width and the "
        "nominal width) or authors (widths uniform in --width-range, kept when the pool fits "
        "them); default: tight",
    )
    p.add_argument(
        "--width-range",
        default=None,
        metavar="LO,HI",
        help="width range of --distribution authors (default: 0.05,1.05)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of pool and openings (default: 0)")


def load_arrays(args: argparse.Namespace, structure: Structure) -> tuple[dict, dict[str, Any]]:
    """Training arrays and their provenance from ``--arrays`` or the datasets module.

    Generated arrays carry ``tightest_width``: the narrowest width of any usable pool
    configuration along each opening's normal (for accuracy by tightness).
    """
    if args.arrays:
        path = Path(args.arrays)
        if not path.is_file():
            raise _core.TensegrityInputError(f"arrays: {path} does not exist")
        try:
            with np.load(path) as f:
                arrays = {k: f[k] for k in f.files}
        except (ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
            # np.load reads a non-.npz file as a pickle and refuses it (ValueError)
            raise _core.TensegrityInputError(f"arrays: {path} is not a readable .npz ({e})") from e
        _check_arrays_structure(arrays, structure)
        return arrays, {"source": str(path), "distribution": "given"}
    from tensegrity_rs import datasets
    from tensegrity_rs.morphing import default_spread
    from tensegrity_rs.openings import narrowest_along

    progress = not args.no_progress
    width_range = None if args.width_range is None else _core.parse_width_range(args.width_range)
    spread = default_spread(structure) if args.spread is None else args.spread
    pool = datasets.generate_pool(
        structure, args.pool_size, spread=spread, seed=args.seed, progress=progress
    )
    openings = datasets.label_openings(
        pool,
        args.openings,
        seed=args.seed + 1,
        clearance=args.clearance,
        distribution=args.distribution,
        width_range=width_range,
        progress=progress,
    )
    provenance = {
        "pool_size": args.pool_size,
        "openings": args.openings,
        "spread": spread,
        "clearance": args.clearance,
        "seed": args.seed,
        "distribution": args.distribution,
        "sampling": openings.metadata["sampling"],
        "pool_counts": pool.counts,
        "openings_counts": openings.counts,
    }
    arrays = datasets.training_arrays(openings, pool)
    arrays["tightest_width"] = np.asarray(
        narrowest_along(pool.positions, arrays["directions"], pool.usable)
    )
    return arrays, provenance


def _check_arrays_structure(arrays: dict, structure: Structure) -> None:
    """Training arrays of another structure are refused: other actuated or node counts, or
    label shapes that are not equilibria of this structure's members at their rest lengths.

    The .npz carries no structure identity, so the physics decides: the net node force of
    the first 1000 labels must stay below 1e-4 of a typical member force (max stiffness x
    median rest length); a structure differing in one stiffness leaves forces of the order
    of a member force.
    """
    from tensegrity_rs.equilibrium import forces

    k, n = len(structure.actuated_indices), structure.num_nodes
    shapes = {"rest_lengths": (k,), "positions": (n, 3)}
    for key, shape in shapes.items():
        if key in arrays and np.shape(arrays[key])[1:] != shape:
            raise _core.TensegrityInputError(
                f"arrays: {key} has shape {np.shape(arrays[key])}, but the structure has "
                f"{k} actuated members and {n} nodes: the dataset is of another structure"
            )
    if "rest_lengths" not in arrays or "positions" not in arrays:
        return  # training_arrays' own key check names what is missing
    rest = structure.full_rest_lengths(np.asarray(arrays["rest_lengths"], float)[:1000])
    labels = np.asarray(arrays["positions"], float)[:1000]
    net = np.abs([forces(structure, x, r) for x, r in zip(labels, rest)])
    scale = structure.stiffness.max() * np.median(structure.rest_lengths)
    if net.size and not net.max() <= 1e-4 * scale:  # NaN fails too
        raise _core.TensegrityInputError(
            f"arrays: the label shapes are not equilibria of this structure (net node force "
            f"up to {net.max():.2e}, allowed {1e-4 * scale:.1e}): the dataset is of another "
            "structure"
        )


def _overrides(pairs: list[str]) -> dict[str, Any]:
    from tensegrity_rs.training import Profile

    types = {f.name: f.type for f in dataclasses.fields(Profile)}
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or key not in types:
            raise _core.TensegrityInputError(
                f"--set: expected KEY=VALUE with KEY one of {sorted(types)}, got {pair!r}"
            )
        kind = str(types[key])
        if kind == "bool":
            if value.lower() not in _BOOLS:
                raise _core.TensegrityInputError(
                    f"--set: {key}: must be one of {', '.join(_BOOLS)}, got {value!r}"
                )
            out[key] = _BOOLS[value.lower()]
        elif kind in ("int", "float"):
            out[key] = _number(value, int if kind == "int" else float, f"--set: {key}")
        else:
            out[key] = value
    return out


_BOOLS = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}


def _number(text: str, kind: type, name: str) -> Any:
    """``text`` parsed as ``kind`` (int or float); else a TensegrityInputError naming ``name``."""
    try:
        return kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a real number"
        raise _core.TensegrityInputError(f"{name}: must be {what}, got {text!r}") from None


def _fractions(text: str) -> list[float]:
    """The ``--train-fractions`` list: comma-separated shares in (0, 1].

    Example:
        >>> _fractions("0.5,1")
        [0.5, 1.0]
    """
    fractions = [_number(f, float, "--train-fractions") for f in text.split(",")]
    for f in fractions:
        if not 0 < f <= 1:  # NaN fails too
            raise _core.TensegrityInputError(f"--train-fractions: must be in (0, 1], got {f:g}")
    return fractions


def train_task(
    structure: Structure,
    arrays: dict,
    provenance: dict[str, Any],
    profile: Profile,
    label: str,
    layout: str,
    fraction: float,
    device: str | torch.device | None,
    baseline: bool,
    progress: bool = False,
) -> dict[str, Any]:
    """One task of the grid: all repeats of ``layout`` at training share ``fraction``,
    trained and evaluated (with the protocol's baselines where ``baseline``). Returns the
    ``runs`` and ``history`` frames and the best repeat's checkpoint as file contents
    (``checkpoint``: name -> bytes), so a task on another machine ships its results back
    to the driver that writes them. The single-process grid and the Ray grid both run it.
    """
    import tempfile

    import polars as pl

    from tensegrity_rs.evaluation import baseline_runs, evaluate, history_frame
    from tensegrity_rs.training import train_layout

    res = train_layout(
        structure,
        arrays,
        layout,
        profile,
        train_fraction=fraction,
        device=device,
        progress=progress,
        provenance=provenance,
    )
    run = evaluate([res], arrays, label)
    runs = pl.concat([baseline_runs(res, arrays, label), run]) if baseline else run
    with tempfile.TemporaryDirectory() as tmp:
        saved = res.predictor().save(Path(tmp) / "model")
        checkpoint = {f.name: f.read_bytes() for f in sorted(saved.iterdir())}
    return {"runs": runs, "history": history_frame([res], label), "checkpoint": checkpoint}


def _model_name(label: str, layout: str, fraction: float) -> str:
    return f"{label}-{layout}" + ("" if fraction == 1.0 else f"-{fraction:g}")


def _write_tree(files: dict[str, bytes], path: Path) -> None:
    """Writes ``files`` as the folder ``path``: filled under a temporary sibling name and
    renamed into place, so a folder that exists is complete; an old one is replaced."""
    import secrets
    import shutil

    tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    old = tmp.with_suffix(".old")
    tmp.mkdir(parents=True)
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        if path.exists():  # moved aside first: a crash never leaves no folder at all
            path.rename(old)
        tmp.rename(path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


def _save_checkpoint(files: dict[str, bytes], out: Path, name: str) -> None:
    (out / "models").mkdir(parents=True, exist_ok=True)
    _write_tree(files, out / "models" / name)


def _arrays_digest(arrays: dict) -> str:
    """SHA-256 of the training arrays (keys, dtypes, shapes, bytes): the data of a job."""
    import hashlib

    h = hashlib.sha256()
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key])
        h.update(f"{key}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return "sha256:" + h.hexdigest()


def _grid_job(
    structure: Structure, arrays: dict, profile: Profile, provenance: dict, device: str
) -> dict[str, Any]:
    """What a grid's results folder belongs to: resuming into it needs the same."""
    return {
        "structure": structure.digest,
        "arrays": _arrays_digest(arrays),
        "profile": dataclasses.asdict(profile),
        "dataset": provenance,
        "device": device,
    }


def _open_results(folder: Path, job: dict) -> Path:
    """The task folder of a resumable grid in ``folder``; ``job.json`` there must name
    this job (else an error: the folder holds another job's results)."""
    tasks = folder / "tasks"
    stamp = folder / "job.json"
    text = json.dumps(job, indent=1, sort_keys=True, default=str)
    if stamp.is_file():
        try:
            stored = json.loads(stamp.read_text())
        except ValueError:
            stored = None
        if not isinstance(stored, dict):
            raise _core.TensegrityInputError(
                f"--out: {stamp} is not the job.json of a grid; pass another --out or --label"
            )
        fresh = json.loads(text)
        if stored != fresh:
            keys = fresh.keys() | stored.keys()
            differs = sorted(k for k in keys if fresh.get(k) != stored.get(k))
            raise _core.TensegrityInputError(
                f"--out: {folder} holds the results of another job (its {', '.join(differs)} "
                "differ); pass another --out or --label"
            )
    elif folder.exists() and any(folder.iterdir()):
        raise _core.TensegrityInputError(
            f"--out: {folder} holds results that are not of a resumable (--ray) grid; "
            "pass another --out or --label"
        )
    else:
        folder.mkdir(parents=True, exist_ok=True)
        partial = stamp.with_name(".job.json.tmp")  # renamed into place: never half written
        partial.write_text(text)
        partial.replace(stamp)
    tasks.mkdir(exist_ok=True)
    return tasks


def train_command(args: argparse.Namespace) -> int:
    """Train the chosen layouts, save the best predictor of each, write the results table.

    The estimated training time is printed before training starts, and the results
    (``runs.parquet``, ``history.parquet``, ``table1.md``) are rewritten after every layout,
    so a long grid (``--layouts all`` with the paper profile, ``--device cuda``) leaves
    its finished layouts behind if it is stopped. Every protocol's table carries the
    baselines (always nominal, nearest neighbour, the label itself) on the same split.
    With ``--ray`` every (training share, layout) is a Ray task, written at once to
    ``OUT/LABEL/tasks/`` as it finishes; rerunning the command skips the finished tasks
    (docs/cluster.md).
    """
    import polars as pl

    from tensegrity_rs.cli import _structure, check_num_cpus, ray_session
    from tensegrity_rs.evaluation import headline_table, table1, write_results
    from tensegrity_rs.training import (
        LAYOUTS,
        estimate_seconds,
        get_layout,
        get_profile,
        resolve_device,
    )

    structure = _structure(args.structure)
    profile = get_profile(args.profile, **_overrides(args.set))
    layouts = list(LAYOUTS) if args.layouts == "all" else args.layouts.split(",")
    layouts = [get_layout(name)[0] for name in layouts]
    fractions = _fractions(args.train_fractions)
    out = Path(args.out)
    label = args.label or profile.name
    grid = [(fraction, name) for fraction in fractions for name in layouts]
    check_num_cpus(args)
    if args.ray is not None:
        # Joined (or started) before the data are made: a bad address fails at once.
        with ray_session(args):
            arrays, provenance = load_arrays(args, structure)
            results = _ray_grid(args, structure, arrays, provenance, profile, label, grid, out)
        runs = [results[task]["runs"] for task in grid]
        hist = [results[task]["history"] for task in grid]
        paths = write_results(pl.concat(runs), pl.concat(hist), out / label)
    else:
        device = resolve_device(args.device)
        arrays, provenance = load_arrays(args, structure)
        estimate = sum(
            estimate_seconds(structure, arrays, layouts, profile, device=device).values()
        )
        print(
            f"{label}: {len(layouts)} layout(s) x {len(fractions)} training share(s), "
            f"{profile.repeats} repeats, {profile.epochs} epochs on {device}: about "
            f"{estimate * len(fractions) / 60:.1f} min of training, measured from a few steps "
            "(early stopping may end it sooner)",
            flush=True,
        )
        _write_profile(out / label, profile, provenance)
        runs, hist = [], []
        for fraction, name in grid:
            t0 = time.perf_counter()
            done = train_task(
                structure, arrays, provenance, profile, label, name, fraction, device,
                baseline=name == layouts[0],  # the split does not depend on the layout
                progress=not args.no_progress,
            )  # fmt: skip
            runs.append(done["runs"])
            hist.append(done["history"])
            _save_checkpoint(done["checkpoint"], out, _model_name(label, name, fraction))
            paths = write_results(pl.concat(runs), pl.concat(hist), out / label)
            _print_task(label, name, fraction, done, time.perf_counter() - t0)
    all_runs = pl.concat(runs)
    print(table1(all_runs))
    print(headline_table(all_runs, "80-80-60-50" if "80-80-60-50" in layouts else layouts[0]))
    print(f"results: {paths['runs']}, {paths['history']}, {paths['table']}")
    return 0


def _write_profile(folder: Path, profile: Profile, provenance: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "profile.json").write_text(
        json.dumps({"profile": dataclasses.asdict(profile), "dataset": provenance}, indent=1)
    )


def _print_task(label: str, name: str, fraction: float, done: dict, seconds: float) -> None:
    import polars as pl

    run = done["runs"].filter(pl.col("method") == "network")
    print(
        f"{label} [{name}] share {fraction:g}: accuracy "
        f"{run['accuracy'].mean():.4f} +/- {run['accuracy'].std() or 0:.4f}, "
        f"mse {run['mse'].mean():.4f} ({seconds:.0f} s)",
        flush=True,
    )


def _ray_grid(
    args: argparse.Namespace,
    structure: Structure,
    arrays: dict,
    provenance: dict,
    profile: Profile,
    label: str,
    grid: list[tuple[float, str]],
    out: Path,
) -> dict[tuple[float, str], dict[str, Any]]:
    """The grid as Ray tasks, one per (training share, layout) with all its repeats (they
    train as one stacked network and share its early stopping, so splitting them would
    change the numbers). Finished tasks of an earlier run of the same job are read back
    from ``OUT/LABEL/tasks/``; each new one is written there (and its checkpoint to
    ``OUT/models/``) as soon as it finishes."""
    import polars as pl

    from tensegrity_rs.cluster import require_ray, run_tasks, task_resources

    ray = require_ray()
    folder = out / label
    options, device = task_resources(args.device)
    tasks = _open_results(folder, _grid_job(structure, arrays, profile, provenance, device))
    _write_profile(folder, profile, provenance)
    results: dict[tuple[float, str], dict[str, Any]] = {}
    todo = []
    for fraction, name in grid:
        model = _model_name(label, name, fraction)
        where = tasks / model
        if where.is_dir() and (out / "models" / model).is_dir():
            results[fraction, name] = {
                key: pl.read_parquet(where / f"{key}.parquet") for key in ("runs", "history")
            }
        else:
            todo.append((fraction, name))
    print(
        f"{label}: {len(grid)} task(s) on Ray ({device}), {len(results)} already finished "
        f"in {tasks}, {len(todo)} to run",
        flush=True,
    )
    if todo:
        ref = ray.put(arrays)  # shipped once, read by every task
        calls = [
            (
                (structure, ref, provenance, profile, label, name, fraction, device),
                {"baseline": name == grid[0][1]},  # as in one process: the first layout
            )
            for fraction, name in todo
        ]
        t0 = time.perf_counter()
        for index, done in run_tasks(train_task, calls, options=options):
            fraction, name = todo[index]
            model = _model_name(label, name, fraction)
            _save_checkpoint(done["checkpoint"], out, model)
            frames = {}
            for key in ("runs", "history"):
                buffer = io.BytesIO()
                done[key].write_parquet(buffer)
                frames[f"{key}.parquet"] = buffer.getvalue()
            _write_tree(frames, tasks / model)
            results[fraction, name] = done
            _print_task(label, name, fraction, done, time.perf_counter() - t0)
    return results


def evaluate_command(args: argparse.Namespace) -> int:
    """FK-verified accuracy of a saved predictor on a set of labelled openings, overall and
    on the openings that need morphing (slack h / w_nominal < 1), beside the always-nominal
    baseline (which passes exactly the openings with slack >= 1)."""
    from tensegrity_rs.cli import _expected
    from tensegrity_rs.evaluation import difficulty, fk_verify
    from tensegrity_rs.openings import width
    from tensegrity_rs.predictor import Predictor

    pred = Predictor.load(args.model)
    expected = _expected(args)
    if expected is not None:
        pred.check_structure(expected)
    arrays, _ = load_arrays(args, pred.structure)
    a, h = arrays["directions"], arrays["widths"]
    rest, pos = pred.predict(a, h)
    chk = fk_verify(pred.structure, rest, a, h)
    morph = difficulty(pred.structure, a, h)["slack"] < 1
    labels_fit = width(arrays["positions"], a, paired=True) <= h
    shape_err = np.sqrt(((chk.positions - pos) ** 2).sum(-1).mean())
    on_morph = f"{chk.accurate[morph].mean():.4f}" if morph.any() else "-"
    print(
        "| openings | FK-verified accuracy | need morphing (slack < 1) | accuracy on those "
        "| always nominal | labels that fit | converged | stable | predicted-vs-FK shape RMS |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    print(
        f"| {len(h)} | {chk.accurate.mean():.4f} | {morph.mean():.4f} | {on_morph} "
        f"| {1 - morph.mean():.4f} | {labels_fit.mean():.4f} "
        f"| {chk.converged.mean():.4f} | {chk.stable.mean():.4f} | {shape_err:.2e} |"
    )
    return 0
