"""Vectorised training of a layout's repeats against the plain loop over repeats, one run.

Same work both ways: the same data, layout, seeds, epochs and batches; the stacked model
trains all repeats with batched matmuls, the loop trains them one after another. The
script checks that both give the same weights (to float32 round-off), then prints both
times, the ratio, the arithmetic rate of each (GFLOP/s of the matmuls in the forward and
backward passes) beside this machine's dense-matmul peak measured in the same run, and the
ratio that vectorising could reach at most if the stacked run went at that peak.

    PYTHONPATH=. python bench/training.py --repeats 20 --epochs 5 --threads 2
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import tensegrity_rs as tr
from tensegrity_rs.openings import width
from tensegrity_rs.training import LAYOUTS, get_profile, train_layout


def synthetic_arrays(structure: tr.Structure, count: int, configs: int, seed: int) -> dict:
    """Openings labelled with random solved configurations (training cost does not depend
    on how the labels were chosen)."""
    rng = np.random.default_rng(seed)
    u = 0.25 + rng.uniform(-0.1, 0.1, (configs, 24))
    eq = tr.solve_equilibrium(structure, structure.full_rest_lengths(u))
    label = rng.integers(0, configs, count)
    a = rng.normal(size=(count, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    h = width(eq.positions[label], a, paired=True) * 1.02
    return {
        "directions": a,
        "widths": h,
        "rest_lengths": u[label],
        "positions": eq.positions[label],
        "sample_id": label,
    }


def matmul_flops(hidden: tuple[int, ...], n_in: int, n_out: int, train: int, val: int) -> float:
    """Matmul FLOPs of one epoch of one repeat: forward and backward (weight and input
    gradients) on the training split, then a forward pass over the validation split. The
    first layer's input gradient, which autograd skips, is counted too: an over-count of
    under 1% for the 80-wide layouts and 6% for [10], so the ceilings err low."""
    sizes = [n_in, *hidden, n_out]
    macs = sum(a * b for a, b in zip(sizes, sizes[1:], strict=False))
    return 2.0 * macs * (3 * train + val)


def matmul_peak() -> float:
    """GFLOP/s of a large float32 matmul on this machine: the rate no training step beats."""
    a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
    for _ in range(3):
        a @ b
    t0, count = time.perf_counter(), 10
    for _ in range(count):
        a @ b
    return 2 * 2048**3 * count / (time.perf_counter() - t0) / 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--openings", type=int, default=40_000)
    ap.add_argument("--configs", type=int, default=1_000)
    ap.add_argument("--layouts", default="all", help="comma-separated names, or all")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--head", default="regression", choices=["regression", "classification"])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    s = tr.six_bar()
    arrays = synthetic_arrays(s, args.openings, args.configs, 0)
    prof = get_profile("paper", epochs=args.epochs, repeats=args.repeats, head=args.head)
    layouts = list(LAYOUTS) if args.layouts == "all" else args.layouts.split(",")
    print(
        f"{args.repeats} repeats, {args.epochs} epochs, {args.openings} openings "
        f"(5/6 train), batch {prof.batch_size}, head {args.head}, "
        f"torch threads {torch.get_num_threads()}"
    )
    peak = matmul_peak()
    print(f"dense matmul peak (2048 x 2048, float32): {peak:.1f} GFLOP/s")
    print(
        f"{'layout':>16} {'loop s':>9} {'vectorised s':>13} {'ratio':>7} {'rel |dw|':>9} "
        f"{'loop GF/s':>10} {'vec GF/s':>9} {'ceiling':>8}"
    )
    total = {True: 0.0, False: 0.0}
    total_flops = 0.0
    for layout in layouts:
        times, nets = {}, {}
        for vectorise in (False, True):
            t0 = time.perf_counter()
            res = train_layout(s, arrays, layout, prof, vectorise=vectorise, device="cpu")
            times[vectorise] = time.perf_counter() - t0
            nets[vectorise] = [p.detach() for p in res.network.parameters()]
            total[vectorise] += times[vectorise]
        diff = max(
            float((p - q).abs().max() / q.abs().max())
            for p, q in zip(nets[True], nets[False], strict=True)
        )
        n_in, n_out = res.network.weights[0].shape[1], res.network.weights[-1].shape[2]
        n_train, n_val = len(res.split.train), len(res.split.validation)
        flops = (
            args.repeats * args.epochs * matmul_flops(LAYOUTS[layout], n_in, n_out, n_train, n_val)
        )
        total_flops += flops
        print(
            f"{layout:>16} {times[False]:9.2f} {times[True]:13.2f} "
            f"{times[False] / times[True]:7.2f} {diff:9.1e} {flops / times[False] / 1e9:10.1f} "
            f"{flops / times[True] / 1e9:9.1f} {times[False] / (flops / peak / 1e9):8.1f}",
            flush=True,
        )
    print(
        f"{'all':>16} {total[False]:9.2f} {total[True]:13.2f} "
        f"{total[False] / total[True]:7.2f} {'':>9} {total_flops / total[False] / 1e9:10.1f} "
        f"{total_flops / total[True] / 1e9:9.1f} {total[False] / (total_flops / peak / 1e9):8.1f}"
    )


if __name__ == "__main__":
    main()
