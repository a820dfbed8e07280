#!/usr/bin/env bash
# Session 7's measuring command (after `source .devwarp/b/install.sh`): the naive baseline, the session-6 code
# (old_s6/, f32 only) and this code (f32 and f16 grids) in one command on one card; then the renderer's tests
# on CUDA. Logs under $OUT.
set -u
out=${OUT:-/tmp/out}; mkdir -p "$out"
export PYTHONUNBUFFERED=1
base=$PYTHONPATH
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv,noheader > "$out/card.txt" 2>&1
# 1. this code: baseline first, then f32 and f16 grids (256^3 .. 1024^3, both h), live 1e7, no solver comparison
PYTHONPATH=$PWD:$base timeout -s INT ${T_NEW:-260} python3 -m sph_warp.render_bench \
  --baseline /opt/devwarp/bench/naive_raycast.py --grid-precision f32 f16 --no-sim ${NEW_ARGS:-} \
  --json "$out/render_new.json" > "$out/render_new.txt" 2>&1
# 2. the session-6 code on the same card, f32, 512^3 and 1024^3 at h = dx (same command as 1)
if [ -d old_s6 ] && [ -z "${SKIP_OLD:-}" ]; then
  # (run from inside old_s6: `python -m` puts the working directory first on sys.path, so in run 19, started from
  # the repository root, this imported the new code; its row is not a control)
  (cd old_s6 && PYTHONPATH=$PWD:$base timeout -s INT ${T_OLD:-90} python3 -m sph_warp.render_bench --grids 512 1024 \
    --h-modes voxel --no-sim --live-particles 0) > "$out/render_old_s6.txt" 2>&1
fi
# 3. the renderer's tests on CUDA
PYTHONPATH=$PWD:$base SPH_WARP_TEST_DEVICES=cuda:0 timeout -s INT ${T_TESTS:-200} python3 -m pytest -q -p no:cacheprovider \
  ${PYTEST_ARGS:-tests/test_render.py} > "$out/pytest.txt" 2>&1
for f in card render_new render_old_s6 pytest; do echo "---- $f"; tail -n ${TAIL:-40} "$out/$f.txt" 2>/dev/null; done
