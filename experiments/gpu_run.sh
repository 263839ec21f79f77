#!/usr/bin/env bash
# The prepared GPU run of the full-size GPPNs (``--preset gpu``: 64 hidden channels on 64x64
# maps; the paper's 150 on 28x28 maps under the paper's movement model, setup 28g), for a
# session that is lent a GPU machine for one command of at most 10 minutes. Each model trains
# for a fixed time budget (its epochs are sized by a timed probe of its train step), is rolled
# out on 1000 new maps per family, and its printed table, log and best model (a tarball) land
# in $OUT.
#
#   OUT=runs/gpu_run bash experiments/gpu_run.sh                  # on the GPU machine (~8 min)
#   OUT=/tmp/gpu_smoke PYTHON=.venv/bin/python EXTRA=--quick B64=5 B28=5 N_TEST=16 bash experiments/gpu_run.sh   # CPU smoke run
#
# Budgets (seconds of training): B64 (default 240), B28 (default 120). It needs jax, flax,
# optax, orbax-checkpoint, numpy, matplotlib and pandas (not ompl) and runs from the checkout
# without installing it.
set -uo pipefail
OUT=${OUT:-runs/gpu_run}
B64=${B64:-240}
B28=${B28:-120}
N_TEST=${N_TEST:-1000}
EXTRA=${EXTRA:-}
PY=${PYTHON:-python3}
WORK=${WORK:-runs/gpu_run_work}
mkdir -p "$OUT" "$WORK"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
log="$OUT/log.txt"
"$PY" -c "import jax; print('devices', jax.devices())" 2>&1 | tee "$log"
status=0
for run in "64 $B64" "28g $B28"; do
    set -- $run
    # the progress bar redraws with carriage returns: keep only the finished lines
    "$PY" experiments/train_vin_gppn.py --preset gpu --setups "$1" --models gppn --n-train 1000 --n-test "$N_TEST" \
        --time-budget "$2" --workdir "$WORK" $EXTRA 2>&1 | tr '\r' '\n' | grep -v '^\[' | tee -a "$log"
    rc=${PIPESTATUS[0]}
    [ "$rc" -eq 0 ] || { echo "setup $1 failed with exit status $rc" | tee -a "$log"; status=1; continue; }
    tar czf "$OUT/gppn_$1.tgz" -C "$WORK" "$1_gppn/best" "$1_gppn/heldout.json" "$1_gppn/results.json" "$1_gppn/train.log" \
        "$1_gppn/curves.png"
done
exit $status
