#!/usr/bin/env bash
# Before a device call that carries .gpucache: does it hold this tree's kernel modules? Warp names each compiled
# module by the hash of its source; a cache built before the last change to kernels/ misses, and the lent machine
# then compiles kernels.pipeline for ~3 minutes of device time (session 13). Prints one line per module and exits 1
# on a miss (rebuild with: bash tools/gpu_aot.sh).   Usage: bash tools/gpu_cache_check.sh [CACHE_DIR]
# BLOCK_DIM=N: the modules' variants for launches of N threads a block (SimOptions.block_dim) instead.
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE=${1:-$PWD/.gpucache} PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} python3 - <<'PYEOF'
import importlib, os, pathlib, sys
import warp as wp
wp.config.quiet = True
wp.init()
cache = pathlib.Path(os.environ["CACHE"]) / wp.config.version
missing = 0
for path in sorted(pathlib.Path("kernels").glob("*.py")):
    if "@wp.kernel" not in path.read_text():
        continue
    name = f"kernels.{path.stem}"
    importlib.import_module(name)
    module = wp.get_module(name)
    block = int(os.environ.get("BLOCK_DIM", "0"))
    if block > 0:  # the variant of tools/gpu_aot.sh's BLOCK_DIM=N
        from warp_boxloco.physics import module_block_dim
        digest = module.get_module_hash(module_block_dim(module, block)).hex()[:7]
    else:
        digest = module.hash_module().hex()[:7]
    found = (cache / f"wp_kernels.{path.stem}_{digest}").is_dir()
    missing += not found
    print(f"{name} {digest}: {'cached' if found else 'MISSING'}")
sys.exit(1 if missing else 0)
PYEOF
