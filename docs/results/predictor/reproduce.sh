#!/usr/bin/env bash
# Every number of docs/predictor.md's result tables, then the figures. Two opening
# distributions, each with its own pool, 20,000 labelled openings, seed 0:
#   authors: the paper authors' way (their public MATLAB code): a pool of 1,000 six-bar
#            equilibria with cables 0.25 +/- 0.05 (their published pool), normals uniform
#            on the sphere, widths uniform in [0.05, 1.05], an opening kept only when a
#            pool configuration fits it;
#   tight:   ours: a pool of 20,000 with cables 0.25 +/- 0.1, widths uniform between the
#            narrowest pool width along the normal and the nominal width.
# Run from the repository root after `make install`:
#     bash docs/results/predictor/reproduce.sh [RESULTS_DIR]
# About 1 hour on 2 CPU cores. Each run prints its estimate, then its table (networks
# and the always-nominal, nearest-neighbour and label baselines); every run's rows land in
# RESULTS_DIR/<label>/runs.parquet and are copied to docs/results/predictor/<label>.runs.parquet.
# On a GPU, the paper's full grid (16 layouts x 20 repeats x 1500 epochs) is one command:
#     tensegrity train --device cuda --profile paper --clearance 0 --layouts all \
#         --distribution authors --pool-size 1000 --spread 0.05 --openings 20000 \
#         --set eval_every=50 --label paper-authors-full
set -euo pipefail
out=${1:-runs/predictor-study}
py=${PYTHON:-.venv/bin/python}
train() { "$py" -m tensegrity_rs.cli train --no-progress --out "$out" --openings 20000 "$@"; }
authors=(--distribution authors --pool-size 1000 --spread 0.05)
tight=(--distribution tight --pool-size 20000 --spread 0.1)

for dist in authors tight; do
    if [ "$dist" = authors ]; then data=("${authors[@]}"); else data=("${tight[@]}"); fi
    # Table 1 on the paper's protocol: unclipped labels, raw normal, regression, reported on
    # validation; 100 of its 1500 epochs and 5 of its 20 repeats (CPU time), accuracy every 10.
    train "${data[@]}" --clearance 0 --profile paper --set epochs=100 --set repeats=5 \
        --set eval_every=10 --layouts all --label "paper-grid-100ep-$dist"
    # The paper's protocol in full for its best layout [80 80 60 50], 5 of its 20 repeats,
    # on the authors' openings only, the comparison with the paper's 92.3% (CPU time).
    if [ "$dist" = authors ]; then
        train "${data[@]}" --clearance 0 --profile paper --set repeats=5 --set eval_every=50 \
            --label "paper-1500ep-$dist"
    fi
    # Our default protocol, unmodified (3% clearance labels, sign-invariant input, one class
    # per label configuration, early stopping on FK-verified validation accuracy, test split).
    train "${data[@]}" --profile default --label "default-$dist"
done

for f in "$out"/*/runs.parquet; do
    cp "$f" "docs/results/predictor/$(basename "$(dirname "$f")").runs.parquet"
done
headline=paper-grid-100ep-authors,paper-1500ep-authors,default-authors
headline+=,paper-grid-100ep-tight,default-tight
"$py" -m tensegrity_rs.plotting "$out" docs/figures "$headline"
