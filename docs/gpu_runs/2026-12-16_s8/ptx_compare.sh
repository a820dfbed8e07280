#!/usr/bin/env bash
# Compile the float32 cell-shaded ray cast (skip_empty) and the splat module of the session-6 code (old_s6/, a
# `git archive 0d02eda sph_warp kernels`) and of this code to PTX for sm_90 with Warp 1.19.0 (no GPU: NVRTC),
# then compare the kernels' instructions by opcode. Writes ptx_compare.txt beside this script.
#   W119=/opt/w119 bash docs/gpu_runs/2026-12-16_s8/ptx_compare.sh
set -eu
here=$(cd "$(dirname "$0")" && pwd); root=$(cd "$here/../../.." && pwd); tmp=$(mktemp -d)
cat > "$tmp/aot.py" <<'PY'
import inspect, os, sys
import warp as wp
wp.config.quiet = True
wp.init()
from sph_warp import render
out = sys.argv[1]
new = "precision" in inspect.signature(render._raycast_kernel).parameters
for m in (render._raycast_kernel("cell", True, *(("f32",) if new else ())).module,
          render._splat_kernels("cubic_spline", 3, wp.float32, *(("f32",) if new else ())).module):
    wp.compile_aot_module(m, arch=90, use_ptx=True, module_dir=out)
PY
(cd "$root/old_s6" && PYTHONPATH=${W119:-/opt/w119}:$PWD python3 "$tmp/aot.py" "$tmp/old")
(cd "$root" && PYTHONPATH=${W119:-/opt/w119}:$PWD python3 "$tmp/aot.py" "$tmp/new")
# opcode counts of the entry whose name matches $2 in the PTX files of $1
ops() { cat "$1"/*raycast*.ptx "$1"/*splat*.ptx | awk -v k="$2" '/\.entry/{p = index($0, k) > 0} p && /^\t[a-z]/{print $1}' \
  | sort | uniq -c; }
total() { ops "$1" "$2" | awk '{s += $1} END {print s}'; }
{ echo "# PTX of session 6 (0d02eda) against this code, float32 grid, Warp 1.19.0 NVRTC for sm_90 (no GPU)"
  for k in raycast scatter; do
    echo "## $k: instructions old $(total "$tmp/old" "__$k") new $(total "$tmp/new" "__$k"); opcode counts, diff old -> new"
    diff <(ops "$tmp/old" "__$k") <(ops "$tmp/new" "__$k") || true
  done; } > "$here/ptx_compare.txt"
rm -rf "$tmp"; grep '^##' "$here/ptx_compare.txt"
