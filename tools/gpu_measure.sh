#!/usr/bin/env bash
# One device call of measurements after the warp/mujoco wheels are in /tmp/site (../shared/tools/gpu-pack.sh
# --with-mujoco). Two parts, each sized to fit one 10-minute call after tools/gpu_walk.sh warmed the kernel cache:
#   bash tools/gpu_measure.sh sim    the simulator benchmarks (humanoid standing; humanoid + 4 boxes) at 16384
#                                    worlds with their per-stage profile, MuJoCo Warp beside, then the CUDA tests
#                                    of the step and of contact physics (~5-8 min on a warm cache). Writes $OUT/bench.jsonl, $OUT/sim.log.
#   bash tools/gpu_measure.sh loop   the training-loop benchmark at 16384 worlds (tools/gpu_train_bench.sh), the
#                                    diffusion sampler timing with and without its CUDA graph, and the diffusion
#                                    CUDA tests (~8 min on a fresh machine). Writes $OUT/train_bench.jsonl, $OUT/diffusion_bench.jsonl,
#                                    $OUT/loop.log.
# Each prints one JSON line per measurement; compare only numbers from the same card.
set -u
: "${OUT:?set OUT to the output folder}"
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=${WARP_CACHE_PATH:-/tmp/warp_cache}
nvidia-smi --query-gpu=name,clocks.max.sm,memory.total --format=csv,noheader
case ${1:-sim} in
  sim)
    log=$OUT/sim.log
    first=240
    # NWORLDS="1024 4096 16384": issue 2's table of world counts (each size ~30 s more; default the 16384 alone)
    for nworld in ${NWORLDS:-16384}; do
      for bench in physics contact; do
        timeout $first python3 -m warp_boxloco.bench $bench --nworld $nworld --tree-parallel on \
          --factor branch --profile --device cuda --json 2>>"$log" | tee -a "$log" | grep '^{' | tail -1 | tee -a "$OUT/bench.jsonl"
        first=150
      done
    done
    [ "${TESTS:-1}" = 1 ] || exit 0
    # the step against MuJoCo and against its per-world path, then the contact physics (rest heights and sliding
    # against MuJoCo, stacks, grasps, projectiles, the standing statue, the slopes): native loops that run in a
    # CUDA-only form are checked by these alone (pyproject's -q once: the summary line stays)
    timeout 300 python3 -m pytest tests/warp_boxloco/test_dynamics_oracle.py tests/warp_boxloco/test_tree_parallel.py \
      tests/warp_boxloco/test_parallel_solver.py tests/warp_boxloco/test_objects.py \
      tests/warp_boxloco/test_physics_verification.py --device cuda -p no:cacheprovider >>"$log" 2>&1
    echo "{\"sim_cuda_tests_rc\": $?, \"summary\": \"$(grep -E '[0-9]+ (passed|failed)' "$log" | tail -1)\"}"
    ;;
  loop)
    log=$OUT/loop.log
    # a fresh machine compiles the training kernels first (~2 min): 170 s was too short for 16384 worlds
    SIZES=${SIZES:-16384:16} LIMIT=${LIMIT:-330} bash tools/gpu_train_bench.sh >/dev/null
    cat "$OUT/train_bench.log" >> "$log" && rm -f "$OUT/train_bench.log"
    cat "$OUT/train_bench.jsonl"
    [ "${DIFFUSION:-1}" = 1 ] || exit 0
    for flag in "" --no-sampler-graph; do
      timeout 120 python3 -m training.diffusion.bench --checkpoint training/diffusion/checkpoints/diffusion.pt \
        --device cuda --repeats 9 $flag 2>>"$log" | grep '^{' | tail -1 | tee -a "$OUT/diffusion_bench.jsonl"
    done
    timeout 120 python3 -m pytest tests/training/diffusion/test_diffusion_longform.py \
      tests/training/diffusion/test_diffusion_footlock.py -k cuda -q -p no:cacheprovider >>"$log" 2>&1
    echo "{\"diffusion_cuda_tests_rc\": $?, \"summary\": \"$(grep -E '[0-9]+ (passed|failed)' "$log" | tail -1)\"}"
    ;;
  *) echo "usage: bash tools/gpu_measure.sh sim|loop" >&2; exit 2 ;;
esac
