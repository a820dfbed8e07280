#!/usr/bin/env bash
# Compile the float32 cell-shaded ray cast (skip_empty) and the splat module of the session-6 code (old_s6/ =
# `git archive 0d02eda sph_warp kernels`), of session 7's (old_head/ = `git archive 2b7ee32 sph_warp kernels`, if
# present) and of this tree to PTX and cubin for sm_90 with Warp 1.19.0 (no GPU: NVRTC); then count each kernel's
# PTX instructions (predicated ones included) by opcode and read its registers from the cubin. Writes
# ptx_compare.txt beside this script.
#   W119=/opt/w119 bash docs/gpu_runs/2026-12-16_s8/ptx_compare.sh
set -eu
here=$(cd "$(dirname "$0")" && pwd); root=$(cd "$here/../../.." && pwd); tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cat > "$tmp/aot.py" <<'PY'
import glob, inspect, os, sys
import warp as wp
wp.config.quiet = True
wp.init()
from sph_warp import render
out, tools = sys.argv[1], sys.argv[2]
new = "precision" in inspect.signature(render._raycast_kernel).parameters
for m in (render._raycast_kernel("cell", True, *(("f32",) if new else ())).module,
          render._splat_kernels("cubic_spline", 3, wp.float32, *(("f32",) if new else ())).module):
    for ptx in (True, False):
        wp.compile_aot_module(m, arch=90, use_ptx=ptx, module_dir=out)
sys.path.insert(0, tools)
from aot_check import cubin_resources
with open(os.path.join(out, "registers.txt"), "w") as f:
    for path in sorted(glob.glob(os.path.join(out, "*.cubin"))):
        for kernel, res in cubin_resources(path).items():
            if "raycast" in kernel or "scatter" in kernel:
                f.write(f"{'raycast' if 'raycast' in kernel else 'scatter'} registers {res.get('regs')}\n")
PY
trees=(old_s6 "session 6 (0d02eda)")
[ -d "$root/old_head" ] && trees+=(old_head "session 7 (2b7ee32)")
trees+=(. "this tree ($(git -C "$root" rev-parse --short HEAD)$(git -C "$root" diff --quiet HEAD -- kernels || echo ' + changes'))")
for ((t = 0; t < ${#trees[@]}; t += 2)); do
  (cd "$root/${trees[t]}" && PYTHONPATH=${W119:-/opt/w119}:$PWD python3 "$tmp/aot.py" "$tmp/$t" "$root/tools" > /dev/null)
done
# opcode counts of the entries whose name holds $2 in the PTX of $1 (an @p / @!p guard is skipped over)
ops() { cat "$1"/*.ptx | awk -v k="$2" '/\.entry/{p = index($0, k) > 0}
  p && /^\t(@!?%p[0-9]+ )?[a-z]/{sub(/^\t@!?%p[0-9]+ /, "\t"); print $1}' | sort | uniq -c; }
total() { ops "$1" "$2" | awk '{s += $1} END {print s}'; }
{ echo "# PTX instructions (predicated included) and cubin registers, float32 grid, Warp 1.19.0 NVRTC for sm_90"
  for k in raycast scatter; do
    echo "## $k"
    for ((t = 0; t < ${#trees[@]}; t += 2)); do
      echo "${trees[t+1]}: $(total "$tmp/$t" "__$k") instructions, $(grep "^$k" "$tmp/$t/registers.txt" | cut -d' ' -f2-)"
    done
    last=$(( ${#trees[@]} - 2 ))
    echo "opcode counts, diff ${trees[1]} -> ${trees[last+1]}:"
    diff <(ops "$tmp/0" "__$k") <(ops "$tmp/$last" "__$k") || true
  done; } > "$here/ptx_compare.txt"
grep -v '^[<>-]\|^[0-9]' "$here/ptx_compare.txt"
