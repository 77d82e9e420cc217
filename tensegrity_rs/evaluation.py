"""FK-verified accuracy (the paper's criterion 9) and the Table-1 results table.

A prediction is accurate when its rest lengths, solved from the nominal configuration, give
a converged, stable equilibrium whose width along the opening's normal is at most ``h``.

Example:
    >>> import numpy as np, tensegrity_rs as tr
    >>> s = tr.six_bar()
    >>> u = np.full((2, 24), 0.25)
    >>> chk = fk_verify(s, u, [[0, 0, 1.0], [0, 0, 1.0]], [0.6, 0.3])
    >>> chk.accurate.tolist()
    [True, False]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs.equilibrium import solve_equilibrium
from tensegrity_rs.openings import check_openings
from tensegrity_rs.structure import Structure

if TYPE_CHECKING:
    from tensegrity_rs.training import LayoutResult


@dataclass(frozen=True)
class FitCheck:
    """Per-opening result of :func:`fk_verify`: the solved shape and the criterion parts."""

    accurate: NDArray[np.bool_]
    converged: NDArray[np.bool_]
    stable: NDArray[np.bool_]
    width: NDArray[np.float64]
    positions: NDArray[np.float64]


def opening_widths(positions: ArrayLike, directions: ArrayLike) -> NDArray[np.float64]:
    """Width ``max(a.r) - min(a.r)`` of shapes (B, n, 3) along unit normals (B, 3).

    Example:
        >>> opening_widths(np.array([[[0, 0, 0], [0, 0, 2.0]]]), np.array([[0, 0, 1.0]]))
        array([2.])
    """
    p = np.einsum("bnd,bd->bn", np.asarray(positions, float), np.asarray(directions, float))
    return p.max(axis=1) - p.min(axis=1)


def fk_verify(
    structure: Structure,
    rest_lengths: ArrayLike,
    directions: ArrayLike,
    widths: ArrayLike,
    *,
    threads: int | None = None,
) -> FitCheck:
    """Solve FK from the nominal shape for actuated rest lengths (B, k) and test the fit.

    Identical rest-length rows are solved once (a classifier predicts few distinct ones);
    all the rest go to a single batched :func:`solve_equilibrium` call.

    Example: see the module docstring.
    """
    u = np.atleast_2d(np.asarray(rest_lengths, dtype=np.float64))
    a, h = check_openings(directions, widths)
    k = len(structure.actuated_indices)
    if u.shape != (len(h), k):
        raise _core.TensegrityInputError(
            f"rest_lengths: must have shape ({len(h)}, {k}) (one actuated row per opening), "
            f"got {u.shape}"
        )
    if not np.isfinite(u).all():
        raise _core.TensegrityInputError("rest_lengths: must be finite")
    unique, inverse = np.unique(u, axis=0, return_inverse=True)
    eq = solve_equilibrium(structure, structure.full_rest_lengths(unique), threads=threads)
    inverse = inverse.reshape(-1)
    pos = eq.positions[inverse]
    width = opening_widths(pos, a)
    conv, stab = eq.converged[inverse], eq.stable[inverse]
    return FitCheck(conv & stab & (width <= h), conv, stab, width, pos)


def fk_accuracy(
    structure: Structure, rest_lengths: ArrayLike, directions: ArrayLike, widths: ArrayLike
) -> NDArray[np.float64]:
    """FK-verified accuracy of each of R predictors: rest lengths (R, K, k) on K openings.

    All R*K solves go to one :func:`fk_verify` call.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> fk_accuracy(s, np.full((1, 2, 24), 0.25), [[0, 0, 1.0]] * 2, [0.6, 0.3]).tolist()
        [0.5]
    """
    u = np.asarray(rest_lengths, dtype=np.float64)
    if u.ndim != 3:
        raise _core.TensegrityInputError(f"rest_lengths: must be (R, K, k), got {u.shape}")
    r, kk = u.shape[:2]
    a, h = check_openings(directions, widths)
    chk = fk_verify(structure, u.reshape(r * kk, -1), np.tile(a, (r, 1)), np.tile(h, r))
    return chk.accurate.reshape(r, kk).mean(axis=1)


def evaluate(
    results: Sequence[LayoutResult], arrays: dict[str, NDArray], label: str | None = None
) -> pl.DataFrame:
    """One row per run (layout x repeat) on each result's report split.

    Columns: ``protocol`` (``label`` or the profile name), ``layout``, ``depth``,
    ``repeat``, ``seed``, ``train_fraction``, ``mse`` (standardised outputs), ``accuracy``
    (FK-verified), ``label_agreement`` (predicted rest lengths equal the label's),
    ``converged``, ``best_epoch``, ``epochs_run``, ``seconds`` (training time of the
    layout divided by its repeats), ``n_train`` and ``n_report``.

    Example: see ``tests/test_predictor.py``.
    """
    rows = []
    for res in results:
        idx = res.split.report
        a, h = np.asarray(arrays["directions"])[idx], np.asarray(arrays["widths"])[idx]
        rest, pos = res.predict(a, h)
        r, kk = rest.shape[:2]
        chk = fk_verify(res.structure, rest.reshape(r * kk, -1), np.tile(a, (r, 1)), np.tile(h, r))
        true_rest = np.asarray(arrays["rest_lengths"])[idx]
        y_true = np.column_stack([true_rest, np.asarray(arrays["positions"])[idx].reshape(kk, -1)])
        y_pred = np.concatenate([rest, pos.reshape(r, kk, -1)], axis=2)
        std = res.codec.out_std
        mse = (((y_pred - y_true) / std) ** 2).mean(axis=(1, 2))
        agree = np.isclose(rest, true_rest, rtol=0, atol=1e-9).all(axis=2).mean(axis=1)
        epochs_run = np.isfinite(res.history["val_mse"]).sum(axis=1)
        for i in range(r):
            rows.append(
                {
                    "protocol": label or res.profile.name,
                    "layout": res.layout,
                    "depth": len(res.hidden),
                    "repeat": i,
                    "seed": res.seeds[i],
                    "train_fraction": res.train_fraction,
                    "mse": float(mse[i]),
                    "accuracy": float(chk.accurate.reshape(r, kk)[i].mean()),
                    "label_agreement": float(agree[i]),
                    "converged": float(chk.converged.reshape(r, kk)[i].mean()),
                    "best_epoch": int(res.best_epoch[i]),
                    "epochs_run": int(epochs_run[i]),
                    "seconds": res.seconds / r,
                    "n_train": len(res.split.train),
                    "n_report": kk,
                }
            )
    return pl.DataFrame(rows)


def history_frame(results: Sequence[LayoutResult], label: str | None = None) -> pl.DataFrame:
    """Long table of the per-epoch histories: protocol, layout, depth, repeat, epoch,
    train_fraction and the :data:`~tensegrity_rs.training.HISTORY_KEYS` columns.

    Example: see ``tests/test_predictor.py``.
    """
    frames = []
    for res in results:
        r, e = res.history["val_mse"].shape
        cols = {
            "protocol": [label or res.profile.name] * (r * e),
            "layout": [res.layout] * (r * e),
            "depth": np.full(r * e, len(res.hidden)),
            "repeat": np.repeat(np.arange(r), e),
            "epoch": np.tile(np.arange(e), r),
            "train_fraction": np.full(r * e, res.train_fraction),
        }
        cols.update({k: v.reshape(-1) for k, v in res.history.items()})
        frames.append(pl.DataFrame(cols))
    return pl.concat(frames).filter(pl.col("val_mse").is_not_nan())


def summary(runs: pl.DataFrame) -> pl.DataFrame:
    """Mean and standard deviation over repeats, per protocol and layout (Table 1 order).

    Example: see :func:`table1`.
    """
    from tensegrity_rs.training import LAYOUTS

    order = {name: i for i, name in enumerate(LAYOUTS)}
    return (
        runs.group_by(["protocol", "layout", "train_fraction"], maintain_order=True)
        .agg(
            pl.len().alias("runs"),
            pl.col("mse").mean().alias("mse_mean"),
            pl.col("mse").std().alias("mse_std"),
            pl.col("accuracy").mean().alias("accuracy_mean"),
            pl.col("accuracy").std().alias("accuracy_std"),
            pl.col("accuracy").max().alias("accuracy_best"),
            pl.col("label_agreement").mean().alias("label_agreement"),
            pl.col("epochs_run").mean().alias("epochs_mean"),
            pl.col("seconds").sum().alias("seconds"),
        )
        .with_columns(pl.col("layout").replace_strict(order, default=99).alias("_order"))
        .sort(["protocol", "train_fraction", "_order"], maintain_order=True)
        .drop("_order")
        .fill_null(0.0)
    )


def table1(runs: pl.DataFrame) -> str:
    """The paper's Table 1 as markdown: MSE and accuracy (mean +/- std over repeats).

    Example:
        >>> runs = pl.DataFrame({"protocol": ["p", "p"], "layout": ["10", "10"],
        ...     "train_fraction": [1.0, 1.0], "mse": [0.1, 0.3], "accuracy": [0.8, 0.9],
        ...     "label_agreement": [0.0, 0.0], "epochs_run": [5, 5], "seconds": [1.0, 1.0]})
        >>> print(table1(runs).splitlines()[2])
        | p | [10] | 1.00 | 2 | 0.2000 +/- 0.1414 | 85.0 +/- 7.1 | 90.0 | 0.0 | 5 |
    """
    lines = [
        "| protocol | layout | train share | runs | MSE | accuracy (%) | best (%) "
        "| label agreement (%) | epochs |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary(runs).iter_rows(named=True):
        lines.append(
            f"| {row['protocol']} | [{row['layout'].replace('-', ' ')}] "
            f"| {row['train_fraction']:.2f} | {int(row['runs'])} "
            f"| {row['mse_mean']:.4f} +/- {row['mse_std']:.4f} "
            f"| {100 * row['accuracy_mean']:.1f} +/- {100 * row['accuracy_std']:.1f} "
            f"| {100 * row['accuracy_best']:.1f} | {100 * row['label_agreement']:.1f} "
            f"| {row['epochs_mean']:.0f} |"
        )
    return "\n".join(lines)


def final_errors(history: pl.DataFrame) -> pl.DataFrame:
    """Training and validation MSE at the last epoch of every run (one row per protocol,
    layout, training share and repeat, with the layout's depth).

    Example: see :func:`overfitting_table`.
    """
    return history.group_by(
        ["protocol", "layout", "train_fraction", "repeat"], maintain_order=True
    ).agg(
        pl.col("depth").first(),
        pl.col("train_mse").sort_by("epoch").last(),
        pl.col("val_mse").sort_by("epoch").last(),
    )


def overfitting_table(history: pl.DataFrame) -> str:
    """Training and validation MSE at the last epoch and their gap (validation minus
    training), mean over repeats, per protocol, layout and training share, as markdown.

    Example:
        >>> h = pl.DataFrame({"protocol": ["p"] * 2, "layout": ["10"] * 2, "depth": [1, 1],
        ...     "repeat": [0, 0], "train_fraction": [1.0] * 2, "epoch": [0, 1],
        ...     "train_mse": [.5, .4], "val_mse": [.6, .45]})
        >>> print(overfitting_table(h).splitlines()[2])
        | p | [10] | 1.00 | 1 | 0.4000 | 0.4500 | 0.0500 |
    """
    rows = (
        final_errors(history)
        .group_by(["protocol", "layout", "train_fraction"], maintain_order=True)
        .agg(pl.len().alias("runs"), pl.col("train_mse").mean(), pl.col("val_mse").mean())
    )
    lines = [
        "| protocol | layout | train share | runs | train MSE | val. MSE | gap |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows.iter_rows(named=True):
        lines.append(
            f"| {r['protocol']} | [{r['layout'].replace('-', ' ')}] | {r['train_fraction']:.2f} "
            f"| {r['runs']} | {r['train_mse']:.4f} | {r['val_mse']:.4f} "
            f"| {r['val_mse'] - r['train_mse']:.4f} |"
        )
    return "\n".join(lines)


def stopping_table(history: pl.DataFrame) -> str:
    """Early stopping on validation MSE against stopping on FK-verified validation accuracy,
    as markdown: per protocol and layout, the mean over repeats of the accuracy at the last
    epoch, at the epoch of least validation MSE, and at the epoch of best accuracy, each with
    the mean number of epochs trained to get there (only the epochs where the accuracy was
    measured count; histories without any are skipped).

    Example:
        >>> h = pl.DataFrame({"protocol": ["p"] * 3, "layout": ["10"] * 3, "repeat": [0] * 3,
        ...     "train_fraction": [1.0] * 3, "epoch": [9, 19, 29], "val_mse": [.5, .3, .4],
        ...     "val_accuracy": [.7, .6, .5]})
        >>> print(stopping_table(h).splitlines()[2])
        | p | [10] | 1.00 | 1 | 50.0 (30) | 60.0 (20) | 70.0 (10) |
    """
    per_run = (
        history.filter(pl.col("val_accuracy").is_not_nan())
        .group_by(["protocol", "layout", "train_fraction", "repeat"], maintain_order=True)
        .agg(
            pl.col("val_accuracy").sort_by("epoch").last().alias("last"),
            (pl.col("epoch").max() + 1).alias("last_epoch"),
            pl.col("val_accuracy").sort_by("val_mse").first().alias("at_mse"),
            (pl.col("epoch").sort_by("val_mse").first() + 1).alias("mse_epoch"),
            pl.col("val_accuracy").max().alias("best"),
            (pl.col("epoch").sort_by("val_accuracy", descending=True).first() + 1).alias(
                "best_epoch"
            ),
        )
    )
    rows = per_run.group_by(["protocol", "layout", "train_fraction"], maintain_order=True).agg(
        pl.len().alias("runs"), pl.all().exclude("repeat").mean()
    )
    lines = [
        "| protocol | layout | train share | runs | last epoch: acc. (%) (epochs) "
        "| least val. MSE: acc. (%) (epochs) | best val. acc. (%) (epochs) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows.iter_rows(named=True):
        lines.append(
            f"| {r['protocol']} | [{r['layout'].replace('-', ' ')}] | {r['train_fraction']:.2f} "
            f"| {r['runs']} | {100 * r['last']:.1f} ({r['last_epoch']:.0f}) "
            f"| {100 * r['at_mse']:.1f} ({r['mse_epoch']:.0f}) "
            f"| {100 * r['best']:.1f} ({r['best_epoch']:.0f}) |"
        )
    return "\n".join(lines)


def write_results(
    runs: pl.DataFrame, history: pl.DataFrame, directory: str | Path
) -> dict[str, Path]:
    """Write ``runs.parquet`` (every run), ``history.parquet`` and ``table1.md``.

    Example:
        >>> import tempfile
        >>> runs = pl.DataFrame({"protocol": ["p"], "layout": ["10"], "train_fraction": [1.0],
        ...     "mse": [0.1], "accuracy": [0.8], "label_agreement": [0.0],
        ...     "epochs_run": [5], "seconds": [1.0]})
        >>> sorted(write_results(runs, pl.DataFrame({"epoch": [0]}), tempfile.mkdtemp()))
        ['history', 'runs', 'table']
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "runs": out / "runs.parquet",
        "history": out / "history.parquet",
        "table": out / "table1.md",
    }
    runs.write_parquet(paths["runs"])
    history.write_parquet(paths["history"])
    paths["table"].write_text(table1(runs) + "\n")
    return paths
