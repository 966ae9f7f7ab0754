#!/usr/bin/env bash
# The degraded-oracle study (docs/results/closed_loop.md, "What each imperfection costs the
# oracle"): oracle_lateral with tti's imperfections put back one by one, on the design
# seeds 0 and 1; about 25 s a run. From the repository root, with the venv active:
#   bash docs/results/data/closed_loop/degraded_oracle/run.sh
set -euo pipefail
HERE=docs/results/data/closed_loop/degraded_oracle
for seed in 0 1; do
  for d in none lag noise long short noahead blindlow lag,noise lag,noise,noahead \
           lag,noise,noahead,blindlow; do
    DEGRADE=$([ "$d" = none ] && echo "" || echo "$d") python "$HERE/degraded_oracle.py" avoid \
      --worlds 50 --seed "$seed" --methods oracle_lateral --gate off --quiet \
      --json "$HERE/seed${seed}_${d//,/+}.json" > /dev/null
  done
done
