#!/usr/bin/env bash
# Every row of docs/predictor.md's result tables, on the datasets module's own data
# (pool of 20,000 six-bar equilibria, cables 0.25 +/- 0.1; 40,000 direct-fitting openings;
# seed 0), then the figures. Run from the repository root after `make install`:
#     bash docs/results/predictor/reproduce.sh [RESULTS_DIR]
# About 1 hour on 2 CPU cores. Each run's table is printed; every run's row lands in
# RESULTS_DIR/<label>/runs.parquet and is copied to docs/results/predictor/<label>.runs.parquet.
set -euo pipefail
out=${1:-runs/predictor-study}
py=${PYTHON:-.venv/bin/python}
train() { "$py" -m tensegrity_rs.cli train --no-progress --out "$out" "$@"; }

# Table 1 on the paper's protocol: unclipped labels, raw normal, regression, reported on
# validation; 100 of its 1500 epochs and 5 of its 20 repeats (CPU time), accuracy every 10.
train --clearance 0 --profile paper --set epochs=100 --set repeats=5 --set eval_every=10 \
    --layouts all --label paper-grid-100ep
# Our default protocol, unmodified (300 epochs, 5 repeats, early stopping on accuracy).
train --profile default --label default
# The paper's profile in full for its best layout, but 5 of its 20 repeats (CPU time).
train --clearance 0 --profile paper --set repeats=5 --set eval_every=50 --label paper-1500ep
# Overfitting against the training-set size, paper protocol, [80 80 60 50].
train --clearance 0 --profile paper --set epochs=100 --set repeats=3 --set eval_every=10 \
    --train-fractions 0.1,0.25,0.5,1.0 --label paper-fractions-100ep
# One change at a time, [80 80 60 50], 3 repeats, reported on a 10% test split.
train --clearance 0 --profile paper --set epochs=60 --set repeats=3 --set test_fraction=0.1 \
    --label reg-raw-c00
train --clearance 0 --profile paper --set epochs=60 --set repeats=3 --set test_fraction=0.1 \
    --set encoding=sign_invariant --label reg-sign-c00
train --profile paper --set epochs=60 --set repeats=3 --set test_fraction=0.1 \
    --set encoding=sign_invariant --label reg-sign-c03
train --profile default --set epochs=60 --set repeats=3 --set encoding=raw --label cls-raw-c03-60ep
train --profile default --set epochs=60 --set repeats=3 --label cls-sign-c03-60ep
train --profile default --set epochs=60 --set repeats=3 --set classes=200 --set refine=true \
    --label refine-200-c03-60ep
train --profile default --set epochs=100 --set repeats=3 --set target=fit_set --set patience=25 \
    --label fitset-sign-c03

for f in "$out"/*/runs.parquet; do
    cp "$f" "docs/results/predictor/$(basename "$(dirname "$f")").runs.parquet"
done
"$py" -m tensegrity_rs.plotting "$out" docs/figures
