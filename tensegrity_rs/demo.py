"""The main job end to end on a small but real default (``make demo``).

Dataset (pool of equilibria, labelled openings, Parquet), training (the paper's protocol as
a baseline row and ours), FK-verified evaluation, certified morphing, rotation-aware
fitting, three obstacle courses (one with windows), their MuJoCo replays (the mujoco
extra), random windows, figures, and
``runs/<name>/report.md`` with every number.
Run as ``python -m tensegrity_rs.demo [--name NAME] [--pool N] [--openings K] [--epochs E]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import tensegrity_rs as tr
from tensegrity_rs.course import preset_course, random_course, run_course
from tensegrity_rs.morphing import actuator_bounds, pool_proposer, predictor_proposer


def _fk_section(robot: tr.Structure, samples: int, seed: int) -> list[str]:
    nominal = tr.solve_equilibrium(robot, robot.rest_lengths)
    rest = robot.full_rest_lengths(np.random.default_rng(seed).uniform(0.2, 0.3, (samples, 24)))
    start = time.perf_counter()
    batch = tr.solve_equilibrium(robot, rest)
    seconds = time.perf_counter() - start
    x = nominal.positions
    lengths = np.linalg.norm(x[robot.members[:, 0]] - x[robot.members[:, 1]], axis=1)
    return [
        "## Forward kinematics",
        "",
        f"- nominal equilibrium: converged={bool(nominal.converged)}, stable="
        f"{bool(nominal.stable)}, residual {float(nominal.residual):.1e}; cables "
        f"{lengths[:24].mean():.4f}, rods {lengths[24:].mean():.4f}; exact minimum width "
        f"{tr.min_width_opening(x)[1]:.4f}",
        f"- {samples} random equilibria (cables uniform in 0.25 +/- 0.05): "
        f"{batch.converged.mean():.2%} converged, {batch.stable.mean():.2%} stable, "
        f"{batch.iterations.mean():.2f} Newton iterations on average, "
        f"{samples / seconds:,.0f} solves/s on all cores",
        "",
        "![nominal](nominal.png)",
        "",
    ]


def _mujoco_section(robot: tr.Structure, courses: list, run: Path, seed: int) -> list[str]:
    """Settling against our equilibria and the courses replayed in MuJoCo: the fastest
    actuation speed that passes, critically damped and lightly damped (the mujoco extra)."""
    from tensegrity_rs import mujoco

    try:
        mujoco._mujoco()
    except ImportError as e:
        return ["## MuJoCo replay", "", f"- skipped: {e}", ""]
    t0 = time.perf_counter()
    rest = robot.full_rest_lengths(np.random.default_rng(seed).uniform(0.2, 0.3, (100, 24)))
    ours = tr.solve_equilibrium(robot, rest).positions
    theirs = mujoco.settle(robot, rest)
    error = np.abs(mujoco.pairwise_distances(theirs) - mujoco.pairwise_distances(ours)).max()
    scales = mujoco.time_scales(robot)
    lines = [
        "## MuJoCo replay (the quasi-static plan at finite actuation speed)",
        "",
        f"- model: node mass {mujoco.NODE_MASS}, slowest mode {scales.omega_min:.1f} rad/s "
        f"(time constant {scales.tau * 1e3:.1f} ms), time step {scales.timestep * 1e3:.2f} ms; "
        f"100 random rest-length vectors settled from nominal: largest pairwise-distance "
        f"error against our equilibria {error:.1e}",
        "- replays: rest lengths along the planned transitions at the speed (rest length per "
        "second), the morph ending as the robot reaches the next plates, travel one nominal "
        "diameter per second, tension-only cables (a real cable cannot push); an opening "
        "passes when the robot ends within 1e-3 diameters of the certified configuration "
        "and no node touches a plate; speed ladder 0.01 x 4^k up to 41, then two bisections",
        "",
    ]
    search = dict(slowest=0.01, factor=4.0, fastest=41.0, refine=2)
    for k, result in enumerate(courses):
        for zeta in (1.0, 0.1):
            frames = run if k == 0 and zeta == 1.0 else None
            more, _ = mujoco.course_report(result, None, frames, damping_ratio=zeta, **search)
            lines += [f"### {result.course.name}, damping ratio {zeta:g}", "", *more]
    lines += [f"MuJoCo section: {time.perf_counter() - t0:.0f} s.", ""]
    return lines


def main(argv: list[str] | None = None) -> Path:
    """Runs the demo and returns the report's path.

    Example:
        >>> import tempfile
        >>> report = main(["--out", tempfile.mkdtemp(), "--pool", "300", "--openings", "600",
        ...                "--epochs", "2", "--windows", "4", "--no-animation", "--no-mujoco",
        ...                "--quiet"])
        >>> report.name
        'report.md'
    """
    parser = argparse.ArgumentParser(prog="python -m tensegrity_rs.demo", description=__doc__)
    parser.add_argument("--name", default="demo", help="run name: output goes to OUT/NAME")
    parser.add_argument("--out", default="runs", help="output folder (default: runs)")
    parser.add_argument("--pool", type=int, default=10_000, help="pool size (default 10000)")
    parser.add_argument("--openings", type=int, default=20_000, help="labelled openings")
    parser.add_argument("--spread", type=float, default=0.1, help="cables 0.25 +/- spread")
    parser.add_argument("--epochs", type=int, default=100, help="epochs per training run")
    parser.add_argument("--repeats", type=int, default=3, help="repeats per protocol")
    parser.add_argument("--layout", default="80-80-60-50", help="hidden layout (Table 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--windows", type=int, default=30, help="random windows per size")
    parser.add_argument("--no-animation", action="store_true", help="skip the GIF")
    parser.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo replays")
    parser.add_argument("--quiet", action="store_true", help="no progress bars or echo")
    args = parser.parse_args(argv)
    run = Path(args.out) / args.name
    run.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    clock = time.perf_counter()

    from tensegrity_rs.evaluation import difficulty_table, result_tables, table1, write_results
    from tensegrity_rs.plotting import (
        animate_course,
        plot_accuracy_per_layout,
        plot_configuration,
        plot_course,
        plot_learning_curves,
        plot_opening,
    )
    from tensegrity_rs.training import get_profile, train_layout

    robot = tr.six_bar()
    lines = [f"# tensegrity_rs demo: {args.name}", ""]
    lines += _fk_section(robot, 20_000, args.seed)
    plot_configuration(robot, robot.nominal_positions, run / "nominal.png",
                       title="six-bar robot at nominal rest lengths")  # fmt: skip

    # Dataset -----------------------------------------------------------------------------
    t0 = time.perf_counter()
    pool = tr.generate_pool(robot, args.pool, spread=args.spread, seed=args.seed,
                            progress=progress)  # fmt: skip
    pool.write(run / "pool.parquet", overwrite=True)
    t_pool = time.perf_counter() - t0
    datasets = {}
    for clearance in (0.0, 0.03):
        t0 = time.perf_counter()
        labels = tr.label_openings(pool, args.openings, seed=args.seed + 1, clearance=clearance,
                                   progress=progress)  # fmt: skip
        labels.write(run / f"openings-c{clearance:.2f}.parquet", overwrite=True)
        datasets[clearance] = (labels, tr.training_arrays(labels, pool), time.perf_counter() - t0)
    counts = pool.counts
    lines += [
        "## Dataset",
        "",
        f"- pool: {len(pool)} configurations, cables 0.25 +/- {args.spread}; {counts} "
        f"({t_pool:.1f} s)",
    ]
    for clearance, (labels, arrays, seconds) in datasets.items():
        lines.append(
            f"- {len(labels)} direct-fitting openings labelled with clearance {clearance:.0%}: "
            f"{len(arrays['widths'])} fitted, {len(np.unique(arrays['sample_id']))} distinct "
            f"label configurations ({seconds:.1f} s)"
        )
    lines.append("")

    # Training: the paper's protocol as the baseline row, then ours --------------------------
    common = dict(epochs=args.epochs, repeats=args.repeats, test_fraction=0.1)
    protocols = {
        "paper": (0.0, get_profile("paper", **common)),
        "ours": (0.03, get_profile("default", patience=max(5, args.epochs // 4), **common)),
    }
    results, runs, history = {}, [], []
    for label, (clearance, profile) in protocols.items():
        arrays = datasets[clearance][1]
        provenance = {"distribution": "tight", "clearance": clearance}
        res = train_layout(robot, arrays, args.layout, profile, progress=progress,
                           provenance=provenance)  # fmt: skip
        results[label] = (res, arrays)
        rows, curves = result_tables(res, arrays, label)
        runs.append(rows)
        history.append(curves)
    import polars as pl

    all_runs, all_history = pl.concat(runs), pl.concat(history)
    write_results(all_runs, all_history, run / "training")
    plot_learning_curves(all_history, [results["paper"][0].layout], run / "learning_curves.png")
    plot_accuracy_per_layout(all_runs, run / "accuracy.png")
    best, arrays = results["ours"]
    predictor = best.predictor()
    predictor.save(run / "predictor")
    lines += [
        "## Predictor (FK-verified accuracy on the held-out test split)",
        "",
        f"Layout [{args.layout.replace('-', ' ')}], {args.epochs} epochs, {args.repeats} repeats. "
        "`paper`: raw normal, regression on clearance-0 labels (the paper's protocol, fewer "
        "epochs and repeats); `ours`: sign-invariant encoding, classification over the label "
        "configurations, 3% clearance labels, early stopping on validation accuracy.",
        "",
        table1(all_runs),
        "",
        "Accuracy (%) by slack h / w_nominal (below 1 the opening needs morphing):",
        "",
        difficulty_table(all_runs, "slack", args.layout),
        "",
        "![learning curves](learning_curves.png) ![accuracy](accuracy.png)",
        "",
    ]

    # Certified morphing on held-out openings ------------------------------------------------
    test = best.split.report
    a, h = arrays["directions"][test], arrays["widths"][test]
    t0 = time.perf_counter()
    bounds = actuator_bounds(robot, args.spread)
    morph = predictor.morph(a, h, pool=pool, bounds=bounds)
    per_opening = (time.perf_counter() - t0) / len(h)
    names, numbers = np.unique(morph.source, return_counts=True)
    sources = ", ".join(f"{n}: {c}" for n, c in zip(names.tolist(), numbers.tolist()))
    network_alone = float(np.mean(morph.source == "proposal"))
    clear = morph.clearance[morph.fitted]
    lines += [
        "## Certified morphing (held-out openings that the pool can fit)",
        "",
        f"- {len(h)} openings: network alone {network_alone:.2%}, certified "
        f"{morph.fitted.mean():.3%} (target 99.9%); sources: {sources}",
        f"- {per_opening * 1e3:.3f} ms per opening (batched, all cores, including the network)",
        f"- clearance h - width of the certified configurations: min {clear.min():.4f}, "
        f"median {np.median(clear):.4f}",
        "",
    ]
    # What the robot's rules cost on the same openings and proposals -------------------------
    from tensegrity_rs.passability import rule_cost_lines, rule_costs

    proposals = robot.full_rest_lengths(predictor.predict(a, h)[0])
    costs = rule_costs(robot, a, h, proposals, pool_proposer(pool)(a, h))
    lines += [
        f"The robot's rules (rod radius {robot.rod_radius:g}, actuator limits "
        f"{robot.actuator_limits}, cables taut) on the same openings from the network's "
        "proposals with the pool fallback: certified share without them, with the limits, "
        "and with both; the last three columns count the rule-free certificates that break a "
        "rule on some step ([physics.md](../../docs/physics.md)):",
        "",
        *rule_cost_lines("held-out, network proposal", costs),
        "",
    ]

    # Rotation-aware fitting (eq. 7) on the same openings with widths below the frozen limit --
    rng = np.random.default_rng(args.seed + 7)
    dirs = rng.standard_normal((2000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    gaps = rng.uniform(0.30, 0.45, 2000)
    frozen = tr.best_fit(robot, pool.rest_lengths, pool.positions, dirs, gaps,
                         usable=pool.usable).fitted  # fmt: skip
    narrowest = tr.min_width_opening(pool.positions[pool.usable])[1].min()
    turning = gaps >= narrowest
    lines += [
        "## Rotation-aware fitting",
        "",
        f"- 2000 random openings, gaps uniform in [0.30, 0.45]: passable with the orientation "
        f"frozen {frozen.mean():.2%}, with rotations allowed {turning.mean():.2%} (the "
        f"narrowest pool configuration has exact minimum width {narrowest:.4f})",
        "",
    ]

    # Obstacle courses ------------------------------------------------------------------------
    proposer = predictor_proposer(predictor)
    lines += ["## Obstacle courses", ""]
    courses = [preset_course(robot, "slots"), random_course(robot, 6, args.seed),
               preset_course(robot, "windows")]  # fmt: skip
    # Every obstacle's figure for the windows course, the first for the others.
    shown = lambda c: range(len(c.openings)) if c.name == "windows" else [0]  # noqa: E731
    results = []
    for course in courses:
        result = run_course(robot, course, proposer, fallbacks=pool_proposer(pool), bounds=bounds)
        results.append(result)
        plot_course(result, run / f"course-{course.name}.png")
        for k in range(len(course.openings)):
            plot_opening(result, k, run / f"course-{course.name}-opening-{k}.png")
        gif = ""
        # The windows course adds figures, not a third GIF (that would add about 45 s).
        if not args.no_animation and course.name != "windows":
            animate_course(result, run / f"course-{course.name}.gif")
            gif = f" ![animation](course-{course.name}.gif)"
        lines += [
            f"### {course.name}: passed={result.passed}",
            "",
            result.table(),
            "",
            f"![course](course-{course.name}.png) "
            + " ".join(f"![obstacle {k}](course-{course.name}-opening-{k}.png)"
                       for k in shown(course))  # fmt: skip
            + gif,
            "",
        ]
    # Windows: certified share on random windows of decreasing size -------------------------
    from tensegrity_rs.windows import study_table, window_study

    t0 = time.perf_counter()
    rows = window_study(robot, (1.0, 0.9, 0.8, 0.7), args.windows, args.seed, bounds=bounds)
    lines += [
        "## Windows (random, translating, from the nominal rest lengths)",
        "",
        "Each window at a fraction of the size at which the nominal shape just passes it; "
        "certified against all its faces at once, beside the certificate of its most "
        f"restrictive slab alone ({time.perf_counter() - t0:.1f} s):",
        "",
        study_table(rows),
        "",
    ]
    if not args.no_mujoco:
        lines += _mujoco_section(robot, results, run, args.seed)
    lines += [f"Total time {time.perf_counter() - clock:.0f} s.", ""]
    report = run / "report.md"
    report.write_text("\n".join(lines))
    if not args.quiet:
        print("\n".join(lines))
        print(f"report: {report}")
    return report


if __name__ == "__main__":
    main()
