"""Result objects print as short summaries (counts, shares, ranges), never as arrays, and
show a table in notebooks."""

from __future__ import annotations

import numpy as np
import pytest

import tensegrity_rs as tr
from tensegrity_rs.course import preset_course, run_course
from tensegrity_rs.morphing import certify


def short(obj: object, limit: int = 500) -> str:
    text = repr(obj)
    assert len(text) < limit and "array(" not in text and "\n" not in text, text
    return text


def has_table(obj: object) -> str:
    html = obj._repr_html_()
    assert "<table>" in html and "</table>" in html
    return html


@pytest.fixture(scope="module")
def rest(robot) -> np.ndarray:
    rng = np.random.default_rng(3)
    return robot.full_rest_lengths(rng.uniform(0.18, 0.32, (1000, 24)))


@pytest.fixture(scope="module")
def batch(robot, rest) -> tr.Equilibrium:
    """1000 equilibria, a share of them stopped early so that the counts differ."""
    return tr.solve_equilibrium(robot, rest, max_iter=7)


def test_a_batch_of_equilibria_prints_counts_not_arrays(batch) -> None:
    text = short(batch)
    converged, stable = int(batch.converged.sum()), int(batch.stable.sum())
    assert 0 < converged < 1000  # the counts below are not all the same number
    assert "samples=1000" in text and "nodes=12" in text
    assert f"converged={converged}/1000" in text and f"stable={stable}/1000" in text
    lo, hi = batch.iterations.min(), batch.iterations.max()
    assert f"iterations=[{lo}, {hi}]" in text
    assert f"max_iterations {int((batch.status == 'max_iterations').sum())}" in text
    assert f"converged={converged}/1000" in has_table(batch).replace("</th><td>", "=")


def test_one_equilibrium_prints_its_scalars(robot) -> None:
    eq = tr.solve_equilibrium(robot, robot.rest_lengths)
    text = short(eq, 200)
    assert text.startswith("Equilibrium(nodes=12, converged=True, stable=True")
    assert f"energy={float(eq.energy):.4g}" in text


def test_fits_print_shares_and_ranges(robot, rest, batch) -> None:
    ok = batch.ok
    a = np.tile([0.0, 0.0, 1.0], (50, 1))
    h = np.linspace(0.3, 0.6, 50)
    fit = tr.best_fit(robot, rest, batch.positions, a, h, usable=ok)
    text = short(fit)
    fitted = int(fit.fitted.sum())
    assert 0 < fitted < 50 and f"fitted={fitted}/50" in text
    assert f"configurations={len(set(fit.index[fit.fitted].tolist()))}" in text
    has_table(fit)

    rot = tr.fit_with_rotation(batch.positions[:100], [0, 0, 1], 0.43)
    text = short(rot)
    assert "configurations=100" in text and f"fits={int(rot.fits.sum())}/100" in text

    box = np.vstack([np.eye(3), -np.eye(3)])
    assert short(tr.fit_polytope([[1.5, 0, 0], [0, 0, 0]], box, np.ones(6))).startswith(
        "PolytopeFit(fits=True, translation=(-0.5, +0, +0)"
    )
    assert short(tr.fit_polytope([[-1.5, 0, 0], [1.5, 0, 0]], box, np.ones(6))) == (
        "PolytopeFit(fits=False)"
    )


def test_inverse_kinematics_prints_its_outcome(robot) -> None:
    c = robot.output_matrix([0], axes=[2])
    result = tr.inverse_kinematics(robot, [robot.nominal_positions[0, 2] - 0.02], c)
    text = short(result, 200)
    assert f"converged={bool(result.converged)}" in text and "outputs=1" in text
    assert f"iterations={result.iterations}" in text


def test_morph_results_print_sources_and_a_table_per_opening(robot) -> None:
    a = np.tile([0.0, 0.0, 1.0], (3, 1))
    h = np.array([0.6, 0.41, 0.05])  # fits as proposed, then two that need repair
    result = certify(robot, np.tile(robot.rest_lengths, (3, 1)), a, h)
    text = short(result)
    assert "openings=3" in text and f"fitted={int(result.fitted.sum())}/3" in text
    for source in set(result.source.tolist()):
        assert f"{source} {int((result.source == source).sum())}" in text
    html = has_table(result)
    assert html.count("<tr>") == 7 + 1 + 3  # summary rows, header, one per opening


def test_course_results_print_one_line_and_a_table_per_opening(robot) -> None:
    result = run_course(robot, preset_course(robot), steps=3, frames_per_segment=3)
    text = short(result)
    k = len(result.openings)
    fitted = sum(r.fitted for r in result.openings)
    assert f"openings={k}" in text and f"fitted={fitted}/{k}" in text
    assert f"frames={len(result.frames)}" in text and f"passed={result.passed}" in text
    html = has_table(result)
    assert html.count("<tr>") == 8 + 1 + k
    opening = result.openings[0]
    assert f"clearance={opening.clearance:+.4f}" in short(opening)
    assert f"steps={opening.transition.steps}" in short(opening.transition)


def test_datasets_print_counts_and_a_table(robot) -> None:
    pool = tr.generate_pool(robot, 40, progress=False)
    text = short(pool)
    assert f"samples=40, usable={int(pool.usable.sum())}/40" in text
    has_table(pool)
    labels = tr.label_openings(pool, 30, progress=False)
    assert f"fitted={int(labels.frame['fitted'].sum())}/30" in short(labels)
    has_table(labels)


def test_a_training_result_prints_its_study_numbers(robot) -> None:
    pytest.importorskip("torch")
    from tensegrity_rs.training import get_profile, train_layout

    rng = np.random.default_rng(0)
    u = 0.25 + rng.uniform(-0.05, 0.05, (60, 24))
    eq = tr.solve_equilibrium(robot, robot.full_rest_lengths(u))
    arrays = {"directions": rng.normal(size=(60, 3)), "widths": np.full(60, 0.6),
              "rest_lengths": u, "positions": eq.positions}  # fmt: skip
    result = train_layout(robot, arrays, "10", get_profile("quick", epochs=2))
    text = short(result)
    split = result.split
    assert "layout=10" in text and "repeats=2" in text and "epochs=2" in text
    assert f"train/val/test={len(split.train)}/{len(split.validation)}/{len(split.test)}" in text
    has_table(result)
