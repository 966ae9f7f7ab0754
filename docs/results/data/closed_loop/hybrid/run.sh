#!/usr/bin/env bash
# The hybrid study (docs/results/closed_loop.md, "What a perfect part of tti would buy"):
# tti with the truth put in for one kind of its errors, on the design seeds 0 and 1; about
# 12 min a run on one core (two side by side on the 2-core machine). From the repository
# root, with the venv active:
#   bash docs/results/data/closed_loop/hybrid/run.sh [RULES ...]
# (default: every rule set below). The tti runs without a rule are avoid_gate1_seed*.json
# one directory up (the same code's defaults, reproduced world for world).
set -euo pipefail
HERE=docs/results/data/closed_loop/hybrid
RULES=("$@")
[ ${#RULES[@]} -eq 0 ] && RULES=(ahead low ahead_nofalse,ring_nofalse ahead_nomiss,ring_nomiss)
for h in "${RULES[@]}"; do
  for seed in 0 1; do
    HYBRID="$h" python "$HERE/hybrid.py" avoid --worlds 50 --seed "$seed" --methods tti \
      --gate off --derotate --explain --quiet --json "$HERE/seed${seed}_${h//,/+}.json" \
      > /dev/null &
  done
  wait
done
