"""The worked example runs top to bottom and its course is passed."""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "obstacle_course.ipynb"


def test_obstacle_course_notebook_runs(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TENSEGRITY_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.delenv("TENSEGRITY_PREDICTOR", raising=False)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    text = "".join(
        out.get("text", "")
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
    )
    assert "passed: True" in text
    assert (tmp_path / "course.gif").stat().st_size > 10_000
    assert (tmp_path / "course.png").exists() and (tmp_path / "opening-2.png").exists()
