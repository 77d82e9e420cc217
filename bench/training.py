"""Vectorised training of a layout's repeats against the plain loop over repeats, one run.

Same work both ways: the same data, layout, seeds, epochs and batches; the stacked model
trains all repeats with batched matmuls, the loop trains them one after another. The
script checks that both give the same weights, then prints both times and the ratio.

    PYTHONPATH=. python bench/training.py --repeats 20 --epochs 5 --threads 2
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import tensegrity_rs as tr
from tensegrity_rs.evaluation import opening_widths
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
    h = opening_widths(eq.positions[label], a) * 1.02
    return {
        "directions": a,
        "widths": h,
        "rest_lengths": u[label],
        "positions": eq.positions[label],
        "sample_id": label,
    }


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
    print(f"{'layout':>16} {'loop s':>9} {'vectorised s':>13} {'ratio':>7} {'max |dw|':>9}")
    total = {True: 0.0, False: 0.0}
    for layout in layouts:
        times, nets = {}, {}
        for vectorise in (False, True):
            t0 = time.perf_counter()
            res = train_layout(s, arrays, layout, prof, vectorise=vectorise, device="cpu")
            times[vectorise] = time.perf_counter() - t0
            nets[vectorise] = [p.detach() for p in res.network.parameters()]
            total[vectorise] += times[vectorise]
        diff = max(float((p - q).abs().max()) for p, q in zip(nets[True], nets[False], strict=True))
        print(
            f"{layout:>16} {times[False]:9.2f} {times[True]:13.2f} "
            f"{times[False] / times[True]:7.2f} {diff:9.1e}",
            flush=True,
        )
    print(f"{'all':>16} {total[False]:9.2f} {total[True]:13.2f} {total[False] / total[True]:7.2f}")


if __name__ == "__main__":
    main()
