"""The robot card: tiny cards of the six-bar, prism(4) and the authors' three-prism, their
numbers checked against independent recomputation, and bad input refused before any file."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

import tensegrity_rs as tr
from conftest import THREE_PRISM_FILE, three_prism
from tensegrity_rs.card import SIZES, compare, robot_card
from tensegrity_rs.cli import main
from tensegrity_rs.morphing import replay_path

ROBOTS = {"six-bar": tr.six_bar, "prism-4": lambda: tr.prism(4), "three-prism": three_prism}


@pytest.fixture(scope="module")
def cards(tmp_path_factory) -> dict[str, tuple[tr.Structure, Path]]:
    """Tiny cards of the three robots, each built from a structure file: the six-bar's
    through the ``tensegrity`` command, the others through :func:`robot_card`."""
    root = tmp_path_factory.mktemp("cards")
    out = {}
    for name, make in ROBOTS.items():
        folder = root / name
        file = THREE_PRISM_FILE if name == "three-prism" else make().write(root / f"{name}.json")
        if name == "six-bar":
            argv = ["card", "--structure", str(file), "--out", str(folder), "--size", "tiny"]
            assert main([*argv, "--quiet"]) == 0
        else:
            robot_card(tr.Structure.from_file(file), folder, size="tiny", progress=False)
        out[name] = (make(), folder)
    return out


def read(folder: Path) -> dict:
    return json.loads((folder / "card.json").read_text())


@pytest.mark.parametrize("name", list(ROBOTS))
def test_card_numbers_match_a_recomputation(cards, name) -> None:
    structure, folder = cards[name]
    card = read(folder)
    x = structure.nominal_positions
    nominal = card["nominal"]
    assert nominal["converged"] and nominal["stable"]
    assert nominal["min_width"] == tr.min_width_opening(x)[1]
    far = np.linalg.norm(x[:, None] - x[None], axis=-1).max()
    assert nominal["max_width"] == pytest.approx(far, rel=1e-12)
    # The margin is the seventh Hessian eigenvalue: six rigid-body zeros below it.
    eigenvalues = np.linalg.eigvalsh(tr.stiffness_matrix(structure, x, structure.rest_lengths))
    assert nominal["stability_margin"] == pytest.approx(eigenvalues[6]) and eigenvalues[6] > 0
    # Sizes from the structure: spread relative to the actuated rest lengths, pool per member.
    sizes, actuated = card["sizes"], structure.rest_lengths[structure.actuated_indices]
    assert sizes["spread"] == pytest.approx(sizes["fraction"] * actuated.min())
    assert sizes["bounds"] == pytest.approx([actuated.min() - sizes["spread"],
                                             actuated.max() + sizes["spread"]])  # fmt: skip
    rule = SIZES["tiny"]
    k = len(actuated)
    assert sizes["pool"] == min(max(rule["pool_per_actuated"] * k, rule["pool_min"]),
                                rule["pool_max"])  # fmt: skip
    assert sizes["probe"][str(sizes["fraction"])] >= 0.95
    # Shares equal the files' own.
    pool = tr.Pool.read(folder / "pool.parquet", structure)
    assert card["pool"]["usable"] == pool.usable.mean() and card["pool"]["samples"] == len(pool)
    labels = tr.Openings.read(folder / "openings.parquet", pool=pool)
    assert card["openings"]["fitted_share"] == labels.frame["fitted"].mean()


@pytest.mark.parametrize("name", list(ROBOTS))
def test_certified_configurations_really_fit(cards, name) -> None:
    structure, folder = cards[name]
    card = read(folder)
    with np.load(folder / "morph.npz") as f:
        a, h, rest, fitted = f["directions"], f["widths"], f["rest_lengths"], f["fitted"]
        (lo, hi), paths, starts = f["bounds"], f["paths"], f["path_starts"]
    assert card["morph"]["certified"] == fitted.mean() and card["morph"]["openings"] == len(h)
    assert fitted.mean() > 0.9
    a, h, rest = a[fitted], h[fitted], rest[fitted]
    eq = tr.solve_equilibrium(structure, rest)
    assert eq.converged.all() and eq.stable.all()
    s = np.einsum("knd,kd->kn", eq.positions, a / np.linalg.norm(a, axis=1)[:, None])
    assert (s.max(axis=1) - s.min(axis=1) <= h * (1 + 1e-9)).all()
    actuated = rest[:, structure.actuated_indices]
    assert (actuated >= lo).all() and (actuated <= hi).all()
    # Every certificate replays from the nominal shape within the card's actuator range.
    for i, k in enumerate(np.flatnonzero(fitted)):
        path = paths[starts[k] : starts[k + 1]]
        np.testing.assert_array_equal(path[-1], rest[i])
        assert replay_path(structure, path, a[i], h[i], bounds=(lo, hi)).fits


@pytest.mark.parametrize("name", list(ROBOTS))
def test_card_page_and_figures(cards, name) -> None:
    _, folder = cards[name]
    card, page = read(folder), (folder / "card.md").read_text()
    for section in ("Nominal equilibrium", "Pool", "Inverse fitting", "Direct-fitting",
                    "Predictor", "Certified morphing", "Obstacle course"):  # fmt: skip
        assert f"## {section}" in page, section
    assert card["course"]["openings"] == 2 and f"passed={card['course']['passed']}" in page
    for figure in card["figures"]:
        assert f"]({figure})" in page
        image = matplotlib.image.imread(folder / figure)
        assert image.shape[0] > 100 and image.shape[1] > 100
        assert image[..., :3].std() > 0.02, f"{figure} is blank"


def test_the_comparison_page(cards, tmp_path) -> None:
    page = compare([folder for _, folder in cards.values()], tmp_path / "docs" / "robots.md")
    text = page.read_text()
    assert "| | six-bar | prism-4 | three-prism |" in text
    for name in ROBOTS:
        for figure in ("nominal.png", "course.png"):
            assert (tmp_path / "docs" / "figures" / "robots" / f"{name}-{figure}").is_file()
            assert f"(figures/robots/{name}-{figure})" in text
    usable = [f"{read(folder)['pool']['usable']:.2%}" for _, folder in cards.values()]
    assert any(row.startswith("| pool: samples, usable share") and all(u in row for u in usable)
               for row in text.splitlines())  # fmt: skip


def test_bad_input_writes_nothing(capsys, tmp_path) -> None:
    out = tmp_path / "card"
    capsys.readouterr()
    argv = ["card", "--structure", "no-such-robot", "--out", str(out), "--size", "tiny"]
    assert main([*argv, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tensegrity: error: ") and err.count("\n") == 1, err
    assert "no-such-robot" in err
    with pytest.raises(tr.TensegrityInputError, match="actuated"):
        robot_card(tr.six_bar().with_actuated(np.zeros(30, bool)), out, progress=False)
    with pytest.raises(tr.TensegrityInputError, match="size"):
        robot_card(tr.prism(3), out, size="huge", progress=False)  # type: ignore[arg-type]
    assert not out.exists()
