"""Results of trained predictors: FK-verified rows per run, baselines, accuracy by
difficulty, Table 1 and the other study tables. The FK check itself lives in
:mod:`tensegrity_rs.verification`, below both training and this module.

Example:
    >>> METHODS  # what a result row measures: a network or one of the baselines
    ('network', 'nominal', 'nearest', 'label')
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import polars as pl
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs.openings import check_openings
from tensegrity_rs.verification import FitCheck as FitCheck  # re-exported (public API)
from tensegrity_rs.verification import difficulty, fk_verify
from tensegrity_rs.verification import fk_accuracy as fk_accuracy

if TYPE_CHECKING:
    from tensegrity_rs.training import LayoutResult


# Difficulty bins: slack s = h / w_nominal(a) (s >= 1 passes undeformed) and tightness
# t = h / w_tightest(a), the narrowest any pool configuration reaches along a (t >= 1 fits).
SLACK_EDGES = (0.0, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0, 1.1, 1.5, np.inf)
TIGHTNESS_EDGES = (0.0, 1.0, 1.01, 1.02, 1.05, 1.1, 1.2, 1.5, 2.0, np.inf)
METHODS = ("network", "nominal", "nearest", "label")
"""What a row of :func:`evaluate` / :func:`baseline_runs` measures: a trained ``network``,
or a baseline: always the ``nominal`` rest lengths, the label of the ``nearest`` training
opening (sign-invariant encoding), or the ``label`` itself solved again from nominal."""


def _bin_counts(values: NDArray, accurate: NDArray, edges: Sequence[float]) -> tuple[list, list]:
    """Per bin ``[edges[i], edges[i+1])``: accurate count and total (NaN values: no bin)."""
    ok = np.isfinite(values)
    index = np.digitize(values[ok], edges[1:-1])
    total = np.bincount(index, minlength=len(edges) - 1)
    correct = np.bincount(index, weights=accurate[ok], minlength=len(edges) - 1)
    return correct.astype(np.int64).tolist(), total.astype(np.int64).tolist()


def _score(
    res: LayoutResult,
    arrays: dict[str, NDArray],
    protocol: str,
    method: str,
    rest: NDArray,
    pos: NDArray,
    seeds: Sequence[int],
    best_epoch: Sequence[int],
    epochs_run: Sequence[int],
    seconds: float,
) -> list[dict]:
    """One row per repeat of predictions ``rest`` (R, K, k), ``pos`` (R, K, n, 3) on the
    report split of ``res``: FK-verified, with MSE and accuracy by difficulty."""
    idx = res.split.report
    a, h = np.asarray(arrays["directions"])[idx], np.asarray(arrays["widths"])[idx]
    r, kk = rest.shape[:2]
    chk = fk_verify(res.structure, rest.reshape(r * kk, -1), np.tile(a, (r, 1)), np.tile(h, r))
    accurate = chk.accurate.reshape(r, kk)
    true_rest = np.asarray(arrays["rest_lengths"])[idx]
    y_true = np.column_stack([true_rest, np.asarray(arrays["positions"])[idx].reshape(kk, -1)])
    y_pred = np.concatenate([rest, pos.reshape(r, kk, -1)], axis=2)
    sq = (y_pred - y_true) ** 2
    mse = (sq / res.codec.out_std**2).mean(axis=(1, 2))
    agree = np.isclose(rest, true_rest, rtol=0, atol=1e-9).all(axis=2).mean(axis=1)
    tight = arrays.get("tightest_width")
    diff = difficulty(res.structure, a, h, None if tight is None else np.asarray(tight)[idx])
    morph = diff["slack"] < 1
    rows = []
    for i in range(r):
        slack = _bin_counts(diff["slack"], accurate[i], SLACK_EDGES)
        tightness = _bin_counts(diff["tightness"], accurate[i], TIGHTNESS_EDGES)
        rows.append(
            {
                "protocol": protocol,
                "distribution": str(res.provenance.get("distribution", "given")),
                "method": method,
                "layout": res.layout if method == "network" else method,
                "depth": len(res.hidden) if method == "network" else 0,
                "repeat": i,
                "seed": int(seeds[i]),
                "train_fraction": res.train_fraction,
                "mse": float(mse[i]),
                "mse_raw": float(sq[i].mean()),
                "accuracy": float(accurate[i].mean()),
                "accuracy_morphing": float(accurate[i][morph].mean()) if morph.any() else np.nan,
                "label_agreement": float(agree[i]),
                "converged": float(chk.converged.reshape(r, kk)[i].mean()),
                "best_epoch": int(best_epoch[i]),
                "epochs_run": int(epochs_run[i]),
                "seconds": seconds,
                "n_train": len(res.split.train),
                "n_report": kk,
                "n_morphing": int(morph.sum()),
                "slack_correct": slack[0],
                "slack_total": slack[1],
                "tightness_correct": tightness[0],
                "tightness_total": tightness[1],
            }
        )
    return rows


def evaluate(
    results: Sequence[LayoutResult], arrays: dict[str, NDArray], label: str | None = None
) -> pl.DataFrame:
    """One row per run (layout x repeat) on each result's report split.

    Columns: ``protocol`` (``label`` or the profile name), ``distribution`` (of the
    openings, from the provenance), ``method`` (``network``), ``layout``, ``depth``,
    ``repeat``, ``seed``, ``train_fraction``, ``mse`` (standardised outputs), ``mse_raw``
    (raw rest lengths and positions, the paper's units), ``accuracy`` (FK-verified),
    ``accuracy_morphing`` (on the openings with slack ``h / w_nominal < 1``, which need
    morphing), ``label_agreement`` (predicted rest lengths equal the label's),
    ``converged``, ``best_epoch``, ``epochs_run``, ``seconds`` (training time of the layout
    divided by its repeats), ``n_train``, ``n_report``, ``n_morphing``, and per bin of
    :data:`SLACK_EDGES` / :data:`TIGHTNESS_EDGES` the accurate and total counts
    (``slack_correct``, ``slack_total``, ``tightness_correct``, ``tightness_total``).
    ``arrays`` may hold ``tightest_width`` (K,) for the tightness bins.

    Example: see ``tests/test_predictor.py``.
    """
    rows = []
    for res in results:
        rest, pos = res.predict(
            *(np.asarray(arrays[k])[res.split.report] for k in ("directions", "widths"))
        )
        epochs_run = np.isfinite(res.history["val_mse"]).sum(axis=1)
        rows += _score(
            res, arrays, label or res.profile.name, "network", rest, pos, res.seeds,
            res.best_epoch, epochs_run, res.seconds / len(res.seeds),
        )  # fmt: skip
    return pl.DataFrame(rows)


def nearest_openings(
    directions: ArrayLike, widths: ArrayLike, candidates: ArrayLike, queries: ArrayLike
) -> NDArray[np.int64]:
    """For each opening in ``queries`` (row indices), the nearest opening among
    ``candidates`` (row indices) in the sign-invariant encoding, standardised with the
    candidates' statistics, so ``a`` and ``-a`` are the same opening.

    Example:
        >>> a = np.array([[0, 0, 1.0], [1, 0, 0], [0, 0, -1]])
        >>> nearest_openings(a, [0.5, 0.5, 0.5], [0, 1], [2]).tolist()
        [0]
    """
    from tensegrity_rs.predictor import encode

    candidates, queries = np.asarray(candidates), np.asarray(queries)
    a, h = check_openings(directions, widths)
    x = encode(a, h, "sign_invariant")
    mean, std = x[candidates].mean(0), x[candidates].std(0)
    xs = (x - mean) / np.where(std > 1e-12, std, 1.0)
    known, asked = xs[candidates], xs[queries]
    out = np.empty(len(asked), dtype=np.int64)
    squares = (known**2).sum(1)
    for lo in range(0, len(asked), 1024):  # chunks keep the distance matrix small
        d = squares[None, :] - 2 * asked[lo : lo + 1024] @ known.T
        out[lo : lo + 1024] = candidates[d.argmin(axis=1)]
    return out


def baseline_runs(
    res: LayoutResult, arrays: dict[str, NDArray], label: str | None = None
) -> pl.DataFrame:
    """The trivial baselines on the report split of ``res``, as rows of :func:`evaluate`
    (``method`` and ``layout`` name the baseline, one repeat each, FK-verified like the
    networks): ``nominal`` predicts the nominal rest lengths for every opening; ``nearest``
    the label of the nearest training opening in the sign-invariant encoding (standardised
    with training-split statistics); ``label`` the opening's own label, solved again from
    the nominal shape: the ceiling of any method that imitates the labels.

    Example: see ``tests/test_predictor.py``.
    """
    s, split = res.structure, res.split
    a, h = np.asarray(arrays["directions"]), np.asarray(arrays["widths"])
    rest_all, pos_all = np.asarray(arrays["rest_lengths"]), np.asarray(arrays["positions"])
    nearest = nearest_openings(a, h, split.train, split.report)
    k = len(split.report)
    nominal_rest = s.rest_lengths[s.actuated_indices]
    predictions = {
        "nominal": (
            np.broadcast_to(nominal_rest, (k, len(nominal_rest))),
            np.broadcast_to(s.nominal_positions, (k, *s.nominal_positions.shape)),
        ),
        "nearest": (rest_all[nearest], pos_all[nearest]),
        "label": (rest_all[split.report], pos_all[split.report]),
    }
    rows = []
    for method, (rest, pos) in predictions.items():
        rows += _score(
            res,
            arrays,
            label or res.profile.name,
            method,
            rest[None],
            pos[None],
            [0],
            [0],
            [0],
            0.0,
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


def result_tables(
    res: LayoutResult, arrays: dict[str, NDArray], label: str | None = None
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """One trained layout's result rows beside its baselines (:func:`evaluate`, then
    :func:`baseline_runs`) and its per-epoch history (:func:`history_frame`), under the
    protocol name ``label``.

    Example: see ``tests/test_card.py`` (the robot card's training section).
    """
    runs = pl.concat([evaluate([res], arrays, label), baseline_runs(res, arrays, label)])
    return runs, history_frame([res], label)


_OPTIONAL = {"method": "network", "distribution": "given", "mse_raw": None,
             "accuracy_morphing": None, "n_morphing": None}  # fmt: skip


def with_run_defaults(runs: pl.DataFrame) -> pl.DataFrame:
    """Runs with the columns that result files written before the baselines and the
    difficulty bins lack: ``method`` ``network``, ``distribution`` ``given``, nulls.

    Example:
        >>> with_run_defaults(pl.DataFrame({"accuracy": [0.9]}))["method"].to_list()
        ['network']
    """
    missing = [pl.lit(v).alias(k) for k, v in _OPTIONAL.items() if k not in runs.columns]
    return runs.with_columns(missing) if missing else runs


def _layout_name(layout: str) -> str:
    """``[80 80 60 50]`` for a network layout, ``baseline: nominal`` for a baseline."""
    from tensegrity_rs.training import LAYOUTS

    return f"[{layout.replace('-', ' ')}]" if layout in LAYOUTS else f"baseline: {layout}"


def summary(runs: pl.DataFrame) -> pl.DataFrame:
    """Mean and standard deviation over repeats, per protocol, layout (or baseline) and
    training share: Table 1 order, baselines after the networks.

    Example: see :func:`table1`.
    """
    from tensegrity_rs.training import LAYOUTS

    order = {name: i for i, name in enumerate((*LAYOUTS, *METHODS[1:]))}
    return (
        with_run_defaults(runs)
        .group_by(["protocol", "layout", "train_fraction"], maintain_order=True)
        .agg(
            pl.col("distribution").first(),
            pl.col("method").first(),
            pl.len().alias("runs"),
            pl.col("mse").mean().alias("mse_mean"),
            pl.col("mse").std().alias("mse_std"),
            pl.col("mse_raw").mean().alias("mse_raw"),
            pl.col("accuracy").mean().alias("accuracy_mean"),
            pl.col("accuracy").std().alias("accuracy_std"),
            pl.col("accuracy").max().alias("accuracy_best"),
            pl.col("accuracy_morphing").mean().alias("morphing_mean"),
            pl.col("accuracy_morphing").std().alias("morphing_std"),
            pl.col("n_morphing").first().alias("n_morphing"),
            pl.col("n_report").first().alias("n_report")
            if "n_report" in runs.columns
            else pl.lit(None).alias("n_report"),
            pl.col("label_agreement").mean().alias("label_agreement"),
            pl.col("epochs_run").mean().alias("epochs_mean"),
            pl.col("seconds").sum().alias("seconds"),
        )
        .with_columns(pl.col("layout").replace_strict(order, default=99).alias("_order"))
        .sort(["protocol", "train_fraction", "_order"], maintain_order=True)
        .drop("_order")
        .with_columns(pl.col("mse_std", "accuracy_std", "morphing_std").fill_null(0.0))
    )


def _pct(value: float | None) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{100 * value:.1f}"


def _mean_std(row: dict, key: str, fmt: str = ".1f", scale: float = 100) -> str:
    """``mean +/- std`` of a :func:`summary` row; the mean alone for a single run (a
    baseline is one deterministic run, with no spread)."""
    mean, std = row[f"{key}_mean"], row[f"{key}_std"]
    if mean is None or not np.isfinite(mean):
        return "-"
    text = format(scale * mean, fmt)
    return text if row["runs"] < 2 else f"{text} +/- {format(scale * std, fmt)}"


def _num(value: float | None, fmt: str) -> str:
    return "-" if value is None or not np.isfinite(value) else format(value, fmt)


def table1(runs: pl.DataFrame) -> str:
    """The paper's Table 1 as markdown: MSE (standardised and raw) and accuracy (mean +/-
    std over repeats), overall and on the openings that need morphing (slack < 1), with
    the baselines of each protocol after its networks.

    Example:
        >>> runs = pl.DataFrame({"protocol": ["p", "p"], "layout": ["10", "10"],
        ...     "train_fraction": [1.0, 1.0], "mse": [0.1, 0.3], "accuracy": [0.8, 0.9],
        ...     "label_agreement": [0.0, 0.0], "epochs_run": [5, 5], "seconds": [1.0, 1.0]})
        >>> print(table1(runs).splitlines()[2])
        | p | [10] | 1.00 | 2 | 0.2000 +/- 0.1414 | - | 85.0 +/- 7.1 | 90.0 | - | 0.0 | 5 |
    """
    lines = [
        "| protocol | layout | train share | runs | MSE | MSE (raw) | accuracy (%) | best (%) "
        "| slack < 1 (%) | label agreement (%) | epochs |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary(runs).iter_rows(named=True):
        lines.append(
            f"| {row['protocol']} | {_layout_name(row['layout'])} "
            f"| {row['train_fraction']:.2f} | {int(row['runs'])} "
            f"| {_mean_std(row, 'mse', '.4f', 1)} | {_num(row['mse_raw'], '.2e')} "
            f"| {_mean_std(row, 'accuracy')} | {_pct(row['accuracy_best'])} "
            f"| {_mean_std(row, 'morphing')} "
            f"| {_pct(row['label_agreement'])} | {row['epochs_mean']:.0f} |"
        )
    return "\n".join(lines)


def headline_table(runs: pl.DataFrame, layout: str = "80-80-60-50") -> str:
    """Per protocol, at ``layout`` and beside the protocol's baselines: the plain accuracy
    and the headline accuracy on the openings that need morphing (slack < 1), full
    training sets only, as markdown.

    Example:
        >>> runs = pl.DataFrame({"protocol": ["p"] * 2, "layout": ["10", "nominal"],
        ...     "method": ["network", "nominal"], "distribution": ["authors"] * 2,
        ...     "train_fraction": [1.0] * 2, "mse": [0.1, 0.3], "accuracy": [0.8, 0.9],
        ...     "accuracy_morphing": [0.5, 0.0], "n_morphing": [10, 10], "n_report": [40, 40],
        ...     "label_agreement": [0.0, 0.0], "epochs_run": [5, 0], "seconds": [1.0, 0.0]})
        >>> print(headline_table(runs, "10").splitlines()[3])
        | p | authors | baseline: nominal | 1 | 90.0 | 0.0 | 10 of 40 |
    """
    rows = summary(runs).filter(
        (pl.col("train_fraction") == 1.0)
        & ((pl.col("layout") == layout) | (pl.col("method") != "network"))
    )
    lines = [
        "| protocol | openings | method | runs | accuracy (%) | slack < 1 (%) | need morphing |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows.iter_rows(named=True):
        share = "-" if r["n_morphing"] is None else f"{r['n_morphing']} of {r['n_report']}"
        lines.append(
            f"| {r['protocol']} | {r['distribution']} | {_layout_name(r['layout'])} "
            f"| {int(r['runs'])} | {_mean_std(r, 'accuracy')} | {_mean_std(r, 'morphing')} "
            f"| {share} |"
        )
    return "\n".join(lines)


def _bin_label(lo: float, hi: float) -> str:
    return f"[{lo:g}, {hi:g})" if np.isfinite(hi) else f">= {lo:g}"


def difficulty_frame(
    runs: pl.DataFrame, kind: Literal["slack", "tightness"] = "slack"
) -> pl.DataFrame:
    """Accuracy per difficulty bin (pooled over repeats), per protocol, layout and training
    share: columns ``protocol``, ``distribution``, ``method``, ``layout``, ``bin``, ``lo``,
    ``hi``, ``correct`` and ``total`` (over repeats), ``openings`` (per repeat) and
    ``accuracy`` (null for empty bins).

    Example: see :func:`difficulty_table`.
    """
    edges = SLACK_EDGES if kind == "slack" else TIGHTNESS_EDGES
    keys = ["protocol", "distribution", "method", "layout", "train_fraction"]
    long = (
        with_run_defaults(runs)
        .select(*keys, "repeat", f"{kind}_correct", f"{kind}_total")
        .with_columns(pl.lit(list(range(len(edges) - 1))).alias("bin"))
        .explode(f"{kind}_correct", f"{kind}_total", "bin")
        .group_by([*keys, "bin"], maintain_order=True)
        .agg(
            pl.col(f"{kind}_correct").sum().alias("correct"),
            pl.col(f"{kind}_total").sum().alias("total"),
            pl.len().alias("runs"),
        )
    )
    return long.with_columns(
        pl.col("bin").map_elements(lambda i: edges[i], return_dtype=pl.Float64).alias("lo"),
        pl.col("bin").map_elements(lambda i: edges[i + 1], return_dtype=pl.Float64).alias("hi"),
        (pl.col("total") // pl.col("runs")).alias("openings"),
        (pl.col("correct") / pl.col("total")).fill_nan(None).alias("accuracy"),
    ).drop("runs")


def difficulty_table(
    runs: pl.DataFrame,
    kind: Literal["slack", "tightness"] = "slack",
    layout: str = "80-80-60-50",
) -> str:
    """Markdown: accuracy (%) per bin of ``kind`` (columns) for every protocol at ``layout``
    and its baselines (rows), full training sets; a row of opening counts per protocol.

    Example:
        >>> runs = pl.DataFrame({"protocol": ["p"], "layout": ["10"], "method": ["network"],
        ...     "distribution": ["tight"], "train_fraction": [1.0], "repeat": [0],
        ...     "slack_correct": [[0, 0, 0, 0, 0, 1, 2, 3, 0, 0]],
        ...     "slack_total": [[0, 0, 0, 0, 0, 2, 2, 3, 0, 0]]})
        >>> print(difficulty_table(runs, layout="10").splitlines()[3])
        | p | tight | [10] | - | - | - | - | - | 50.0 | 100.0 | 100.0 | - | - |
    """
    frame = difficulty_frame(runs, kind).filter(
        (pl.col("train_fraction") == 1.0)
        & ((pl.col("layout") == layout) | (pl.col("method") != "network"))
    )
    edges = SLACK_EDGES if kind == "slack" else TIGHTNESS_EDGES
    name = "h / w_nominal" if kind == "slack" else "h / w_tightest"
    head = [_bin_label(lo, hi) for lo, hi in zip(edges[:-1], edges[1:])]
    lines = [
        f"| protocol | openings | {name}: | " + " | ".join(head) + " |",
        "|---|---|---|" + "---|" * len(head),
    ]
    for (proto, dist), group in frame.group_by(["protocol", "distribution"], maintain_order=True):
        first = group.filter(pl.col("layout") == group["layout"][0]).sort("bin")
        lines.append(
            f"| {proto} | {dist} | openings per bin | "
            + " | ".join(str(int(v)) for v in first["openings"])
            + " |"
        )
        for (lay,), rows in group.group_by(["layout"], maintain_order=True):
            acc = rows.sort("bin")["accuracy"].to_list()
            lines.append(
                f"| {proto} | {dist} | {_layout_name(lay)} | "
                + " | ".join(_pct(v) for v in acc)
                + " |"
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
