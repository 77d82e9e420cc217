"""Interactive views: self-contained pages whose embedded figure holds every member, opened
in a real headless browser (Debian's Chromium) that renders them, not blank, with the
robot's rods drawn and counted in the rendered page."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tensegrity_rs import view
from tensegrity_rs.course import preset_course, run_course
from tensegrity_rs.plotting import CABLE_COLOR, ROD_COLOR

pytest.importorskip("plotly")


@pytest.fixture(scope="module")
def slots(robot):
    return run_course(robot, preset_course(robot), steps=3, frames_per_segment=3)


@pytest.fixture(scope="module")
def pages(robot, slots, tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("view")
    return {
        "configuration": view.view_configuration(
            robot, robot.nominal_positions, out / "six-bar.html", title="six-bar"
        ),
        "course": view.view_course(slots, out / "slots.html"),
    }


def embedded(page: Path) -> tuple[list[dict], dict, list[dict]]:
    """The traces, layout and frames of the page's ``Plotly.newPlot``/``addFrames`` calls."""
    text = page.read_text()
    decoder = json.JSONDecoder()

    def values(start: int, count: int) -> list:
        out, i = [], start
        for _ in range(count):
            i = re.compile(r"[\s,]*").match(text, i).end()
            value, i = decoder.raw_decode(text, i)
            out.append(value)
        return out

    _, data, layout = values(text.index("Plotly.newPlot(") + len("Plotly.newPlot("), 3)
    frames = text.find("Plotly.addFrames(")
    frame_list = values(text.index("',", frames) + 2, 1)[0] if frames >= 0 else []
    return data, layout, frame_list


def segments(trace: dict) -> int:
    """Runs of points between nulls: one per member."""
    xs = trace["x"]
    return sum(1 for i, v in enumerate(xs) if v is not None and (i == 0 or xs[i - 1] is None))


def by_kind(traces: list[dict]) -> dict[str, dict]:
    return {t["meta"]["kind"]: t for t in traces if "meta" in t}


def test_a_configuration_page_holds_every_member_and_no_network_link(robot, pages) -> None:
    page = pages["configuration"]
    text = page.read_text()
    assert "plotly.js v" in text  # the library itself, embedded
    assert not re.search(r"<script[^>]+src=", text)  # nothing to fetch
    data, layout, frames = embedded(page)
    kinds = by_kind(data)
    assert segments(kinds["rods"]) == int(robot.is_rod.sum()) == 6
    assert segments(kinds["cables"]) == int((~robot.is_rod).sum()) == 24
    assert len(kinds["nodes"]["x"]) == robot.num_nodes
    assert kinds["rods"]["line"]["width"] > kinds["cables"]["line"]["width"]
    assert layout["title"]["text"] == "six-bar" and frames == []
    # Every rod segment joins the two nodes of a rod, at the page's rounding.
    rods = robot.members[robot.is_rod]
    xs = np.array(kinds["rods"]["x"], dtype=float).reshape(-1, 3)[:, :2]
    np.testing.assert_allclose(xs, robot.nominal_positions[rods][:, :, 0], atol=1e-4)


def test_a_course_page_animates_every_frame_with_plates_and_a_slider(robot, slots, pages) -> None:
    data, layout, frames = embedded(pages["course"])
    assert len(frames) == len(slots.frames) <= view.MAX_FRAMES
    assert len(layout["sliders"][0]["steps"]) == len(frames)
    assert [b["label"] for b in layout["updatemenus"][0]["buttons"]] == ["play", "pause"]
    for frame in frames:
        kinds = by_kind(frame["data"])
        assert segments(kinds["rods"]) == int(robot.is_rod.sum())
    plates = [t for t in data if t["type"] == "mesh3d"]
    assert len(plates) == 1 and plates[0]["name"] == "plates"
    # Each opening has a frame at its certified placement, named for it.
    for r in slots.openings:
        assert any(f"(opening {r.index})" in f["name"] for f in frames)


def test_long_runs_are_subsampled_keeping_the_openings(slots, tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(view, "MAX_FRAMES", 6)
    _, layout, frames = embedded(view.view_course(slots, tmp_path / "short.html"))
    k = len(slots.openings)
    assert 6 <= len(frames) <= 6 + k and f"of {len(slots.frames)} frames" in layout["title"]["text"]
    for r in slots.openings:
        assert any(f"(opening {r.index})" in f["name"] for f in frames)


def test_without_plotly_the_error_says_what_to_install(robot, tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "plotly.graph_objects", None)
    with pytest.raises(ImportError, match=r"pip install 'tensegrity_rs\[view\]'"):
        view.view_configuration(robot, robot.nominal_positions, tmp_path / "x.html")


def test_bad_positions_are_refused(robot, tmp_path) -> None:
    with pytest.raises(ValueError, match="positions"):
        view.view_configuration(robot, np.zeros((3, 3)), tmp_path / "x.html")


def browser() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        pytest.skip("Debian's chromium is not installed (make install adds it where root)")
    return found


def render(page: Path) -> tuple[np.ndarray, str]:
    """Screenshot (H, W, 3) and the DOM of ``page`` after it rendered in headless Chromium."""
    png = page.with_suffix(".png")
    run = subprocess.run(
        [browser(), "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
         "--window-size=900,700", "--virtual-time-budget=10000", "--hide-scrollbars",
         f"--user-data-dir={page.parent / 'profile'}", f"--screenshot={png}", "--dump-dom",
         page.resolve().as_uri()],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert run.returncode == 0 and png.exists(), run.stderr[-2000:]
    return np.asarray(Image.open(png).convert("RGB")).astype(int), run.stdout


def pixels_of(image: np.ndarray, colour: str, tolerance: int = 16) -> int:
    rgb = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(image - rgb).max(axis=-1) <= tolerance).sum())


def drawn(dom: str) -> dict[str, int]:
    """The counts the page wrote onto its plot after plotting (see tensegrity_rs.view)."""
    div = re.search(r'<div[^>]*class="[^"]*plotly-graph-div[^>]*>', dom)
    assert div, "no plot in the rendered page"
    return {k: int(v) for k, v in re.findall(r'data-(rods|cables|nodes)="(\d+)"', div.group())}


@pytest.mark.parametrize("name", ["configuration", "course"])
def test_pages_render_in_a_headless_browser(robot, pages, name) -> None:
    image, dom = render(pages[name])
    assert drawn(dom) == {"rods": 6, "cables": 24, "nodes": robot.num_nodes}
    colours = len(np.unique(image.reshape(-1, 3), axis=0))
    painted = (image != 255).any(axis=-1).mean()
    assert colours > 100 and painted > 0.1, (colours, painted)
    scene = image[:, : int(0.8 * image.shape[1])]  # left of the legend: the WebGL scene
    least = 1000 if name == "configuration" else 20  # the robot is small in a course
    assert pixels_of(scene, ROD_COLOR) > least and pixels_of(scene, CABLE_COLOR) > least / 10


def test_the_course_command_writes_the_page_beside_the_figures(robot, tmp_path, capsys) -> None:
    from tensegrity_rs.cli import main

    assert main(["course", "--no-animation", "--html", "--out", str(tmp_path)]) == 0
    page = tmp_path / "slots.html"
    assert (tmp_path / "slots.png").exists() and f"wrote {page}" in capsys.readouterr().err
    data, _, frames = embedded(page)
    assert segments(by_kind(data)["rods"]) == int(robot.is_rod.sum()) and frames


def test_the_course_command_without_plotly_fails_before_running(tmp_path, monkeypatch, capsys):
    from tensegrity_rs.cli import main

    monkeypatch.setitem(sys.modules, "plotly.graph_objects", None)
    assert main(["course", "--html", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "tensegrity_rs[view]" in err
    assert not (tmp_path / "out").exists()
