#!/usr/bin/env bash
# Rebuild every file in samples/ from scratch (deterministic: fixed seeds, fixed clip windows).
# Usage: bash samples/regenerate.sh [path/to/shared/datasets]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
datasets=${1:-$here/../../shared/datasets}

# 1. The paper's scenario, simulated: 3 anchors, one person walking a loop at ~1 m/s, 10 Hz, Table 1 errors.
uwb simulate -d "$here/sim" --seed 1 --duration 60 --force   # --force: replace the files of the last run
uwb simulate -d "$here/sim/calibration" --mode calibration --seed 2 --log-format both --force
rm "$here/sim/calibration/site.json" "$here/sim/calibration/errors.json"   # same site and errors as sim/
mv "$here/sim/calibration/truth.csv" "$here/sim/calibration/points-truth.csv"

# 2. A clip of the real LIAS-CUHKSZ planar dataset (MIT licence, copied beside it).
python3 "$here/clip_lias.py" "$datasets" "$here/lias"

# 3. The simulated walk as a ROS 2 bag (MCAP): sensor_msgs/Range per anchor topic (needs uwbcli[ros]).
python3 "$here/make_ros_bag.py" "$here/sim/walk.csv" "$here/ros/walk_ros2.mcap"
