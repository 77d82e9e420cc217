"""The predictor: vectorised training, encoding, checkpoints, FK-verified accuracy, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import tensegrity_rs as tr
from tensegrity_rs.evaluation import evaluate, fk_accuracy, history_frame, opening_widths, table1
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
    with pytest.raises(tr.TensegrityInputError, match="structure"):
        pred.check_structure(structure.with_actuated(np.arange(30) < 12))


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
    assert (out / "quick" / "runs.parquet").is_file()
    assert main(["evaluate", str(out / "models" / "quick-10"), "--arrays", str(data)]) == 0
    assert "FK-verified accuracy" in capsys.readouterr().out
    assert main([*args, "--layouts", "7-7", "--out", str(out)]) == 2
    assert "layout" in capsys.readouterr().err
