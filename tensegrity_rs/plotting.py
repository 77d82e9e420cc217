"""Figures of the predictor study (matplotlib, Agg canvas; pyplot's state is not touched).

Every function takes the polars tables that :mod:`tensegrity_rs.evaluation` writes
(``runs.parquet``, ``history.parquet``), returns the Figure and writes a PNG when given a
path.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import polars as pl
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def _figure(width: float, height: float, rows: int = 1, cols: int = 1) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).reshape(-1)
    return fig, axes


def _save(fig: Figure, path: str | Path | None) -> Figure:
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=130)
    return fig


def plot_learning_curves(
    history: pl.DataFrame,
    layouts: Sequence[str],
    path: str | Path | None = None,
    protocol: str | None = None,
) -> Figure:
    """Training and validation MSE against epoch, one panel per layout (the paper's Fig. 2).

    Lines are the mean over repeats, bands the range (min to max) over repeats.

    Example:
        >>> h = pl.DataFrame({"protocol": ["p"] * 4, "layout": ["10"] * 4,
        ...     "repeat": [0, 0, 1, 1], "epoch": [0, 1, 0, 1], "train_fraction": [1.0] * 4,
        ...     "train_mse": [1.0, .5, 1.1, .6], "val_mse": [1.2, .7, 1.3, .8]})
        >>> len(plot_learning_curves(h, ["10"]).axes)
        1
    """
    data = history.filter(pl.col("train_fraction") == 1.0)
    if protocol is not None:
        data = data.filter(pl.col("protocol") == protocol)
    fig, axes = _figure(4.2 * len(layouts), 3.4, 1, len(layouts))
    for ax, layout in zip(axes, layouts, strict=True):
        sub = data.filter(pl.col("layout") == layout)
        for key, colour, name in (("train_mse", "C0", "training"), ("val_mse", "C3", "validation")):
            g = (
                sub.group_by("epoch")
                .agg(
                    pl.col(key).mean().alias("mean"),
                    pl.col(key).min().alias("lo"),
                    pl.col(key).max().alias("hi"),
                )
                .sort("epoch")
            )
            ep = g["epoch"].to_numpy() + 1
            ax.plot(ep, g["mean"].to_numpy(), color=colour, label=f"{name} (mean)")
            ax.fill_between(ep, g["lo"].to_numpy(), g["hi"].to_numpy(), color=colour, alpha=0.25)
        runs = sub["repeat"].n_unique()
        ax.set(
            title=f"[{layout.replace('-', ' ')}] ({runs} runs, band: range)",
            xlabel="epoch",
            ylabel="MSE (standardised outputs)",
            yscale="log",
        )
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    return _save(fig, path)


def plot_accuracy_per_layout(runs: pl.DataFrame, path: str | Path | None = None) -> Figure:
    """FK-verified accuracy per layout, mean +/- std over repeats, one series per protocol.

    Example:
        >>> r = pl.DataFrame({"protocol": ["p", "p"], "layout": ["10", "20"],
        ...     "train_fraction": [1.0, 1.0], "accuracy": [0.8, 0.9]})
        >>> len(plot_accuracy_per_layout(r).axes)
        1
    """
    from tensegrity_rs.training import LAYOUTS

    data = runs.filter(pl.col("train_fraction") == 1.0)
    present = set(data["layout"])
    layouts = [name for name in LAYOUTS if name in present]
    protocols = list(dict.fromkeys(data["protocol"]))
    fig, (ax,) = _figure(max(6.0, 0.6 * len(layouts) + 3), 3.8)
    width = 0.8 / len(protocols)
    for i, proto in enumerate(protocols):
        g = (
            data.filter(pl.col("protocol") == proto)
            .group_by("layout")
            .agg(pl.col("accuracy").mean().alias("m"), pl.col("accuracy").std().alias("s"))
        )
        stats = {row["layout"]: row for row in g.iter_rows(named=True)}
        xs = [j + (i - (len(protocols) - 1) / 2) * width for j, name in enumerate(layouts)]
        means = [100 * stats[n]["m"] if n in stats else np.nan for n in layouts]
        stds = [100 * (stats[n]["s"] or 0.0) if n in stats else 0.0 for n in layouts]
        ax.bar(xs, means, width, yerr=stds, capsize=2, label=proto)
    ax.set_xticks(range(len(layouts)), [f"[{n.replace('-', ' ')}]" for n in layouts], rotation=45)
    ax.set(ylabel="FK-verified accuracy (%)", title="Accuracy per hidden layout")
    lo = np.nanmin(100 * data["accuracy"].to_numpy())
    ax.set_ylim(max(0.0, lo - 5), 100)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


DEPTH_FAMILY = ("80", "80-80", "80-80-80-80", "80-80-80-80-80")


def plot_overfitting(
    runs: pl.DataFrame,
    history: pl.DataFrame,
    path: str | Path | None = None,
    depth_layouts: Sequence[str] = DEPTH_FAMILY,
) -> Figure:
    """Where overfitting starts: final training and validation MSE, and the FK-verified
    accuracy, against depth (the layouts ``depth_layouts``, full training set) and against
    the training-set share (every layout trained at several shares).

    Example:
        >>> r = pl.DataFrame({"protocol": ["p"] * 2, "layout": ["80", "80-80"], "depth": [1, 2],
        ...     "repeat": [0, 0], "train_fraction": [1.0, 1.0], "accuracy": [0.8, 0.9]})
        >>> h = pl.DataFrame({"protocol": ["p"] * 2, "layout": ["80", "80-80"],
        ...     "depth": [1, 2], "repeat": [0, 0], "epoch": [0, 0], "train_fraction": [1.0, 1.0],
        ...     "train_mse": [.5, .4], "val_mse": [.6, .5]})
        >>> len(plot_overfitting(r, h).axes)
        4
    """
    last = history.group_by(["protocol", "layout", "train_fraction", "repeat"]).agg(
        pl.col("depth").first(),
        pl.col("train_mse").sort_by("epoch").last(),
        pl.col("val_mse").sort_by("epoch").last(),
    )
    in_family = pl.col("layout").is_in(list(depth_layouts)) & (pl.col("train_fraction") == 1.0)
    study = sorted(set(runs.filter(pl.col("train_fraction") < 1.0)["layout"]))
    in_study = pl.col("layout").is_in(study)
    fig, axes = _figure(10, 7, 2, 2)
    for col, (key, sub_runs, sub_last, xlabel) in enumerate(
        [
            (
                "depth",
                runs.filter(in_family),
                last.filter(in_family),
                f"hidden layers (of {', '.join(f'[{n}]' for n in depth_layouts)})".replace(
                    "-", " "
                ),
            ),
            (
                "train_fraction",
                runs.filter(in_study),
                last.filter(in_study),
                f"share of the training split ({', '.join(f'[{n}]' for n in study)})".replace(
                    "-", " "
                ),
            ),
        ]
    ):
        for proto in dict.fromkeys(sub_runs["protocol"]):
            lp = sub_last.filter(pl.col("protocol") == proto)
            rp = sub_runs.filter(pl.col("protocol") == proto)
            if lp[key].n_unique() < 2:
                continue
            for metric, style in (("train_mse", "--"), ("val_mse", "-")):
                g = (
                    lp.group_by(key)
                    .agg(pl.col(metric).mean().alias("m"), pl.col(metric).std().alias("s"))
                    .sort(key)
                )
                axes[col].errorbar(
                    g[key].to_numpy(),
                    g["m"].to_numpy(),
                    yerr=g["s"].fill_null(0).to_numpy(),
                    fmt="o" + style,
                    capsize=3,
                    label=f"{proto}: {metric.replace('_mse', '')}",
                )
            g = rp.group_by(key).agg(
                pl.col("accuracy").mean().alias("m"), pl.col("accuracy").std().alias("s")
            )
            g = g.sort(key)
            axes[2 + col].errorbar(
                g[key].to_numpy(),
                100 * g["m"].to_numpy(),
                yerr=100 * g["s"].fill_null(0).to_numpy(),
                fmt="o-",
                capsize=3,
                label=proto,
            )
        axes[col].set(xlabel=xlabel, ylabel="MSE at the last epoch", yscale="log")
        axes[2 + col].set(xlabel=xlabel, ylabel="FK-verified accuracy (%)")
        for ax in (axes[col], axes[2 + col]):
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    axes[0].set_title("against depth")
    axes[1].set_title("against training-set size")
    return _save(fig, path)


def render_study(
    results: str | Path,
    out: str | Path,
    curve_layouts: Sequence[str] = ("10", "80-80", "80-80-60-50"),
) -> dict[str, Path]:
    """Read every ``*/runs.parquet`` and ``*/history.parquet`` under ``results`` (the
    ``--out`` of ``tensegrity train``) and write the three study figures as PNGs into ``out``.

    ``python -m tensegrity_rs.plotting RESULTS OUT`` does the same.

    Example:
        >>> import tempfile
        >>> render_study(tempfile.mkdtemp(), tempfile.mkdtemp())
        {}
    """
    results = Path(results)
    runs_files = sorted(results.glob("*/runs.parquet"))
    if not runs_files:
        return {}
    runs = pl.concat([pl.read_parquet(f) for f in runs_files], how="diagonal_relaxed")
    history = pl.concat(
        [pl.read_parquet(f.with_name("history.parquet")) for f in runs_files],
        how="diagonal_relaxed",
    )
    out = Path(out)
    paths = {
        "accuracy": out / "predictor_accuracy.png",
        "overfitting": out / "predictor_overfitting.png",
    }
    plot_accuracy_per_layout(runs, paths["accuracy"])
    plot_overfitting(runs, history, paths["overfitting"])
    for proto in dict.fromkeys(history["protocol"]):
        present = set(history.filter(pl.col("protocol") == proto)["layout"])
        layouts = [name for name in curve_layouts if name in present]
        if layouts:
            paths[f"curves-{proto}"] = out / f"predictor_curves_{proto}.png"
            plot_learning_curves(history, layouts, paths[f"curves-{proto}"], protocol=proto)
    return paths


if __name__ == "__main__":
    import sys

    for name, file in render_study(sys.argv[1], sys.argv[2]).items():
        print(f"{name}: {file}")
