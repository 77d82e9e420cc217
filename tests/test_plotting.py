"""Figures read well: the opening figure's tick labels, as drawn, never overlap."""

from __future__ import annotations

import itertools

import pytest
from matplotlib.ticker import MaxNLocator

from tensegrity_rs.course import preset_course, run_course
from tensegrity_rs.plotting import opening_figure


@pytest.fixture(scope="module")
def slots(robot):
    return run_course(robot, preset_course(robot), steps=3, frames_per_segment=3)


def drawn_tick_labels(ax, renderer) -> list:
    """Window extents of the tick labels a 3-D axis drew, all three axes together.

    Read from the ticks as drawn: ``get_ticklabels()`` would first move every label back to
    its 2-D place.
    """
    out = []
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        lo, hi = sorted(axis.get_view_interval())
        for tick in axis.majorTicks:
            label = tick.label1
            if label.get_visible() and label.get_text() and lo <= tick.get_loc() <= hi:
                out.append((label.get_text(), label.get_window_extent(renderer)))
    return out


def overlapping(fig) -> list[tuple[str, str]]:
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    pairs = []
    for ax in fig.axes:
        labels = drawn_tick_labels(ax, renderer)
        assert len(labels) >= 6  # the views keep their ticks
        for (a, box_a), (b, box_b) in itertools.combinations(labels, 2):
            if box_a.overlaps(box_b):
                pairs.append((a, b))
    return pairs


def test_the_opening_figures_tick_labels_do_not_overlap(slots) -> None:
    for k in range(len(slots.openings)):
        assert overlapping(opening_figure(slots, k)) == [], k


def test_the_check_sees_the_old_overlap(slots) -> None:
    fig = opening_figure(slots, 0)
    fig.axes[1].xaxis.set_major_locator(MaxNLocator(5))  # x ticks in the view along x
    assert overlapping(fig)
