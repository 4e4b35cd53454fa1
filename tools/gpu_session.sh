#!/usr/bin/env bash
# One device call after the warp/mujoco wheels are in /tmp/site (../shared/tools/gpu-pack.sh --with-mujoco):
# the simulator benchmarks with their per-stage profile (tools/gpu_profile.sh, MuJoCo Warp beside), then a
# chunk of walk-policy training with its evaluation (tools/gpu_walk.sh). At most 8 files in $OUT:
# bench.jsonl, log and gpu_walk.sh's six. Usage: bash tools/gpu_session.sh [PPO_MINUTES]   (0: benches only)
set -u
minutes=${1:-5}
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
NO_TESTS=${NO_TESTS:-1} BENCHES=${BENCHES:-"physics --nworld 16384 --tree-parallel on --profile;contact --nworld 16384 --tree-parallel on --profile;physics --nworld 16384 --tree-parallel off --profile --no-baseline"} \
  bash tools/gpu_profile.sh
[ "$minutes" = 0 ] || bash tools/gpu_walk.sh "$minutes" | tail -3
