#!/bin/bash
# Generate the learner's own data sets (baseline code), 5 updates each.
set -e
cd /work/speed
export OPENBLAS_NUM_THREADS=1
PY=/work/venvspeed/bin/python
$PY scripts/train.py --domain usv --trajectories 10 --updates 5 --seed 0 --out /tmp/hetdata/usv10
$PY scripts/train.py --domain point --trajectories 20 --updates 5 --seed 0 --out /tmp/hetdata/point20
$PY scripts/train.py --domain usv --trajectories 20 --updates 5 --seed 0 --out /tmp/hetdata/usv20
$PY scripts/train.py --domain auv --trajectories 5 --updates 5 --seed 0 --out /tmp/hetdata/auv5
