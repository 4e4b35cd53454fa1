#!/usr/bin/env bash
# Packs warp-lang 1.19.0 for the GPU machine in fewer device calls than ../shared/tools/gpu-pack.sh: only Warp
# (training, the CUDA tests and tools/gpu_ab.sh need no MuJoCo; the MuJoCo Warp baseline of `bench physics`
# does: pack with gpu-pack.sh --with-mujoco for that), its wheel's files less examples/ and tests/, as one
# tar.xz (98.5 MB against the wheel's 149.3 MB), cut into three parts that fill a call beside the tracked tree
# and a small fourth that rides along with the first call that carries .gpucache (tree + .gpucache + part:
# 64.8 of the 67.1 MB a call carries). Session 28 lost 1546 of its 1800 device seconds to refused starts:
# every call saved counts.
# Usage (repository root): bash tools/gpu_pack_warp.sh   -> .gpux/p0 .. p3 (git-ignored), p3/install.sh
# Device calls, back to back (the machine goes back after 30 s idle):
#   carry [".gpux/pK"]: mkdir -p /tmp/gpu-parts && cp .gpux/pK/part.* /tmp/gpu-parts/      (K = 0, 1, 2)
#   carry [".gpucache", ".gpux/p3"]: mkdir -p /tmp/gpu-parts && cp .gpux/p3/part.* /tmp/gpu-parts/ &&
#     bash .gpux/p3/install.sh && <the call's own command>
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
grep -qx '/.gpux/' .git/info/exclude 2>/dev/null || echo '/.gpux/' >> .git/info/exclude
part_bytes=${PART_BYTES:-29860000}  # 36.9 MB of tracked tree + 29.86 MB under the 64 MiB a call carries
tmp=$(mktemp -d /tmp/gpux.XXXX)
trap 'rm -rf "$tmp"' EXIT
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 -d "$tmp/dl" warp-lang==1.19.0
mkdir -p "$tmp/x"
(cd "$tmp/x" && python3 -m zipfile -e "$tmp"/dl/warp_lang-*.whl . && rm -rf warp/examples warp/tests)
tar -C "$tmp/x" -cf - . | xz -9 -T2 > "$tmp/warp.tar.xz"
tracked=$(git ls-files -z | xargs -0 du -cb | tail -1 | cut -f1)
cache=$( [ -d .gpucache ] && du -sb .gpucache | cut -f1 || echo 0)
rm -rf .gpux && mkdir -p .gpux
(cd .gpux && split -b "$part_bytes" -d -a 1 "$tmp/warp.tar.xz" part.)
n=0
for p in .gpux/part.*; do mkdir -p ".gpux/p$n"; mv "$p" ".gpux/p$n/"; n=$((n + 1)); done
last=.gpux/p$((n - 1))
cat > "$last/install.sh" <<'INNER'
#!/usr/bin/env bash
# On the GPU machine: joins the parts gathered in /tmp/gpu-parts (warp-lang's files as one tar.xz) and unpacks
# them into /tmp/site with Python's lzma (no xz program needed there).
set -euo pipefail
mkdir -p /tmp/site
cat /tmp/gpu-parts/part.* > /tmp/warp.tar.xz
python3 -c "import tarfile; tarfile.open('/tmp/warp.tar.xz', 'r:xz').extractall('/tmp/site')"
PYTHONPATH=/tmp/site python3 -c "import warp; print('warp', warp.__version__, 'in /tmp/site')"
INNER
chmod +x "$last/install.sh"
limit=$((64 * 1024 * 1024))
last_bytes=$(du -sb "$last" | cut -f1)
echo "packed $(du -sb .gpux | cut -f1) bytes into $n parts; a call carries $limit bytes in all"
echo "  tree + a full part: $((tracked + part_bytes)); tree + .gpucache + $last: $((tracked + cache + last_bytes))"
[ $((tracked + part_bytes)) -le $limit ] || echo "warning: a full part no longer fits beside the tree: lower PART_BYTES" >&2
[ $((tracked + cache + last_bytes)) -le $limit ] || echo "warning: $last does not fit beside .gpucache: carry it alone" >&2
