#!/usr/bin/env bash
# 2026-12-23/24 lease (after install.sh or /opt/devwarp/env.sh): the neighbour list by column (one-pass build)
# against the naive port, with and without rebuilds, two block sizes; then the parts named in $PARTS.
#   bash tools/lease_c.sh list       the bench rows (1e6, 8e6)
#   bash tools/lease_c.sh head_ul    the 5e7 head through the imaging path, updated-Lagrangian
#   bash tools/lease_c.sh head_tl    the same, total-Lagrangian
#   bash tools/lease_c.sh tests      the list and packed tests on cuda:0
#   bash tools/lease_c.sh f64        fp64 rows at 8e6 with the fp64 register cap
#   bash tools/lease_c.sh compare    the rows of the tree before (old_csr/) and this tree's, 1e6, one command
#                                    (make old_csr/ first, uncommitted: mkdir old_csr && git archive 6defc13 sph_warp
#                                    kernels | tar -x -C old_csr)
#   bash tools/lease_c.sh spheric2   SPHERIC test 2 at 10 mm to 1.5 s, sampled every 0.5 ms (the gauges compared)
#   bash tools/lease_c.sh shift      particle shifting's tests on cuda:0 (those that force the CPU left out)
#   bash tools/lease_c.sh largest    the largest updated-Lagrangian bench that fits, the grid (LARGE_N cubed, 650)
#   bash tools/lease_c.sh tlcompare  the total-Lagrangian bench with its profile (floor, stages) at 1e6 from each tree of
#                                    TLC_TREES (default "old_tl .": a tree before a change, mkdir old_tl && git archive
#                                    REV sph_warp kernels | tar -x -C old_tl, not committed; then this one), one command
#   bash tools/lease_c.sh prefetch   the pair loops with the next pair loaded early (--prefetch 0,1,2), 1e6, UL and TL
#   bash tools/lease_c.sh ncu        Nsight Compute on the neighbour passes of both formulations (1e6, cells, the list)
#   bash tools/lease_c.sh penchain   one 3D gelatine shot at PC_DX (default 0.18e-3, about 1.5e7 particles) to PC_END
#                                    (0.4e-3 s) over several commands of one warm lease: each runs T_PC seconds, stops
#                                    with a checkpoint in /tmp/penchain and the next continues from it; the depth so far
#                                    is printed each time (tools/pen_chain.py)
#   bash tools/lease_c.sh pen025     the 3D gelatine shot at 0.25 mm to 400 us (5.6e6 particles), the 5 % question
#   bash tools/lease_c.sh ul         the updated-Lagrangian bench at 1e6 and 8e6, no build and a build every 5 steps,
#                                    the hash-grid cell (which serves the builds) at 2h and h
#   bash tools/lease_c.sh big        the same at 368^3 = 5.0e7 with the list (rows past 2^31 entries, since 2026-12-24)
#   bash tools/lease_c.sh tlbytes    Nsight on every kernel of a total-Lagrangian step (DRAM bytes against the floor)
#   bash tools/lease_c.sh cells      the list's own cells (no hash grid between builds) against old_grid/ (bf2f9f4)
#   bash tools/lease_c.sh sweep      the builds' sweep cut to the ball, and in cells of h, against old_sweep/ (96487b5)
#   bash tools/lease_c.sh ncufill    Nsight Compute on the list's fill (a build every step, 1e6)
#   bash tools/lease_c.sh trees      the updated-Lagrangian rows (1e6, 8e6, no build and a build every 5) of each tree
#                                    of TREES (folders beside this one, git archive REV sph_warp kernels, not committed),
#                                    then this tree's, in one command
#   (head_ul takes HEAD_NB=grid|list: the scale run's updated-Lagrangian pairs, default the case's; head_tl takes
#   HEAD_TLP=stored|grid, its total-Lagrangian pairs)
set -u
out=${OUT:-/tmp/out}; B=/opt/devwarp/bench/naive_solid_sph.py
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
T() { local s=$1; shift; timeout -s INT "$s" "$@"; }
bb() { n=$1; t=$2; shift 2; T $t python3 -m sph_warp bench --device cuda:0 --particle-order cells --no-profile --json $out/c_$n.json "$@" > $out/c_$n.txt 2>&1; grep "^|" $out/c_$n.txt | cut -c1-240; }
# the updated-Lagrangian rows of a tree before a change (unpacked in folder $1 beside this one), 1e6 and 8e6, no build
# and a build every 5 steps, into c_$2.txt/json, within $3 seconds
old_tree() { ( cd $1 && PYTHONPATH=$PWD:/opt/devwarp T $3 python3 -m sph_warp bench --device cuda:0 --particle-order cells \
    --no-profile --sizes 100 200 --rebuild-every 0,5 --baseline $B --json $out/c_$2.json > $out/c_$2.txt 2>&1 )
  grep "^|" $out/c_$2.txt | cut -c1-170; }
for part in "$@"; do
  s0=$(date +%s)
  case $part in
    list) bb list ${T_LIST:-200} --baseline $B --sizes 100 200 --formulation updated_lagrangian --rebuild-every 0,5 --block-dim 0,128 ;;
    head_ul|head_tl)
      f=updated_lagrangian; [ $part = head_tl ] && f=total_lagrangian
      nb=(); [ -n "${HEAD_NB:-}" ] && nb=(--neighbours $HEAD_NB); [ -n "${HEAD_TLP:-}" ] && nb+=(--tl-pairs $HEAD_TLP)
      T ${T_SCALE:-280} python3 -m sph_warp.studies.head --out /tmp/head_scale --scale ${HEAD_DX:-0.35e-3} --steps ${HEAD_STEPS:-20} \
        --device cuda:0 --formulation $f "${nb[@]}" > $out/c_$part${HEAD_NB:+_$HEAD_NB}${HEAD_TLP:+_$HEAD_TLP}.txt 2>&1
      tail -3 $out/c_$part${HEAD_NB:+_$HEAD_NB}${HEAD_TLP:+_$HEAD_TLP}.txt ;;
    tests)
      SPH_WARP_TEST_DEVICES=cuda:0 T ${T_TESTS:-120} python3 -m pytest -q -p no:cacheprovider tests/test_neighbour_list.py \
        -k "${TESTS_K:-not frame_that_cannot and not older_version and not sig and not another_particle_order and not int32}" > $out/c_pytest.txt 2>&1
      tail -3 $out/c_pytest.txt ;;
    spheric2) T ${T_SPH2:-300} python3 -m sph_warp.studies.spheric2 --out $out/spheric2 --device cuda:0 --spacing 0.01 \
        --end-time ${SPH2_END:-1.5} --interval 5e-4 > $out/c_spheric2.txt 2>&1; tail -12 $out/c_spheric2.txt ;;
    compare)
      # the same rows from the tree before the list went by column (6defc13, unpacked in old_csr/ beside this
      # tree, not committed; made here from the device's copy of the history where it is missing), then this
      # tree's, on the same card in one command
      [ -d old_csr ] || { mkdir old_csr && git archive 6defc13 sph_warp kernels | tar -x -C old_csr; } || echo "no 6defc13 here: make old_csr/ before the lease"
      ( cd old_csr && PYTHONPATH=$PWD:/opt/devwarp T ${T_CMP:-100} python3 -m sph_warp bench --device cuda:0 --particle-order cells \
          --no-profile --sizes 100 --rebuild-every 0,5 --baseline $B --json $out/c_old.json > $out/c_old.txt 2>&1 ); grep "^| upd" $out/c_old.txt | cut -c1-170
      bb new ${T_CMP:-100} --baseline $B --sizes 100 --rebuild-every 0,5 ;;
    shift)
      SPH_WARP_TEST_DEVICES=cuda:0 T ${T_SHIFT:-150} python3 -m pytest -q -p no:cacheprovider tests/test_shifting.py \
        -k "not restart and not continues" > $out/c_shift.txt 2>&1; tail -3 $out/c_shift.txt ;;
    largest) bb largest ${T_LARGE:-300} --sizes ${LARGE_N:-650} --steps 5 --neighbours grid --formulation updated_lagrangian ;;
    pen025) T ${T_PEN:-540} python3 -m sph_warp.studies.penetration --out $out/pen025 --device cuda:0 --velocities 180 \
        --spacing 0.25e-3 --end-time 0.4e-3 > $out/c_pen025.txt 2>&1; tail -8 $out/c_pen025.txt ;;
    tlcompare)
      for d in ${TLC_TREES:-old_tl .}; do
        tag=$([ $d = . ] && echo new || echo $d)
        ( cd $d && PYTHONPATH=$PWD:/opt/devwarp T ${T_TLC:-150} python3 -m sph_warp bench --device cuda:0 --particle-order cells \
            --sizes 100 --formulation total_lagrangian --baseline $B --json $out/tl_$tag.json > $out/tl_$tag.txt 2>&1 )
        echo "-- $tag"; grep "^|" $out/tl_$tag.txt | cut -c1-220
      done ;;
    penchain)
      d=/tmp/penchain; name=gelatine_sphere; ck=$d/out/$name.checkpoint.h5
      [ -f $d/pen.toml ] || python3 tools/pen_chain.py case --spacing ${PC_DX:-0.18e-3} --out $d/pen.toml
      rs=(); [ -f $ck ] && rs=(--restart $ck)
      T ${T_PC:-540} python3 -m sph_warp run $d/pen.toml --out $d/out --device cuda:0 --end-time ${PC_END:-0.4e-3} \
        --checkpoint-every 5e-5 --quiet "${rs[@]}" >> $out/c_penchain.txt 2>&1
      tail -3 $out/c_penchain.txt; python3 tools/pen_chain.py depth $d/pen.toml $d/out/$name.h5 | tee $out/c_penchain_depth.md ;;
    ncu)
      # device_session.sh's Nsight part (both formulations, 1e6, cells), its logs in a folder of their own
      OUT=$out/ncu TAIL=60 bash tools/device_session.sh ncu ;;
    prefetch)
      # pipeline.prefetch_pairs 0, 1 (the next index), 2 (and its position), 1e6, both formulations
      bb pf_ul ${T_PF:-150} --baseline $B --sizes 100 --formulation updated_lagrangian --prefetch 0,1,2
      bb pf_tl ${T_PF:-150} --baseline $B --sizes 100 --formulation total_lagrangian --prefetch 0,1,2 ;;
    ul) bb ul ${T_UL:-200} --baseline $B --sizes 100 200 --formulation updated_lagrangian --rebuild-every 0,5 --grid-cell 1,0.5 ;;
    big) bb big ${T_BIG:-300} --baseline $B --sizes ${BIG_N:-368} --steps 10 --formulation updated_lagrangian --rebuild-every 0,5 ;;
    tlbytes) OUT=$out/ncu_tl NCU_FORMS=total_lagrangian NCU_KERNELS='.' NCU_SKIP=20 NCU_COUNT=12 TAIL=60 bash tools/device_session.sh ncu ;;
    cells)
      # the list binning its particles itself in its builds (no hash grid in steps without one), against the tree
      # before (old_grid/: mkdir old_grid && git archive bf2f9f4 sph_warp kernels | tar -x -C old_grid here, not
      # committed), 1e6 and 8e6, no build and a build every 5 steps, the builds in a conditional node and gated
      old_tree old_grid oldgrid ${T_CELLS:-150}
      bb cells ${T_CELLS:-150} --baseline $B --sizes 100 200 --formulation updated_lagrangian --rebuild-every 0,5 \
        --list-branch 1,0 ;;
    sweep)
      # the list's builds sweeping only the cells that reach a particle's ball, and in cells of h nested in the
      # grid's (--list-cells 2), against the tree before (old_sweep/: mkdir old_sweep && git archive 96487b5
      # sph_warp kernels | tar -x -C old_sweep here, not committed), 1e6 and 8e6, no build and a build every 5
      old_tree old_sweep oldsweep ${T_SWEEP:-150}
      bb sweep ${T_SWEEP:-200} --baseline $B --sizes 100 200 --formulation updated_lagrangian --rebuild-every 0,5 \
        --list-cells 1,2 ;;
    trees)
      for d in ${TREES:-old_sweep}; do old_tree $d $d ${T_TREE:-150}; done
      bb trees ${T_TREE:-150} --baseline $B --sizes 100 200 --formulation updated_lagrangian --rebuild-every 0,5 ;;
    ncufill)
      # Nsight Compute on the list's fill, a build in every step (1e6, cells): duration, occupancy, stalls
      OUT=$out/ncu_fill NCU_FORMS=updated_lagrangian NCU_KERNELS=verlet_fill NCU_SKIP=${NCU_SKIP:-4} NCU_COUNT=4 \
        NCU_BENCH_ARGS='--rebuild-every 1 --list-branch 0' TAIL=60 bash tools/device_session.sh ncu
      cat $out/ncu_fill/ncu_updated_lagrangian_short.txt 2>/dev/null | head -40 ;;
    f64) bb f64 ${T_F64:-150} --baseline $B --sizes 200 --precision f64 --formulation updated_lagrangian,total_lagrangian ;;
  esac
  echo "[$part: $(( $(date +%s) - s0 )) s]"
done
