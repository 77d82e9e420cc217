"""The predictor: vectorised training, encoding, checkpoints, FK-verified accuracy, errors."""

from __future__ import annotations

import json

import numpy as np
import polars as pl
import pytest
import torch

import tensegrity_rs as tr
from tensegrity_rs.evaluation import evaluate, fk_accuracy, history_frame, table1
from tensegrity_rs.predictor import Predictor, StackedMLP, encode
from tensegrity_rs.training import (
    LAYOUTS,
    check_arrays,
    get_layout,
    get_profile,
    make_codec,
    split_indices,
    train_layout,
)


def opening_widths(positions: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Independent numpy width of shape b along direction b (checks the Rust width)."""
    p = np.einsum("bnd,bd->bn", np.asarray(positions, float), np.asarray(directions, float))
    return p.max(axis=1) - p.min(axis=1)


@pytest.fixture(scope="module")
def structure() -> tr.Structure:
    return tr.six_bar()


@pytest.fixture(scope="module")
def arrays(structure: tr.Structure) -> dict[str, np.ndarray]:
    """240 openings labelled with one of 30 solved configurations (some fit, some do not)."""
    rng = np.random.default_rng(7)
    u = 0.25 + rng.uniform(-0.08, 0.08, (30, 24))
    eq = tr.solve_equilibrium(structure, structure.full_rest_lengths(u))
    assert eq.ok.all()
    label = rng.integers(0, 30, 240)
    a = rng.normal(size=(240, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    w = opening_widths(eq.positions[label], a)
    return {
        "directions": a,
        "widths": w * rng.uniform(0.95, 1.1, 240),
        "rest_lengths": u[label],
        "positions": eq.positions[label],
        "sample_id": label,
    }


def tiny(**kw):
    return get_profile("quick", epochs=3, repeats=3, batch_size=64, **kw)


@pytest.mark.parametrize(
    "settings",
    [
        {"head": "regression", "encoding": "raw", "early_stopping": "none", "eval_every": 0},
        {"head": "classification"},
        {"head": "classification", "classes": 8, "refine": True, "optimizer": "adam"},
        {"head": "classification", "target": "fit_set"},
    ],
)
def test_vectorised_training_equals_the_loop_over_repeats(structure, arrays, settings):
    prof = tiny(**settings)
    runs = [
        train_layout(structure, arrays, "20-20", prof, vectorise=v, dtype=torch.float64)
        for v in (True, False)
    ]
    for key in runs[0].history:
        np.testing.assert_allclose(
            runs[0].history[key], runs[1].history[key], rtol=1e-9, atol=1e-12, equal_nan=True
        )
    np.testing.assert_array_equal(runs[0].best_epoch, runs[1].best_epoch)
    for p, q in zip(runs[0].network.parameters(), runs[1].network.parameters(), strict=True):
        np.testing.assert_allclose(p.detach().numpy(), q.detach().numpy(), rtol=1e-9, atol=1e-12)
    # The repeats really differ (different seeds), so the comparison is not trivial.
    w = runs[0].network.weights[0].detach()
    assert not torch.allclose(w[0], w[1])


def test_stacked_network_matches_each_repeat_alone_and_in_chunks():
    # Each repeat of the stack is the plain dense ReLU net with its own weights, whether the
    # samples go through in one piece or in chunks.
    net = StackedMLP([3, 4, 5], 7, (20, 10), 6, torch.float64)
    x = torch.randn(3, 50, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        out = net(x)
        torch.testing.assert_close(net(x, chunk=16), out, rtol=1e-13, atol=1e-13)
        for r in range(3):
            h = x[r]
            for i, (w, b) in enumerate(zip(net.weights, net.biases)):
                h = h @ w[r] + b[r, 0]
                h = h.clamp(min=0) if i < 2 else h
            torch.testing.assert_close(out[r], h, rtol=1e-12, atol=1e-12)


def test_sign_invariant_encoding_gives_identical_predictions_for_a_and_minus_a(structure, arrays):
    a, h = arrays["directions"][:20], arrays["widths"][:20]
    f = encode(a, h, "sign_invariant")
    np.testing.assert_array_equal(f, encode(-a, h, "sign_invariant"))
    for encoding, same in (("sign_invariant", True), ("raw", False)):
        prof = tiny(encoding=encoding, head="regression", early_stopping="none", eval_every=0)
        pred = train_layout(structure, arrays, "20", prof).predictor(0)
        u1, r1 = pred.predict(a, h)
        u2, r2 = pred.predict(-a, h)
        assert (np.array_equal(u1, u2) and np.array_equal(r1, r2)) == same


def test_save_load_round_trip_gives_identical_predictions(structure, arrays, tmp_path):
    res = train_layout(structure, arrays, "10-10", tiny(classes=8, refine=True))
    pred = res.predictor()
    path = pred.save(tmp_path / "model")
    back = Predictor.load(path)
    a, h = arrays["directions"], arrays["widths"]
    for x, y in zip(pred.predict(a, h), back.predict(a, h), strict=True):
        np.testing.assert_array_equal(x, y)
    assert back.hidden == (10, 10) and back.head == "classification" and back.refine
    meta = json.loads((path / "metadata.json").read_text())
    assert meta["layout"] == [10, 10] and meta["profile"]["name"] == "quick"
    assert meta["structure"]["num_actuated"] == 24
    back.check_structure(structure)
    # The same structure, read back without a solve: nominal positions bit for bit.
    assert back.structure == structure and meta["structure"]["digest"] == structure.digest
    np.testing.assert_array_equal(back.structure.nominal_positions, structure.nominal_positions)
    # A single opening comes back unbatched.
    u, r = back.predict(a[0], h[0])
    assert u.shape == (24,) and r.shape == (12, 3)


def test_bad_checkpoints_and_other_structures_raise(structure, arrays, tmp_path):
    pred = train_layout(structure, arrays, "10", tiny()).predictor()
    with pytest.raises(tr.TensegrityInputError, match="does not exist"):
        Predictor.load(tmp_path / "nowhere")
    path = pred.save(tmp_path / "model")
    (path / "weights.pt").write_bytes(b"not a torch file")
    with pytest.raises(tr.TensegrityInputError, match="weights"):
        Predictor.load(path)
    path = pred.save(tmp_path / "model2")
    (path / "metadata.json").write_text("{")
    with pytest.raises(tr.TensegrityInputError, match="metadata"):
        Predictor.load(path)
    with pytest.raises(tr.TensegrityInputError, match="structure"):
        pred.check_structure(tr.prism(3))
    with pytest.raises(tr.TensegrityInputError, match="its actuated differs"):
        pred.check_structure(structure.with_actuated(np.arange(30) < 12))
    # Not a structure at all: was an AttributeError.
    with pytest.raises(
        tr.TensegrityInputError, match="structure: must be a tensegrity_rs.Structure"
    ):
        pred.check_structure(5)
    # A tampered nominal or model in the metadata is refused, naming the file.
    for part, edit in (("nominal_positions", 0.01), ("stiffness", 1e-9)):
        path = pred.save(tmp_path / f"tampered-{part}")
        meta = json.loads((path / "metadata.json").read_text())
        meta["structure"][part][0] = np.add(meta["structure"][part][0], edit).tolist()
        (path / "metadata.json").write_text(json.dumps(meta))
        with pytest.raises(tr.TensegrityInputError, match="metadata.json"):
            Predictor.load(path)


def test_standardisation_uses_the_training_split_only(structure, arrays):
    prof = get_profile("default")
    data = check_arrays(arrays, structure)
    split = split_indices(len(data["widths"]), prof)
    assert len(set(split.train) & set(split.validation)) == 0 and len(split.test) > 0
    codec, _, ys, _ = make_codec(data, split, prof)
    y = np.column_stack([data["rest_lengths"], data["positions"].reshape(len(ys), -1)])
    np.testing.assert_allclose(codec.out_mean, y[split.train].mean(0))
    np.testing.assert_allclose(ys[split.train].mean(0), 0, atol=1e-12)
    # Changing the validation and test labels leaves the statistics alone.
    changed = dict(data)
    held = np.concatenate([split.validation, split.test])
    changed["rest_lengths"] = data["rest_lengths"].copy()
    changed["rest_lengths"][held] += 1.0
    codec2 = make_codec(changed, split, prof)[0]
    np.testing.assert_array_equal(codec.out_mean, codec2.out_mean)
    np.testing.assert_array_equal(codec.out_std, codec2.out_std)


def test_fk_accuracy_of_perfect_and_wrong_predictors(structure, arrays):
    a, h, u = arrays["directions"], arrays["widths"], arrays["rest_lengths"]
    fits = opening_widths(arrays["positions"], a) <= h
    assert 0.2 < fits.mean() < 0.95  # both kinds are present
    perfect = fk_accuracy(structure, u[None], a, h)
    assert perfect[0] == pytest.approx(fits.mean(), abs=1e-12)
    # Deliberately wrong: for every opening, the configuration widest along its normal.
    ids, first = np.unique(arrays["sample_id"], return_index=True)
    shapes = arrays["positions"][first]
    widths = np.stack([opening_widths(np.broadcast_to(p, (len(a), 12, 3)), a) for p in shapes])
    wrong = fk_accuracy(structure, u[first][widths.argmax(0)][None], a, h)
    assert wrong[0] < perfect[0] - 0.1


def test_evaluation_table_and_history(structure, arrays):
    res = train_layout(structure, arrays, "10", tiny())
    runs = evaluate([res], arrays)
    assert runs.height == 3 and set(runs["layout"]) == {"10"}
    assert ((runs["accuracy"] >= 0) & (runs["accuracy"] <= 1)).all()
    assert "| quick | [10] |" in table1(runs)
    # A classifier returns real label configurations: some predictions equal the label.
    assert runs["label_agreement"].max() > 0
    hist = history_frame([res])
    assert hist.height == 3 * res.history["val_mse"].shape[1]


def test_bad_inputs_raise_named_errors(structure, arrays):
    pred = train_layout(structure, arrays, "10", tiny()).predictor()
    with pytest.raises(tr.TensegrityInputError, match="directions"):
        pred.predict([[0.0, 0.0, 0.0]], [0.4])
    with pytest.raises(tr.TensegrityInputError, match="widths"):
        pred.predict([[0.0, 0.0, 1.0]], [0.0])
    with pytest.raises(tr.TensegrityInputError, match="widths"):
        pred.predict([[0.0, 0.0, 1.0]], [-1.0])
    with pytest.raises(tr.TensegrityInputError, match="layout"):
        get_layout("[7 7]")
    with pytest.raises(tr.TensegrityInputError, match="profile"):
        get_profile("fast")
    with pytest.raises(tr.TensegrityInputError, match="learning_rate"):
        get_profile("paper", learning_rate=-1.0)
    with pytest.raises(tr.TensegrityInputError, match="another|not from this structure"):
        train_layout(tr.prism(3), arrays, "10", tiny())
    assert len(LAYOUTS) == 16


def test_cli_train_and_evaluate(arrays, tmp_path, capsys):
    from tensegrity_rs.cli import main

    data = tmp_path / "arrays.npz"
    np.savez(data, **arrays)
    out = tmp_path / "runs"
    args = ["train", "--arrays", str(data), "--profile", "quick", "--set", "epochs=2"]
    assert main([*args, "--layouts", "10,20-20", "--out", str(out), "--no-progress"]) == 0
    table = capsys.readouterr().out
    assert "| quick | [10] |" in table and "| quick | [20 20] |" in table
    assert "| quick | baseline: nearest |" in table and "min of training" in table
    runs = pl.read_parquet(out / "quick" / "runs.parquet")
    assert runs.filter(pl.col("method") == "network").height == 2 * 2  # 2 layouts x 2 repeats
    assert sorted(runs.filter(pl.col("method") != "network")["layout"]) == [
        "label",
        "nearest",
        "nominal",
    ]
    assert main([*args, "--device", "tpu", "--out", str(out)]) == 2
    assert "device" in capsys.readouterr().err
    model = str(out / "models" / "quick-10")
    assert main(["evaluate", model, "--arrays", str(data), "--structure", "six-bar"]) == 0
    assert "FK-verified accuracy" in capsys.readouterr().out
    # A predictor, a dataset and a course of different structures are not mixed; arrays
    # carry no structure, so shapes that are not its equilibria give it away.
    six = tr.six_bar()
    cables_stiffer = np.where(six.is_rod, 1.0, 1.5) * six.stiffness
    stiffer = tr.Structure(six.members, six.is_rod, cables_stiffer, six.rest_lengths,
                           six.nominal_positions, six.actuated)  # fmt: skip
    variant = stiffer.write(tmp_path / "variant.json")
    for argv in (
        ["evaluate", model, "--arrays", str(data), "--structure", "prism:4"],
        [*args, "--structure", "prism:4", "--out", str(tmp_path / "prism")],
        [*args, "--structure", str(variant), "--out", str(tmp_path / "prism")],
        ["course", "--structure", "prism:4", "--predictor", model, "--out", str(tmp_path / "c")],
    ):
        assert main(argv) == 2, argv
        assert "structure" in capsys.readouterr().err, argv
    assert not (tmp_path / "prism").exists() and not (tmp_path / "c").exists()
    assert main([*args, "--layouts", "7-7", "--out", str(out)]) == 2
    assert "layout" in capsys.readouterr().err


def test_baselines_are_what_they_claim(structure, arrays):
    """Nominal passes exactly the openings with slack >= 1; the label baseline exactly the
    openings whose label fits (the labels are FK solutions from nominal); every row's bin
    counts add up to its accuracy and its slack < 1 accuracy is the subset's."""
    from tensegrity_rs.evaluation import baseline_runs, difficulty

    res = train_layout(structure, arrays, "10", tiny())
    idx = res.split.report
    a, h = arrays["directions"][idx], arrays["widths"][idx]
    base = {r["method"]: r for r in baseline_runs(res, arrays).iter_rows(named=True)}
    assert set(base) == {"nominal", "nearest", "label"}
    nominal_width = opening_widths(np.broadcast_to(structure.nominal_positions, (len(h), 12, 3)), a)
    slack = difficulty(structure, a, h)["slack"]
    np.testing.assert_allclose(slack, h / nominal_width)
    assert base["nominal"]["accuracy"] == pytest.approx(np.mean(slack >= 1))
    assert base["nominal"]["accuracy_morphing"] == 0.0
    label_fits = opening_widths(arrays["positions"][idx], a) <= h
    assert base["label"]["accuracy"] == pytest.approx(label_fits.mean())
    assert base["label"]["accuracy_morphing"] == pytest.approx(label_fits[slack < 1].mean())
    assert base["label"]["mse"] == 0.0 and base["label"]["label_agreement"] == 1.0
    for row in [*base.values(), *evaluate([res], arrays).iter_rows(named=True)]:
        assert sum(row["slack_total"]) == row["n_report"] == len(h)
        assert sum(row["slack_correct"]) == pytest.approx(row["accuracy"] * len(h))
        assert row["n_morphing"] == int((slack < 1).sum())


def test_nearest_neighbour_finds_a_training_duplicate_of_either_sign(arrays):
    from tensegrity_rs.evaluation import nearest_openings

    a, h = arrays["directions"].copy(), arrays["widths"].copy()
    train, query = np.arange(0, 200), np.arange(200, 240)
    a[query], h[query] = -a[query - 200], h[query - 200]  # the same openings, normals flipped
    np.testing.assert_array_equal(nearest_openings(a, h, train, query), query - 200)


def test_tables_carry_baselines_and_difficulty(structure, arrays):
    from tensegrity_rs.evaluation import (
        SLACK_EDGES,
        baseline_runs,
        difficulty_frame,
        difficulty_table,
        headline_table,
    )

    res = train_layout(structure, arrays, "10", tiny())
    runs = pl.concat([evaluate([res], arrays, "p"), baseline_runs(res, arrays, "p")])
    text = table1(runs)
    assert "| p | [10] |" in text and "| p | baseline: nominal |" in text
    assert "baseline: label" in headline_table(runs, "10")
    frame = difficulty_frame(runs, "slack")
    assert frame.height == 4 * (len(SLACK_EDGES) - 1)  # network + 3 baselines
    net = frame.filter(pl.col("method") == "network").sort("bin")
    mine = runs.filter(pl.col("method") == "network")
    correct = np.sum(mine["slack_correct"].to_list(), axis=0)
    total = np.sum(mine["slack_total"].to_list(), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        np.testing.assert_allclose(
            net["accuracy"].fill_null(np.nan).to_numpy(), correct / total, equal_nan=True
        )
    assert "h / w_nominal" in difficulty_table(runs, "slack", "10")


def test_device_selection_and_no_host_device_mix_ups(structure, arrays):
    """The CUDA path as far as a CPU-only machine can test it: the device is checked up
    front, and every tensor training creates names its device (with torch's default device
    set to "meta", a tensor made without one would be on meta and fail when mixed)."""
    from tensegrity_rs.training import estimate_seconds, resolve_device

    assert resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(tr.TensegrityInputError, match="device"):
        resolve_device("tpu")
    with pytest.raises(tr.TensegrityInputError, match="device"):
        resolve_device("not a device")
    if not torch.cuda.is_available():
        with pytest.raises(tr.TensegrityInputError, match="device: 'cuda'"):
            resolve_device("cuda")
        with pytest.raises(tr.TensegrityInputError, match="device"):
            train_layout(structure, arrays, "10", tiny(), device="cuda")
    reference = train_layout(structure, arrays, "10", tiny(), device="cpu")
    torch.set_default_device("meta")
    try:
        for settings in ({}, {"head": "regression"}, {"target": "fit_set"}):
            res = train_layout(structure, arrays, "10", tiny(**settings), device="cpu")
            assert next(res.network.parameters()).device.type == "cpu"
        assert estimate_seconds(structure, arrays, ["10"], tiny(), device="cpu")["10"] > 0
        again = train_layout(structure, arrays, "10", tiny(), device="cpu")
    finally:
        torch.set_default_device("cpu")
    for p, q in zip(reference.network.parameters(), again.network.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)  # same seeds, same weights


def test_load_refuses_nan_weights_and_unknown_versions(structure, arrays, tmp_path):
    path = train_layout(structure, arrays, "10", tiny()).predictor().save(tmp_path / "m")
    assert Predictor.load(path).hidden == (10,)
    meta = json.loads((path / "metadata.json").read_text())
    meta["checkpoint_version"] = 99
    (path / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(tr.TensegrityInputError, match="checkpoint_version 99"):
        Predictor.load(path)
    meta["checkpoint_version"] = 1
    (path / "metadata.json").write_text(json.dumps(meta))
    state = torch.load(path / "weights.pt", weights_only=True)
    state["network.weights.0"][0, 0, 0] = float("nan")
    torch.save(state, path / "weights.pt")
    with pytest.raises(tr.TensegrityInputError, match="non-finite"):
        Predictor.load(path)


def test_cli_train_on_the_authors_openings(tmp_path, capsys):
    """Generated data: the distribution reaches the results, the tightness bins are filled
    (every opening fits some pool configuration: h / w_tightest >= 1), and bad options are
    one-line errors."""
    from tensegrity_rs.cli import main

    out = tmp_path / "runs"
    data = ["--pool-size", "200", "--openings", "400", "--spread", "0.05", "--no-progress"]
    args = ["train", *data, "--distribution", "authors", "--profile", "quick"]
    assert main([*args, "--set", "epochs=2", "--layouts", "10", "--out", str(out)]) == 0
    runs = pl.read_parquet(out / "quick" / "runs.parquet")
    assert set(runs["distribution"]) == {"authors"}
    totals = np.array(runs["tightness_total"].to_list())
    assert (totals.sum(axis=1) == runs["n_report"].to_numpy()).all()
    assert (totals[:, 0] == 0).all()  # nothing narrower than the tightest pool width
    assert "| quick | authors |" in capsys.readouterr().out
    assert main([*args[:-4], "--distribution", "wide", "--out", str(out)]) == 2
    assert "distribution" in capsys.readouterr().err
    assert main([*args, "--width-range", "1,0.5", "--out", str(out)]) == 2
    assert "width_range" in capsys.readouterr().err
