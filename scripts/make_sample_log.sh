#!/bin/sh
# Rebuild the bundled sample candump log gbe_filters/data/sample_drive.log.gz (dev-time only).
# 10 minutes of driving (6000 steps of 0.1 s) on the bundled gbe town network, default route,
# physics plant (paper baseline eq 5 + kinetic energy + 200 W noise), 15 C, 1000 kg, no wind, seed 0.
# The gzip header has time 0, so the same SUMO version gives the same bytes.
set -e
cd "$(dirname "$0")/.."
PYTHONPATH=. "${PYTHON:-python}" -m gbe_filters.replay sumo --plant physics --step 0.1 --steps 6000 --seed 0 \
    --can-log gbe_filters/data/sample_drive.log.gz --json
