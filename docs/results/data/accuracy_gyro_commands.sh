#!/bin/sh
# docs/accuracy.md, "With a gyro": held-out per-frame accuracy with a simulated cheap gyro's
# heading against the exact heading (posts layouts 4 and 5, the hall; the processor's defaults).
set -e
ttimpact accuracy --rotation gyro --methods tti --worlds posts,hall --seeds 4,5 --json docs/results/data/accuracy_heldout_gyro.json
ttimpact accuracy --derotate --methods tti --worlds posts,hall --seeds 4,5 --json docs/results/data/accuracy_heldout_heading.json
ttimpact accuracy --rotation gyro --methods tti --worlds posts,hall --seeds 4,5 --gyro-noise 0 --json docs/results/data/accuracy_heldout_gyro_bias_only.json
ttimpact accuracy --rotation gyro --methods tti --worlds posts,hall --seeds 4,5 --gyro-bias 0 --json docs/results/data/accuracy_heldout_gyro_noise_only.json
ttimpact accuracy --rotation gyro --methods tti --worlds posts,hall --seeds 4,5 --gyro-noise 0.001 --json docs/results/data/accuracy_heldout_gyro_noise0.001.json
# the default run (posts 0-2, corridor, hall; fit drives included)
ttimpact accuracy --rotation gyro --methods tti --json docs/results/data/accuracy_default_gyro.json
