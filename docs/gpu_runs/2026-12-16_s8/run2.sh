#!/usr/bin/env bash
# Session 8, second command (after `source .devwarp/b/install.sh` or /opt/devwarp/env.sh): the per-group scatter
# against the code before it (old_head/ = git archive 2b7ee32) and the session-6 code (old_s6/ = 0d02eda), 512^3,
# h = dx, on one card in one command: naive baseline, new, old_head, old_s6, new again; then test_render on CUDA.
set -u
out=${OUT:-/tmp/out}; mkdir -p "$out"
export PYTHONUNBUFFERED=1
base=$PYTHONPATH
common="--grids 512 --h-modes voxel --no-sim --live-particles 0"
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv,noheader > "$out/card.txt" 2>&1
bench() {  # bench DIR LOG ARGS...: render_bench of the code in DIR, started from inside it (python -m puts the
  local dir="$1" log="$2"; shift 2  # working directory first on sys.path)
  (cd "$dir" && PYTHONPATH=$PWD:$base timeout -s INT ${T_EACH:-80} python3 -m sph_warp.render_bench $common "$@") \
    > "$out/$log.txt" 2>&1
}
bench . new1 --baseline /opt/devwarp/bench/naive_raycast.py --grid-precision f32 f16
bench old_head old_head --grid-precision f32 f16
bench old_s6 old_s6
bench . new2 --grid-precision f32 f16
PYTHONPATH=$PWD:$base SPH_WARP_TEST_DEVICES=cuda:0 timeout -s INT ${T_TESTS:-100} python3 -m pytest -q -p no:cacheprovider \
  tests/test_render.py > "$out/pytest.txt" 2>&1
for f in card new1 old_head old_s6 new2 pytest; do echo "---- $f"; grep -v "^   \|Warp \|Module" "$out/$f.txt" | tail -n 12; done
