"""The numbers of docs/mujoco.md: settling against our equilibria, and the fastest actuation
speed that passes the two demo scenes (nominal proposals, repaired and certified) and the
slots scene from pool proposals (whose fast morphs slacken cables), for both cable laws
and three damping ratios. About a minute on 2 cores.

Run: python docs/results/mujoco/reproduce.py > docs/results/mujoco/results.md
"""

from __future__ import annotations

import time

import numpy as np

import tensegrity_rs as tr
from tensegrity_rs import mujoco as tm
from tensegrity_rs.course import preset_course, random_course, run_course
from tensegrity_rs.morphing import pool_proposer


def main() -> None:
    robot = tr.six_bar()
    print(f"MuJoCo {tm._mujoco().__version__}; time scales: {tm.time_scales(robot)}\n")
    rest = robot.full_rest_lengths(np.random.default_rng(0).uniform(0.2, 0.3, (300, 24)))
    ours = tr.solve_equilibrium(robot, rest)
    print("| cables | rest-length vectors | time constants | largest pairwise error | s |")
    print("|---|---|---|---|---|")
    for cables in ("linear", "tension_only"):
        for spans in (30, 60):
            t0 = time.perf_counter()
            theirs = tm.settle(robot, rest, time_constants=spans, cables=cables)
            error = np.abs(tm.pairwise_distances(theirs) - tm.pairwise_distances(ours.positions))
            print(f"| {cables} | {len(rest)} ({ours.ok.mean():.0%} of ours converged and "
                  f"stable) | {spans} | {error.max():.1e} | {time.perf_counter() - t0:.1f} |")
    print()
    print("| course | cables | damping ratio | fastest passing speed | first failing | "
          "replays | failing openings at that speed | largest deviation at the passing "
          "speed | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    search = dict(slowest=0.01, factor=4.0, fastest=41.0, refine=2)
    pool = tr.generate_pool(robot, 2000, spread=0.1, seed=0, progress=False)
    scenes = [("slots", preset_course(robot, "slots"), None),
              ("random-0", random_course(robot, 6, 0), None),
              ("slots, pool proposals", preset_course(robot, "slots"), pool_proposer(pool))]
    for name, course, proposer in scenes:
        result = run_course(robot, course, proposer)
        assert result.passed
        for cables in ("linear", "tension_only"):
            for zeta in (1.0, 0.3, 0.1):
                t0 = time.perf_counter()
                found = tm.fastest_speed(result, cables=cables, damping_ratio=zeta, **search)
                failing = "none up to 41" if found.failing is None else f"{found.failing:.3g}"
                bad = [] if found.failure is None else [
                    f"{o.index} ({o.contacts} contacts, end error {o.end_error:.1e}"
                    f"{', a cable pushed' if o.pushed else ''})"
                    for o in found.failure.openings if not o.passed]
                at = found.replay.openings if found.replay is not None else []
                slack = any(o.slack for o in at)
                deviation = max((o.deviation for o in at), default=float("nan"))
                print(f"| {name} | {cables} | {zeta:g} | {found.passing:.3g} | {failing} "
                      f"| {len(found.tried)} | {', '.join(bad) or '-'}"
                      f"{' (slack at passing)' if slack else ''} | {deviation:.2g} "
                      f"| {time.perf_counter() - t0:.0f} |")

    print()
    print("Orientation not held (a free robot turns as its shape changes), slots:")
    print()
    print("| speed | end error per opening |")
    print("|---|---|")
    result = run_course(robot, preset_course(robot, "slots"))
    for speed in (0.05, 41.0):
        replay = tm.replay_course(result, speed, hold_orientation=False)
        print(f"| {speed:g} | {', '.join(f'{o.end_error:.2g}' for o in replay.openings)} |")


if __name__ == "__main__":
    main()
