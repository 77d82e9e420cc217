"""The robot card: any tensegrity, from a structure to a trained, certified predictor.

:func:`robot_card` runs, for one structure: the nominal equilibrium and its stability; a
pool of equilibria with its convergence and stability shares; the inverse-fitting widths
(SVD and exact); direct-fitting openings; a predictor trained with our default protocol
and FK-verified beside the baselines and by slack; certified morphing on the held-out
openings; and a short obstacle course. It writes ``OUT/card.md`` with the figures and
``OUT/card.json`` with the headline numbers, which :func:`compare` lays side by side.

Sizes come from the structure, never from six-bar constants (:func:`card_sizes`):

- rest-length spread: a fraction of the smallest actuated nominal rest length, the largest
  of 40%, 20%, 10%, ... (40% is the six-bar's 0.25 +/- 0.1) at which at least 95% of a
  probe pool is converged and stable, so a robot that buckles at large changes gets a
  smaller range instead of a pool of failures;
- actuator range of morphing and the course: smallest actuated nominal rest length minus
  the spread to the largest plus the spread (one scalar range for every actuator);
- pool: 400 samples per actuated member, at least 2,000 and at most 10,000; openings:
  twice the pool; widths relative to the robot's nominal widths;
- training: the same work for every robot, 2.4 million opening-epochs (120 epochs of the
  largest data set), at most 300 epochs (the default profile's); patience a quarter;
- label clearance: our 3%, or a quarter of the pool's median reach (how much narrower
  than nominal it gets along a direction) where that is less;
- course: gaps 25% to 90% of the way from the pool's narrowest width along the normal
  to the nominal width; distances and plates in multiples of the nominal diameter.

Command line: ``tensegrity card --structure SPEC --out runs/NAME [--size tiny|default]``;
``python -m tensegrity_rs.card compare CARD_DIR... --out docs/robots.md`` builds the
comparison page.

Example:
    >>> import tensegrity_rs as tr
    >>> card_sizes(tr.prism(4), "tiny").pool
    100
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from tensegrity_rs import _core
from tensegrity_rs._checks import SEED_MAX, integer
from tensegrity_rs.structure import Structure

if TYPE_CHECKING:
    from tensegrity_rs.datasets import Pool
    from tensegrity_rs.predictor import Predictor
    from tensegrity_rs.training import LayoutResult

Size = Literal["default", "tiny"]

SIZES: dict[str, dict[str, int]] = {
    # The default card: minutes on 2 cores for the six-bar (the largest of the three robots).
    "default": {
        "pool_per_actuated": 400,
        "pool_min": 2_000,
        "pool_max": 10_000,
        "epochs_max": 300,
        "opening_epochs": 2_400_000,
        "repeats": 3,
        "course": 6,
        "steps": 20,
        "frames": 24,
        "probe": 512,
    },
    # Seconds: the tests and the docstring examples.
    "tiny": {
        "pool_per_actuated": 10,
        "pool_min": 100,
        "pool_max": 300,
        "epochs_max": 3,
        "opening_epochs": 1_800,
        "repeats": 1,
        "course": 2,
        "steps": 4,
        "frames": 4,
        "probe": 64,
    },
}
"""Per card size: pool samples per actuated member and the pool's bounds; training epochs
(``opening_epochs`` / openings, at most ``epochs_max``: the same training work for every
robot, 120 epochs of the largest data set, more epochs for smaller ones) and repeats; course
openings, morphing steps and frames between openings; the probe pool of the spread rule."""

OPENINGS_PER_SAMPLE = 2
"""Direct-fitting openings per pool sample."""
USABLE_TARGET = 0.95
"""The spread rule's least converged-and-stable share of the probe pool."""
PROBE_HALVINGS = 6
"""How often the spread rule halves the fraction before it gives up (40% down to 1.25%)."""
CLEARANCE = 0.03
"""Label clearance of our protocol (labels fit ``(1 - 0.03) h``), at most; a robot that
deforms less gets less (:func:`label_clearance`)."""
COURSE_FRACTION = (0.25, 0.9)
"""Course gaps: this share of the way from the narrowest width the pool reaches along the
normal (0) to the nominal width (1)."""
LAYOUT = "80-80-60-50"
"""The hidden layout trained (the paper's best of Table 1)."""
_PROBE_SEED_OFFSET = 7_919  # the probe draws other samples than the pool
_FIGURES = ("nominal.png", "inverse_widths.png", "learning_curves.png", "course.png")


@dataclass(frozen=True)
class CardSizes:
    """What a card runs for one structure (see :func:`card_sizes`).

    ``fraction`` and ``spread`` are the rest-length half-range (relative to the smallest
    actuated nominal rest length, and absolute); ``probe`` maps each fraction tried to its
    probe pool's usable share; ``bounds`` is the actuator range.
    """

    size: str
    actuated: int
    fraction: float
    spread: float
    probe: dict[float, float]
    bounds: tuple[float, float]
    pool: int
    openings: int
    epochs: int
    repeats: int
    patience: int
    course: int
    steps: int
    frames: int


def _check_structure(structure: Structure) -> Structure:
    from tensegrity_rs._checks import structure_arg

    structure = structure_arg(structure)
    if len(structure.actuated_indices) == 0:
        raise _core.TensegrityInputError(
            "actuated: the structure has no actuated members; a card needs at least one"
        )
    return structure


def probe_spread(
    structure: Structure, count: int = 512, *, seed: int = 0, target: float = USABLE_TARGET
) -> tuple[float, float, dict[float, float]]:
    """The spread rule: the largest fraction 40%, 20%, 10%, ... of the smallest actuated
    nominal rest length at which at least ``target`` of a ``count``-sample probe pool is
    converged and stable. Returns the fraction, the spread and every fraction's share; no
    fraction down to 40% / 2**6 reaching the target is an error naming ``structure``.

    Example:
        >>> import tensegrity_rs as tr
        >>> fraction, spread, shares = probe_spread(tr.prism(4), 256)
        >>> fraction, sorted(shares)
        (0.1, [0.1, 0.2, 0.4])
    """
    from tensegrity_rs.datasets import generate_pool
    from tensegrity_rs.morphing import SPREAD_FRACTION, default_spread

    structure = _check_structure(structure)
    count = integer(count, "count", 1)
    seed = integer(seed, "seed", 0, SEED_MAX - _PROBE_SEED_OFFSET)
    shares: dict[float, float] = {}
    fraction = SPREAD_FRACTION
    for _ in range(PROBE_HALVINGS + 1):
        spread = default_spread(structure, fraction)
        pool = generate_pool(
            structure, count, spread=spread, seed=seed + _PROBE_SEED_OFFSET, progress=False
        )
        shares[fraction] = pool.counts["usable"] / count
        if shares[fraction] >= target:
            return fraction, spread, shares
        fraction /= 2
    raise _core.TensegrityInputError(
        f"structure: fewer than {target:.0%} of the equilibria are converged and stable even "
        f"with the actuated rest lengths within {100 * fraction * 2:.2g}% of nominal "
        f"(usable shares {shares})"
    )


def card_sizes(structure: Structure, size: Size = "default", *, seed: int = 0) -> CardSizes:
    """The sizes of a card for ``structure`` (the rules of the module docstring).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = card_sizes(tr.six_bar())
        >>> s.fraction, s.spread, s.bounds, s.pool, s.openings
        (0.4, 0.1, (0.15, 0.35), 9600, 19200)
    """
    from tensegrity_rs.morphing import actuator_bounds

    if size not in SIZES:
        raise _core.TensegrityInputError(f"size: must be one of {sorted(SIZES)}, got {size!r}")
    structure = _check_structure(structure)
    rule = SIZES[size]
    k = len(structure.actuated_indices)
    fraction, spread, shares = probe_spread(structure, rule["probe"], seed=seed)
    pool = int(np.clip(rule["pool_per_actuated"] * k, rule["pool_min"], rule["pool_max"]))
    epochs = max(1, min(rule["epochs_max"], rule["opening_epochs"] // (OPENINGS_PER_SAMPLE * pool)))
    return CardSizes(
        size=size,
        actuated=k,
        fraction=fraction,
        spread=spread,
        probe=shares,
        bounds=actuator_bounds(structure, spread),
        pool=pool,
        openings=OPENINGS_PER_SAMPLE * pool,
        epochs=epochs,
        repeats=rule["repeats"],
        patience=max(3, epochs // 4),
        course=rule["course"],
        steps=rule["steps"],
        frames=rule["frames"],
    )


def label_clearance(pool: Pool, count: int = 512, *, seed: int = 0) -> tuple[float, float]:
    """The label clearance of the card: our protocol's 3%, or a quarter of the robot's
    median reach where that is less. The reach along a direction is ``1 - w_narrowest /
    w_nominal``, how much narrower than nominal the pool gets along it (median over
    ``count`` random directions); a clearance beyond it would leave most openings without
    a label. Returns the clearance and the median reach.

    Example:
        >>> import tensegrity_rs as tr
        >>> clearance, reach = label_clearance(tr.generate_pool(tr.six_bar(), 200, spread=0.1,
        ...                                                      progress=False))
        >>> clearance, reach > 0.2
        (0.03, True)
    """
    from tensegrity_rs.openings import narrowest_along, unit_directions, width

    rng = np.random.default_rng(integer(seed, "seed", 0, SEED_MAX))
    a = unit_directions(rng.standard_normal((integer(count, "count", 1), 3)))
    narrow = narrowest_along(pool.positions, a, pool.usable)
    reach = float(np.median(1 - narrow / width(pool.structure.nominal_positions, a)))
    return min(CLEARANCE, reach / 4), reach


def _stats(values: np.ndarray) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}


def _fmt(stats: dict[str, float], digits: int = 4) -> str:
    return f"min {stats['min']:.{digits}f}, median {stats['median']:.{digits}f}, max " + (
        f"{stats['max']:.{digits}f}"
    )


def nominal_summary(structure: Structure) -> dict[str, Any]:
    """The nominal equilibrium's numbers: solved again from itself (converged, stable,
    residual), its stability margin (the smallest Hessian eigenvalue beyond the six
    rigid-body modes), member lengths by kind and the widths from the exact minimum to the
    largest node distance. ``tensegrity structure`` prints them; the card writes them.

    Example:
        >>> import tensegrity_rs as tr
        >>> n = nominal_summary(tr.six_bar())
        >>> n["stable"], round(n["min_width"], 4), round(n["rod_lengths"]["median"], 4)
        (True, 0.4226, 0.488)
    """
    from tensegrity_rs.course import nominal_diameter
    from tensegrity_rs.equilibrium import solve_equilibrium, stiffness_matrix
    from tensegrity_rs.openings import min_width_opening

    x, rest = structure.nominal_positions, structure.rest_lengths
    eq = solve_equilibrium(structure, rest)
    eigenvalues = np.linalg.eigvalsh(stiffness_matrix(structure, x, rest))
    # Six zero modes (rigid translations and rotations); the next one is the margin.
    rigid, margin = eigenvalues[:6], float(eigenvalues[6])
    lengths = np.linalg.norm(x[structure.members[:, 0]] - x[structure.members[:, 1]], axis=1)
    direction, w_min = min_width_opening(x)
    numbers = {
        "converged": bool(eq.converged),
        "stable": bool(eq.stable),
        "residual": float(eq.residual),
        "stability_margin": margin,
        "largest_eigenvalue": float(eigenvalues[-1]),
        "rigid_modes_max": float(np.abs(rigid).max()),
        "cable_lengths": _stats(lengths[~structure.is_rod]),
        "rod_lengths": _stats(lengths[structure.is_rod]),
        "min_width": float(w_min),
        "min_width_direction": direction.tolist(),
        "max_width": nominal_diameter(structure),
        # The rules every certified configuration obeys (docs/physics.md, docs/cables.md).
        "cable_law": structure.cable_law,
        "rod_radius": structure.rod_radius,
        "actuator_limits": list(structure.actuator_limits),
    }
    return numbers


def _nominal(structure: Structure, out: Path, name: str) -> tuple[list[str], dict[str, Any]]:
    """The nominal section: :func:`nominal_summary` and a figure."""
    from tensegrity_rs.plotting import plot_configuration

    numbers = nominal_summary(structure)
    margin, w_min, direction = (numbers[k] for k in ("stability_margin", "min_width",
                                                     "min_width_direction"))  # fmt: skip
    rods, cables = int(structure.is_rod.sum()), int((~structure.is_rod).sum())
    plot_configuration(structure, structure.nominal_positions, out / "nominal.png",
                       title=f"{name} at nominal rest lengths")  # fmt: skip
    lines = [
        "## Nominal equilibrium",
        "",
        f"- {structure.num_nodes} nodes, {rods} rods, {cables} cables, "
        f"{len(structure.actuated_indices)} actuated members",
        f"- solved again from the nominal shape: converged={numbers['converged']}, "
        f"stable={numbers['stable']}, residual {numbers['residual']:.1e}",
        f"- stability margin (smallest Hessian eigenvalue beyond the six rigid-body modes, "
        f"which are at most {numbers['rigid_modes_max']:.1e}): {margin:.4g}; largest "
        f"eigenvalue {numbers['largest_eigenvalue']:.4g}",
        f"- cable lengths {_fmt(numbers['cable_lengths'])}; rod lengths "
        f"{_fmt(numbers['rod_lengths'])}",
        f"- width over all directions: from {w_min:.4f} (exact minimum, normal "
        f"({direction[0]:+.3f}, {direction[1]:+.3f}, {direction[2]:+.3f})) to "
        f"{numbers['max_width']:.4f} (the largest node distance)",
        "",
        "![nominal configuration](nominal.png)",
        "",
    ]
    return lines, numbers


def _sizes_section(sizes: CardSizes, structure: Structure) -> list[str]:
    rest = structure.rest_lengths[structure.actuated_indices]
    probe = ", ".join(f"{f:.4g}: {s:.1%}" for f, s in sizes.probe.items())
    return [
        "## Sizes (derived from the structure)",
        "",
        f"- actuated nominal rest lengths {rest.min():.4g} to {rest.max():.4g}; spread "
        f"+/- {sizes.spread:.4g} = {sizes.fraction:.4g} x the smallest, the largest fraction of "
        f"40%, 20%, 10%, ... with at least {USABLE_TARGET:.0%} of a {SIZES[sizes.size]['probe']}"
        f"-sample probe pool converged and stable (usable share per fraction: {probe})",
        f"- actuator range of morphing and the course: [{sizes.bounds[0]:.4g}, "
        f"{sizes.bounds[1]:.4g}] (smallest actuated nominal - spread to largest + spread)",
        f"- pool {sizes.pool} ({SIZES[sizes.size]['pool_per_actuated']} per actuated member, "
        f"within [{SIZES[sizes.size]['pool_min']}, {SIZES[sizes.size]['pool_max']}]), "
        f"{sizes.openings} openings ({OPENINGS_PER_SAMPLE} per sample); training "
        f"{sizes.epochs} epochs x {sizes.repeats} repeats (patience {sizes.patience}); course "
        f"{sizes.course} openings",
        "",
    ]


def robot_card(
    structure: Structure,
    out: str | Path,
    *,
    name: str | None = None,
    size: Size = "default",
    seed: int = 0,
    progress: bool = True,
) -> Path:
    """Runs the card of ``structure`` into the folder ``out`` (made if missing) and returns
    the path of ``out/card.md``; ``out/card.json`` holds the headline numbers, beside the
    figures, ``pool.parquet``, ``openings.parquet``, ``training/`` (every run), the
    predictor checkpoint ``predictor/`` and ``morph.npz`` (the held-out openings, the
    certified rest lengths and their certificates: ``paths`` rows ``path_starts[i]`` to
    ``path_starts[i + 1]`` are opening i's). ``size="tiny"`` runs in seconds (tests),
    ``"default"`` in minutes on 2 cores. Bad input (no actuated member, a structure whose
    equilibria are unstable even for small rest-length changes, an unknown size) raises
    :class:`TensegrityInputError` before anything is written.

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> card = robot_card(tr.prism(3), tempfile.mkdtemp(), size="tiny", progress=False)
        >>> card.name, (card.parent / "card.json").exists()
        ('card.md', True)
    """
    from tqdm.auto import tqdm

    clock = time.perf_counter()
    seed = integer(seed, "seed", 0, SEED_MAX - _PROBE_SEED_OFFSET)
    structure = _check_structure(structure)
    sizes = card_sizes(structure, size, seed=seed)  # every input check before any file
    out = Path(out)
    name = out.name if name is None else str(name)
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=7, desc=f"card {name}", disable=not progress) as bar:

        def step(section: str) -> None:
            bar.set_postfix_str(section)
            bar.update(1)

        lines, nominal = _nominal(structure, out, name)
        numbers = {"name": name, "structure": _describe(structure), "seed": seed,
                   "sizes": {**asdict(sizes), "probe": {str(k): v for k, v in sizes.probe.items()}},
                   "nominal": nominal}  # fmt: skip
        head = [f"# Robot card: {name}", "", *_sizes_section(sizes, structure)]
        run = _Run(structure, sizes, out, name, seed, progress, [*head, *lines], numbers)
        step("nominal")
        pool = _pool_section(run)
        step("pool")
        _inverse_section(run, pool)
        step("inverse fitting")
        arrays, clearance = _openings_section(run, pool)
        step("direct fitting")
        res = _training_section(run, pool, arrays, clearance)
        predictor = res.predictor()
        predictor.save(out / "predictor")
        step("training")
        test = res.split.report  # held out
        _morph_section(run, pool, arrays["directions"][test], arrays["widths"][test], predictor)
        step("morphing")
        _course_section(run, pool, predictor)
        step("course")
    numbers["seconds"] = time.perf_counter() - clock
    numbers["figures"] = list(_FIGURES)
    run.lines += [f"Total time {numbers['seconds']:.0f} s (seed {seed}, size {size}).", ""]
    (out / "card.json").write_text(json.dumps(numbers, indent=1) + "\n")
    path = out / "card.md"
    path.write_text("\n".join(run.lines))
    return path


@dataclass
class _Run:
    """A card in the making: what its sections read, and the page lines and numbers they
    add (:meth:`add`)."""

    structure: Structure
    sizes: CardSizes
    out: Path
    name: str
    seed: int
    progress: bool
    lines: list[str]
    numbers: dict[str, Any]

    def add(self, key: str, numbers: dict[str, Any], lines: list[str]) -> dict[str, Any]:
        self.numbers[key] = numbers
        self.lines += lines
        return numbers


def _pool_section(run: _Run) -> Pool:
    """The pool of equilibria (written to ``pool.parquet``) and its shares."""
    from tensegrity_rs.datasets import generate_pool

    t0 = time.perf_counter()
    pool = generate_pool(run.structure, run.sizes.pool, spread=run.sizes.spread, seed=run.seed,
                         progress=run.progress)  # fmt: skip
    seconds = time.perf_counter() - t0
    pool.write(run.out / "pool.parquet", overwrite=True)
    c = pool.counts
    shares = {k: c[k] / c["samples"] for k in ("converged", "stable", "usable")}
    run.add("pool", {"samples": c["samples"], **shares, "seconds": seconds}, [
        "## Pool of equilibria",
        "",
        f"- {c['samples']} samples, actuated rest lengths uniform in nominal +/- "
        f"{run.sizes.spread:.4g}: converged {shares['converged']:.2%}, stable "
        f"{shares['stable']:.2%}, usable (both) {shares['usable']:.2%} "
        f"({seconds:.2f} s, {c['samples'] / seconds:,.0f} solves/s)",
        "",
    ])  # fmt: skip
    return pool


def _inverse_section(run: _Run, pool: Pool) -> None:
    """Inverse fitting by SVD and exact: widths relative to the nominal minimum width."""
    from tensegrity_rs.datasets import inverse_openings
    from tensegrity_rs.plotting import plot_histograms

    w_min = run.numbers["nominal"]["min_width"]
    inverse, widths = {}, {}
    for method in ("svd", "exact"):
        t0 = time.perf_counter()
        labelled = inverse_openings(pool, method, progress=run.progress)
        # by sample id: the methods compared per configuration
        widths[method] = labelled.widths[np.argsort(labelled.frame["sample_id"].to_numpy())]
        inverse[method] = {**_stats(widths[method] / w_min), "seconds": time.perf_counter() - t0}
    gap = widths["svd"] - widths["exact"]
    plot_histograms(
        {m: w / w_min for m, w in widths.items()},
        run.out / "inverse_widths.png",
        xlabel="tightest opening width / nominal minimum width",
        title=f"{run.name}: inverse fitting, each usable pool configuration",
        marks={"nominal minimum width": 1.0},
    )
    inverse["exact_narrower_share"] = float(np.mean(gap > 1e-12))
    inverse["svd_excess_median"] = float(np.median(gap) / w_min)
    run.add("inverse", inverse, [
        "## Inverse fitting (each usable configuration with its tightest opening)",
        "",
        f"Widths relative to the nominal exact minimum width {w_min:.4f}:",
        "",
        "| method | min | median | max | time (s) |",
        "|---|---|---|---|---|",
        *(
            f"| {m} | {inverse[m]['min']:.4f} | {inverse[m]['median']:.4f} "
            f"| {inverse[m]['max']:.4f} | {inverse[m]['seconds']:.2f} |"
            for m in ("svd", "exact")
        ),
        "",
        f"The exact opening is narrower than the SVD one for "
        f"{inverse['exact_narrower_share']:.1%} of the configurations (median excess "
        f"of SVD {inverse['svd_excess_median']:.2%} of the nominal minimum width).",
        "",
        "![inverse-fitting widths](inverse_widths.png)",
        "",
    ])  # fmt: skip


def _openings_section(run: _Run, pool: Pool) -> tuple[dict[str, np.ndarray], float]:
    """Direct-fitting openings (``openings.parquet``); returns the training arrays (with
    ``tightest_width``) and the label clearance."""
    from tensegrity_rs.datasets import label_openings, training_arrays
    from tensegrity_rs.openings import narrowest_along
    from tensegrity_rs.verification import difficulty

    clearance, reach = label_clearance(pool, seed=run.seed + 2)
    t0 = time.perf_counter()
    labels = label_openings(pool, run.sizes.openings, seed=run.seed + 1, clearance=clearance,
                            progress=run.progress)  # fmt: skip
    seconds = time.perf_counter() - t0
    labels.write(run.out / "openings.parquet", overwrite=True)
    arrays = training_arrays(labels, pool)
    arrays["tightest_width"] = narrowest_along(pool.positions, arrays["directions"], pool.usable)
    slack = difficulty(run.structure, labels.directions, labels.widths)["slack"]
    c = labels.counts
    o = run.add("openings", {
        "openings": c["openings"],
        "fitted": c["fitted"],
        "fitted_share": c["fitted"] / c["openings"],
        "labels": int(len(np.unique(arrays["sample_id"]))),
        "clearance": clearance,
        "reach_median": reach,
        "need_morphing": float(np.mean(slack < 1)),
        "slack": _stats(slack),
        "seconds": seconds,
    }, [])  # fmt: skip
    run.lines += [
        "## Direct-fitting openings (tight distribution)",
        "",
        f"- {o['openings']} openings, directions uniform on the sphere, widths between the "
        f"pool's narrowest width along the direction and the nominal width (slack h / "
        f"w_nominal {_fmt(o['slack'], 3)}; {o['need_morphing']:.1%} need morphing)",
        f"- the pool's median reach (1 - narrowest / nominal width along a direction) is "
        f"{reach:.2%}, so labels get clearance {clearance:.2%} (3%, or a quarter of the reach "
        "where that is less)",
        f"- labelled with the best configuration fitting (1 - {clearance:.4f}) h: {o['fitted']} "
        f"fitted ({o['fitted_share']:.2%}), {o['labels']} distinct label configurations "
        f"({seconds:.2f} s)",
        "",
    ]
    return arrays, clearance


def _training_section(
    run: _Run, pool: Pool, arrays: dict[str, np.ndarray], clearance: float
) -> LayoutResult:
    """Our default protocol, sized by the card; FK-verified rows beside the baselines."""
    import polars as pl

    from tensegrity_rs.evaluation import difficulty_table, result_tables, table1, write_results
    from tensegrity_rs.plotting import plot_learning_curves
    from tensegrity_rs.training import get_profile, train_layout

    sizes = run.sizes
    profile = get_profile("default", epochs=sizes.epochs, repeats=sizes.repeats,
                          patience=sizes.patience, seed=run.seed)  # fmt: skip
    provenance = {"distribution": "tight", "clearance": clearance, "spread": sizes.spread}
    res = train_layout(run.structure, arrays, LAYOUT, profile, progress=run.progress,
                       provenance=provenance)  # fmt: skip
    runs, history = result_tables(res, arrays, "card")
    write_results(runs, history, run.out / "training")
    plot_learning_curves(history, [res.layout], run.out / "learning_curves.png")
    nets = runs.filter(pl.col("method") == "network")
    baselines = runs.filter(pl.col("method") != "network")
    t = run.add("training", {
        "layout": LAYOUT,
        "accuracy": float(nets["accuracy"].mean()),
        "accuracy_best": float(nets["accuracy"].max()),
        "accuracy_morphing": float(nets["accuracy_morphing"].mean()),
        "baselines": dict(zip(baselines["method"], baselines["accuracy"].cast(float))),
        "report_openings": len(res.split.report),
        "epochs_run": float(nets["epochs_run"].mean()),
        "seconds": res.seconds,
    }, [])  # fmt: skip
    run.lines += [
        "## Predictor (FK-verified accuracy on the held-out test split)",
        "",
        f"Our default protocol (sign-invariant input, one class per label configuration, "
        f"{clearance:.2%} clearance labels, early stopping on FK-verified validation accuracy)"
        f" on [{LAYOUT.replace('-', ' ')}], {sizes.epochs} epochs at most, {sizes.repeats} "
        f"repeats, {res.seconds:.0f} s: accuracy {t['accuracy']:.2%} (best repeat "
        f"{t['accuracy_best']:.2%}) on {t['report_openings']} openings; always-nominal "
        f"{t['baselines']['nominal']:.2%}, nearest neighbour "
        f"{t['baselines']['nearest']:.2%}, the label itself {t['baselines']['label']:.2%}.",
        "",
        table1(runs),
        "",
        "Accuracy (%) by slack h / w_nominal (below 1 the opening needs morphing):",
        "",
        difficulty_table(runs, "slack", LAYOUT),
        "",
        "![learning curves](learning_curves.png)",
        "",
    ]
    return res


def _morph_section(
    run: _Run, pool: Pool, a: np.ndarray, h: np.ndarray, predictor: Predictor
) -> None:
    """Certified morphing of the held-out openings (``morph.npz``)."""
    bounds = run.sizes.bounds
    t0 = time.perf_counter()
    morph = predictor.morph(a, h, pool=pool, bounds=bounds)
    per_opening = (time.perf_counter() - t0) / len(h)
    steps = np.cumsum([0, *(len(p) for p in morph.path)])  # certificate i: rows steps[i]:[i+1]
    np.savez(run.out / "morph.npz", directions=a, widths=h, rest_lengths=morph.rest_lengths,
             fitted=morph.fitted, source=morph.source, bounds=np.array(bounds),
             paths=np.concatenate(morph.path), path_starts=steps)  # fmt: skip
    names, counts = np.unique(morph.source, return_counts=True)
    clear = morph.clearance[morph.fitted]
    m = run.add("morph", {
        "openings": len(h),
        "network_alone": float(np.mean(morph.source == "proposal")),
        "certified": float(morph.fitted.mean()),
        "sources": dict(zip(names.tolist(), counts.tolist())),
        "ms_per_opening": 1e3 * per_opening,
        "clearance_min": float(clear.min()) if clear.size else None,
    }, [])  # fmt: skip
    run.lines += [
        "## Certified morphing (held-out openings that the pool can fit)",
        "",
        f"- {m['openings']} openings, actuator range [{bounds[0]:.4g}, {bounds[1]:.4g}], pool "
        f"as the fallback: network alone {m['network_alone']:.2%}, certified "
        f"{m['certified']:.2%}; sources: "
        + ", ".join(f"{k}: {v}" for k, v in m["sources"].items()),
        f"- {m['ms_per_opening']:.3f} ms per opening (batched, including the network)",
        "",
    ]


def _course_section(run: _Run, pool: Pool, predictor: Predictor) -> None:
    """A short random course between what the pool reaches and nominal (``course.png``)."""
    from tensegrity_rs.course import random_course, run_course
    from tensegrity_rs.morphing import pool_proposer, predictor_proposer
    from tensegrity_rs.openings import narrowest_along
    from tensegrity_rs.plotting import plot_course

    def narrowest(a: np.ndarray) -> np.ndarray:
        return narrowest_along(pool.positions, a, pool.usable)

    sizes = run.sizes
    course = random_course(run.structure, sizes.course, run.seed, COURSE_FRACTION,
                           narrowest=narrowest)  # fmt: skip
    result = run_course(run.structure, course, predictor_proposer(predictor),
                        fallbacks=pool_proposer(pool), steps=sizes.steps, bounds=sizes.bounds,
                        frames_per_segment=sizes.frames)  # fmt: skip
    plot_course(result, run.out / "course.png")
    run.add("course", {
        "name": course.name,
        "openings": len(course.openings),
        "passed": result.passed,
        "fitted": sum(r.fitted for r in result.openings),
    }, [
        f"## Obstacle course {course.name}: passed={result.passed}",
        "",
        f"Random normals about the path; each gap {COURSE_FRACTION[0]:.0%} to "
        f"{COURSE_FRACTION[1]:.0%} of the way from the narrowest width the pool reaches along "
        "its normal to the nominal width; openings spaced and plates sized in multiples of "
        "the robot's nominal diameter.",
        "",
        result.table(),
        "",
        "![course](course.png)",
        "",
    ])  # fmt: skip


def _describe(structure: Structure) -> dict[str, Any]:
    rods = int(structure.is_rod.sum())
    return {
        "nodes": structure.num_nodes,
        "members": structure.num_members,
        "rods": rods,
        "cables": structure.num_members - rods,
        "actuated": len(structure.actuated_indices),
        "digest": structure.digest,
    }


# The comparison page ----------------------------------------------------------------------
_ROWS: dict[str, str] = {
    # label: template filled from card.json (str.format_map)
    "nodes / rods / cables / actuated":
        "{structure[nodes]} / {structure[rods]} / {structure[cables]} / {structure[actuated]}",
    "nominal: converged, stable": "{nominal[converged]}, {nominal[stable]}",
    "stability margin (smallest nonzero Hessian eigenvalue)": "{nominal[stability_margin]:.4g}",
    "cable lengths (median)": "{nominal[cable_lengths][median]:.4f}",
    "rod lengths (median)": "{nominal[rod_lengths][median]:.4f}",
    "nominal width: exact min to max": "{nominal[min_width]:.4f} to {nominal[max_width]:.4f}",
    "spread (fraction of smallest actuated rest length)":
        "+/- {sizes[spread]:.4g} ({sizes[fraction]:.0%})",
    "actuator range": "[{sizes[bounds][0]:.4g}, {sizes[bounds][1]:.4g}]",
    "pool: samples, usable share": "{pool[samples]}, {pool[usable]:.2%}",
    "inverse widths / nominal min (median): svd, exact":
        "{inverse[svd][median]:.3f}, {inverse[exact][median]:.3f}",
    "openings: fitted share, label configurations":
        "{openings[fitted_share]:.2%}, {openings[labels]}",
    "median reach (1 - narrowest / nominal width), label clearance":
        "{openings[reach_median]:.1%}, {openings[clearance]:.2%}",
    "predictor accuracy (FK-verified, mean of repeats)": "{training[accuracy]:.2%}",
    "baselines: nominal / nearest / label": "{training[baselines][nominal]:.1%} / "
        "{training[baselines][nearest]:.1%} / {training[baselines][label]:.1%}",
    "certified morphing: network alone, certified":
        "{morph[network_alone]:.2%}, {morph[certified]:.2%}",
    "morphing time (ms per opening)": "{morph[ms_per_opening]:.3f}",
    "course: passed (openings fitted)":
        "{course[passed]} ({course[fitted]} of {course[openings]})",
    "card time (s)": "{seconds:.0f}",
}  # fmt: skip
_COMPARED_FIGURES = ("nominal.png", "course.png")


def compare(cards: Sequence[str | Path], out: str | Path) -> Path:
    """A markdown page comparing cards side by side (one column per card folder, as written
    by :func:`robot_card`): the headline numbers of every ``card.json`` and the nominal and
    course figures, copied into ``figures/robots/`` beside ``out``. Returns ``out``.

    Example:
        >>> import tempfile, pathlib, tensegrity_rs as tr
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = robot_card(tr.prism(3), d / "prism-3", size="tiny", progress=False)
        >>> page = compare([d / "prism-3"], d / "docs" / "robots.md")
        >>> page.read_text().splitlines()[2].startswith("| | prism-3 |")
        True
    """
    folders = [Path(c) for c in cards]
    if not folders:
        raise _core.TensegrityInputError("cards: give at least one card folder")
    loaded = []
    for folder in folders:
        file = folder / "card.json"
        try:
            loaded.append(json.loads(file.read_text()))
        except (OSError, ValueError) as e:
            raise _core.TensegrityInputError(f"cards: {file} is not a readable card ({e})") from e
    out = Path(out)
    figures = out.parent / "figures" / "robots"
    figures.mkdir(parents=True, exist_ok=True)
    names = [c["name"] for c in loaded]
    lines = [
        "# Robots side by side",
        "",
        "| | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for label, template in _ROWS.items():
        cells = " | ".join(template.format_map(c) for c in loaded)
        lines.append(f"| {label} | {cells} |")
    lines += [""]
    for figure in _COMPARED_FIGURES:
        cells = []
        for folder, name in zip(folders, names):
            target = figures / f"{name}-{figure}"
            shutil.copyfile(folder / figure, target)
            cells.append(f"![{name}]({target.relative_to(out.parent).as_posix()})")
        lines += ["| " + " | ".join(names) + " |", "|" + "---|" * len(names),
                  "| " + " | ".join(cells) + " |", ""]  # fmt: skip
    sizes = {c["sizes"]["size"] for c in loaded}
    lines += [
        f"Cards of size {', '.join(sorted(sizes))}, each from `tensegrity card --structure SPEC "
        "--out runs/cards/NAME` (`make cards` runs them and this page); each card's own page "
        "is `runs/cards/NAME/card.md`. Sizes are derived from each structure: see "
        "[the robot card](../README.md#robot-card). Times are wall-clock on the machine that "
        "ran the cards; where other work shares its cores they vary several-fold.",
        "",
    ]
    out.write_text("\n".join(lines))
    return out


def add_card(subparsers: argparse._SubParsersAction) -> None:
    """``tensegrity card``: the robot card of one structure.

    Example:
        >>> p = argparse.ArgumentParser(); add_card(p.add_subparsers())
        >>> p.parse_args(["card", "--out", "runs/x", "--size", "tiny"]).size
        'tiny'
    """
    card = subparsers.add_parser(
        "card",
        help="one robot from its structure to a trained, certified predictor: card.md",
        description="Run the robot card of a structure: nominal equilibrium and stability, a "
        "pool, inverse- and direct-fitting openings, a trained predictor with FK-verified "
        "accuracy, certified morphing and a short course; writes OUT/card.md, OUT/card.json "
        "and the figures. Sizes are derived from the structure.",
    )
    card.add_argument(
        "--structure",
        default="six-bar",
        help="the robot, as for the other commands: a preset (six-bar, prism:P) or a "
        "structure file (default: six-bar)",
    )
    card.add_argument("--out", type=Path, required=True, help="output folder (runs/NAME)")
    card.add_argument("--size", choices=sorted(SIZES), default="default",
                      help="default (minutes on 2 cores) or tiny (seconds)")  # fmt: skip
    card.add_argument("--seed", type=int, default=0, help="seed of every job (default: 0)")
    card.add_argument("--quiet", action="store_true", help="no progress bars")
    card.set_defaults(run=_run_card)


def _run_card(args: argparse.Namespace) -> int:
    from tensegrity_rs.cli import _check_out, _structure

    _check_out(args, folder=True)
    structure = _structure(args.structure)
    path = robot_card(structure, args.out, size=args.size, seed=args.seed,
                      progress=not args.quiet)  # fmt: skip
    print(f"wrote {path}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tensegrity_rs.card compare CARD_DIR... --out docs/robots.md``."""
    parser = argparse.ArgumentParser(prog="python -m tensegrity_rs.card")
    commands = parser.add_subparsers(dest="command", required=True)
    cmp = commands.add_parser("compare", help="the side-by-side page of several cards")
    cmp.add_argument("cards", nargs="+", type=Path, help="card folders")
    cmp.add_argument("--out", type=Path, default=Path("docs/robots.md"))
    args = parser.parse_args(argv)
    try:
        print(f"wrote {compare(args.cards, args.out)}", file=sys.stderr)
    except (_core.TensegrityInputError, OSError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
