#!/usr/bin/env bash
# Batches of GPU work for one lease (after `source .devwarp/b/install.sh` or /opt/devwarp/env.sh).
#   bash tools/device_session.sh tests|bench|render|head_scale|stability|head|tradeoff ...
# Logs go to $OUT; each part prints a short summary last.
# Still to measure, in the order a short lease should take them (issue 15's cost, then 16 and 17):
#   bench tl_grid tests head_forms (BENCH_ARGS='--formulation updated_lagrangian,total_lagrangian'), perforation,
#   penetration, spheric2, dambreak; the 5e7 head model: HEAD_DX=0.35e-3 T_SCALE=400 head_scale (6.1e6 particles at
#   0.7 mm, so about 4.9e7 at 0.35 mm; 160 B a particle, 8 GB)
# Next (after the 2026-12-22 leases with the neighbour list, docs/gpu_runs/2026-12-22_h100_list):
#   first the review fixes of a134028 and the capture-race test, not yet run on a GPU (PYTEST_ARGS="tests/test_output.py
#   tests/test_neighbour_list.py tests/test_robustness.py tests/test_particle_order.py -k 'not frame_that_cannot and
#   not older_version and not sig and not another_particle_order'" tests), and the bench with the list at 5e7
#   (BENCH_SIZES=368 BENCH_ARGS='--formulation updated_lagrangian --particle-order cells --no-profile' bench: it
#   takes the grid by itself past 1.6e7 particles); the rebuild rates of real cases measured rather than computed
#   (BENCH_SIZES="100 200" BENCH_ARGS='--formulation updated_lagrangian --particle-order cells --rebuild-every
#   0,40,5,3 --no-profile' bench);
#   the 0.18 mm penetration shot would need about 15 million particles and more than one 10-minute command (a
#   checkpoint and --restart between two); the 3D sweep at 0.5 mm into a deeper block (PEN_ARGS='--velocities
#   180,100,300,500 --spacing 0.5e-3 --end-time 2.0e-3 --depth 0.25' penetration);
#   SPH2_ARGS='--spacing 0.01 --end-time 2.0 --interval 5e-4' spheric2 (0.5 s took 68 s at 5 ms sampling, before
#   the list); the head study with the CSF as a fluid at 2 mm (HEAD_ARGS='--cases precise --levels 0 --split csf
#   --label csffluid' head); Nsight on the list's strain-rate pass (NCU_KERNELS=strain_rate NCU_BENCH_ARGS=
#   '--neighbours list' ncu)
# Next (after 2026-12-23: tools/lease_a.sh ran, with the sweep's four speeds; docs/gpu_runs/2026-12-23_h100): the 5e7
#   head through the imaging path (HEAD_DX=0.35e-3 HEAD_STEPS=20 T_SCALE=280 HEAD_FORMS='updated_lagrangian
#   total_lagrangian' head_scale; about 4 minutes a formulation), the fp64 rows at 8e6 with the new cap, the packed
#   test on CUDA (round-off there), Nsight on the columns' momentum pass (NCU_KERNELS=momentum ncu)
# Next (after the 2026-12-24 H200 lease, docs/gpu_runs/2026-12-24_h200; tools/lease_c.sh holds the parts): the 5e7 head in
#   total-Lagrangian form, which now takes the grid pairs by itself (bash tools/lease_c.sh head_tl), the same-card
#   comparison of the list layouts (mkdir old_csr && git archive 6defc13 sph_warp kernels | tar -x -C old_csr here,
#   then bash tools/lease_c.sh compare; do not commit old_csr), SPHERIC test 2 to 1.5 s (lease_c.sh spheric2), Nsight on
#   the momentum pass reading the rows by column (NCU_KERNELS=momentum ncu), the largest N that fits (a bench at n = 650
#   with --neighbours grid on an H100: about 2.7e8 particles at 232 B)
# Next (after 2026-12-24, a session with no device time left): the same list, in this order: lease_c.sh compare
#   head_tl spheric2 (the study now compares the gauges at x = 0.496 and 0.992 m with the MARIN series itself), then
#   Nsight on the momentum pass, the largest N, and the 3D penetration shot at 0.25 mm to 400 us (PEN_ARGS=
#   '--velocities 180 --spacing 0.25e-3 --end-time 0.4e-3' penetration; about 8 minutes), which decides whether the
#   depth converges within 5 %; tests/test_shifting.py on cuda:0 (particle shifting has run on the CPU only)
# Next (after 2026-12-24 later session: its 1800 s went on ten refused starts; nothing ran): first the
#   total-Lagrangian levers, TLC_TREES="old_tl old_fold ." lease_c.sh tlcompare (make old_tl from e846806 and
#   old_fold from 68bd710 with git archive, not committed), then the list above: SPHERIC test 2 at 10 mm to 1.5 s
#   (lease_c.sh spheric2), ncu, head_tl, compare, shift, largest; for issue 16 the 3D shot at 0.18 mm over
#   back-to-back commands of one lease (lease_c.sh penchain, repeated until the depth table reaches 400 us)
# Next (after the 2026-12-24 third-session H200 lease, docs/gpu_runs/2026-12-24b_h200: the total-Lagrangian levers
#   and the prefetch measured, the 0.18 mm shot to 357 us): first the total-Lagrangian compressed rows with the
#   prefetch against the rows by column with it (one matrix -11 %, rows by column +1.8 %: build old_csr_pf from
#   68bd710 with the prefetch added, or measure 7485b89's rows by column with --prefetch 0,1 beside it), the UL
#   bench with builds at 1e6 and 8e6 on an H100 (the 5x was met at 8e6 between builds on the H200: BENCH_SIZES="100
#   200" BENCH_ARGS='--formulation updated_lagrangian --particle-order cells --rebuild-every 0,5 --prefetch 0,1
#   --no-profile' bench), Nsight on the prefetched passes (NCU_KERNELS=momentum ncu), the 0.18 mm shot on from 357
#   to 600 us (lease_c.sh penchain three more commands: no checkpoint survives a lease, so from the start, about
#   1900 s to 600 us on an H200), head_tl, largest, spheric2; the total-Lagrangian step's DRAM bytes, every kernel
#   of a step (NCU_FORMS=total_lagrangian NCU_KERNELS='.' NCU_SKIP=20 NCU_COUNT=12 ncu: Memory Throughput [GB/s] x
#   Duration, a kernel at a time, against the floor's count, BENCHMARKS "The bytes themselves are near the floor")
# Next (after the 2026-12-24 fourth-session H200 lease, docs/gpu_runs/2026-12-24c_h200: ul, big, tests ran; the
#   machine was taken back before head_ul/head_tl): the 5e7 head in total-Lagrangian form (lease_c.sh head_tl, the
#   grid pairs by itself) and with the updated-Lagrangian grid on an H100 (HEAD_NB=grid lease_c.sh head_ul), then
#   lease_c.sh tlbytes (the total-Lagrangian DRAM bytes of every kernel against the floor), ncu (the prefetched
#   passes), largest (LARGE_N=650 with the grid, about 2.7e8 particles), ul on an H100 (the 5x there)
# Next (after the 2026-12-24 fifth-session H100 lease, docs/gpu_runs/2026-12-24d_h100: the list's own cells, its tests,
#   the 5e7 head in both forms, the total-Lagrangian DRAM bytes): the largest N (LARGE_N=620 lease_c.sh largest on an
#   H100, about 2.4e8 particles at 232 B; the command was cut off when the machine was taken back), the 5e7 head with
#   the total-Lagrangian reference cells (HEAD_TLP=grid lease_c.sh head_tl: the memory against the issue's 600 B; 401 B
#   counted on the CPU), cells of h for the list's builds now that they are built in build steps only (lease_c.sh ul:
#   --grid-cell 1,0.5 --rebuild-every 0,5; predicted -25 to -35 % a build), the bench at 5e7 with the own cells on an
#   H100 (lease_c.sh big), Nsight on the prefetched passes (lease_c.sh ncu)
# Next (after the 2026-12-24 sixth-session H200 leases, docs/gpu_runs/2026-12-24e_h200: cells of h unnested, the sweep
#   cut to the ball and rows as one range, the 5e7 total-Lagrangian head with the reference cells): on an H100 the
#   sweep against the tree before (lease_c.sh sweep, old_sweep/ from 96487b5), the list tests on cuda:0 with the row
#   ranges (TESTS_K='without_skin or wrap_holds or cells_of_h or stable_sort' lease_c.sh tests), Nsight on the fill
#   (lease_c.sh ncufill), the largest N (LARGE_N=620 lease_c.sh largest), the bench at 5e7 (lease_c.sh big).
#   Of these the H100 lease ran sweep, tests and largest (620^3 steps; docs/gpu_runs/2026-12-24f_h100) and the H200
#   ncufill. Next: the order by rank against the insertion sort (old_sweep/ from 263e4bf, lease_c.sh sweep), the
#   bench at 5e7 on an H100 (lease_c.sh big), the largest N past 620^3 (LARGE_N=680, about 3.1e8 particles), a
#   sweep that a warp's lanes share (Nsight: 17 of 32 lanes active in the fill) once built
# Next (after the 2026-12-24 seventh-session H100 leases, docs/gpu_runs/2026-12-24g_h100: big, the order by rank and
#   the positions in the cells' order timed with lease_c.sh trees, the largest N to 700^3): Nsight on the fill with
#   its positions in the cells' order (lease_c.sh ncufill: registers, lanes active), the 5e7 total-Lagrangian head
#   with the reference cells on an H100 (HEAD_TLP=grid lease_c.sh head_tl; measured on an H200 only), the largest N
#   between 700^3 and 720^3 (LARGE_N=710), the whole list test file on cuda:0 (lease_c.sh tests). After the leases the
#   group-relative rebuild criterion (71b12df) landed untimed and untested on a GPU: first TESTS_K='flying or
#   without_skin or with_a_skin or branch' lease_c.sh tests, then the step's cost of its extra launch against 35cb569
#   (mkdir old_xc && git archive 35cb569 sph_warp kernels | tar -x -C old_xc; TREES=old_xc lease_c.sh trees)
# Older reruns:
#   tests                  (PYTEST_ARGS="tests/test_total_lagrangian.py tests/test_elastic_dynamics.py" for the
#                           total-Lagrangian files; the whole suite: test_render and test_dynamics ran there in session 8, the
#                           other files in earlier sessions only; ~300 s)
#   head                   (HEAD_ARGS="--cases simple --levels 0" with sph_form = "volume" needs a case edit, not
#                           --append: it is a [simulation] key)
# The renderer's figures of session 8 (float16 cast after the register cap, the session-6 control) are in
# docs/gpu_runs/2026-12-16_s8.
set -u
out=${OUT:-/tmp/out}
mkdir -p "$out"
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}
export PYTHONUNBUFFERED=1
bench=${BENCH_DIR:-/opt/devwarp/bench}
T() { local s=$1; shift; timeout -s INT "$s" "$@"; }   # each part under its own time limit [s]
for part in "$@"; do
  start=$(date +%s)
  case $part in
    tests)
      SPH_WARP_TEST_DEVICES=cuda:0 T ${T_TESTS:-330} python3 -m pytest -q --maxfail=3 -p no:cacheprovider ${PYTEST_ARGS:-} \
        > "$out/pytest_full.txt" 2>&1; tail -30 "$out/pytest_full.txt" > "$out/pytest.txt" ;;
    quick)
      s0=$(date +%s%N); python3 -m sph_warp run cases/quickstart.toml --device cuda:0 --out /tmp/qs --quiet
      echo "quickstart cuda:0 rc=$? wall $(( ($(date +%s%N) - s0) / 1000000 )) ms (process, cold kernel cache)" > "$out/quickstart.txt"
      s0=$(date +%s%N); python3 -m sph_warp run cases/quickstart.toml --device cuda:0 --out /tmp/qs --quiet
      echo "quickstart cuda:0 rc=$? wall $(( ($(date +%s%N) - s0) / 1000000 )) ms (process, warm kernel cache)" >> "$out/quickstart.txt" ;;
    bench)
      # the naive port runs inside the bench process at every size (--baseline), so each row has its ratio; both
      # particle orders (simulation.particle_order) and both total-Lagrangian pair sources (stored, grid) are timed
      T ${T_BENCH:-240} python3 -m sph_warp bench --device cuda:0 --sizes ${BENCH_SIZES:-100 200} \
        --baseline "$bench/naive_solid_sph.py" ${BENCH_ARGS:---formulation updated_lagrangian,total_lagrangian,fluid --particle-order input,cells --tl-pairs stored,grid} \
        --json "$out/bench.json" > "$out/bench.txt" 2>&1; tail -20 "$out/bench.txt" ;;
    ncu)
      # Nsight Compute on the neighbour passes (NCU_FORMS, 1e6 particles stored by cell): throughput, occupancy,
      # launch figures (registers) and the warp stalls of each pass. Nsight does not profile the kernels of a graph
      # that has conditional nodes (2026-12-24), so the list's builds are gated in their kernels (--list-branch 0)
      for f in ${NCU_FORMS:-updated_lagrangian total_lagrangian}; do
        T ${T_NCU:-150} ncu --clock-control none --kernel-name regex:"${NCU_KERNELS:-strain_rate|momentum|deformation}" \
          --launch-skip ${NCU_SKIP:-6} --launch-count ${NCU_COUNT:-2} --section SpeedOfLight --section Occupancy \
          --section LaunchStats --section WarpStateStats --section MemoryWorkloadAnalysis \
          python3 -m sph_warp bench --device cuda:0 --sizes ${NCU_SIZE:-100} --steps 3 --formulation $f \
          --particle-order cells --no-profile --list-branch 0 ${NCU_BENCH_ARGS:-} > "$out/ncu_$f.txt" 2>&1
        grep -E "^  [a-z_]+_[0-9a-f]+_cuda_kernel|Duration|Memory Throughput|DRAM Throughput|L1/TEX Cache Throughput|L2 Cache Throughput|Compute \(SM\) Throughput|Registers Per|Achieved Occupancy|Theoretical Occupancy|L1/TEX Hit|L2 Hit|Stall|Warp Cycles Per Issued" "$out/ncu_$f.txt" | head -60 > "$out/ncu_${f}_short.txt"
      done ;;
    listcase)
      # one penetration shot (LC_ARGS) with the hash grid's candidates, then with the Verlet list
      # (simulation.neighbours): wall time, steps and the list's builds
      for nb in ${LC_SOURCES:-grid list}; do
        sed "s/^\[simulation\]$/[simulation]\nneighbours = \"$nb\"/" ${LC_CASE:-cases/gelatine_sphere.toml} > /tmp/lc_$nb.toml
        T ${T_LC:-200} python3 -m sph_warp.studies.penetration --out /tmp/lc_$nb --case /tmp/lc_$nb.toml --device cuda:0 \
          ${LC_ARGS:---velocities 180 --spacing 1.0e-3 --end-time 4.0e-4} > "$out/listcase_$nb.txt" 2>&1
        grep -h "^sweep" "$out/listcase_$nb.txt" | tail -1
      done ;;
    tl_grid)
      # the total-Lagrangian pair sources and the grid's cell size (1 or 2 cells a support radius), no profile
      T ${T_TLG:-200} python3 -m sph_warp bench --device cuda:0 --sizes ${BENCH_SIZES:-100 200} --formulation total_lagrangian \
        --tl-pairs stored,grid --variants --particle-order input --no-profile --json "$out/bench_tl_grid.json" \
        > "$out/bench_tl_grid.txt" 2>&1; tail -8 "$out/bench_tl_grid.txt" ;;
    head_forms)
      # the head study in both formulations (HEAD_CASES, default simple; 2 mm)
      for f in total_lagrangian updated_lagrangian; do
        T ${T_HEAD:-300} python3 -m sph_warp.studies.head --out /tmp/head_$f --device cuda:0 --cases ${HEAD_CASES:-simple} \
          --levels 0 --formulation $f --label ${f%%_*} --quiet > "$out/head_$f.txt" 2>&1
        cp /tmp/head_$f/head_study_*.md /tmp/head_$f/head_study_*.csv "$out/" 2>/dev/null
      done ;;
    perforation)
      T ${T_PERF:-240} python3 -m sph_warp.studies.perforation --out "$out/perforation" --device cuda:0 \
        ${PERF_ARGS:---case cases/plate_normal.toml --velocities 3000 --spacings 0.5e-3,0.25e-3,0.167e-3} \
        > "$out/perforation.txt" 2>&1 ;;
    penetration)
      # the 3D sphere into gelatine (cases/gelatine_sphere.toml, 700 000 particles at 0.5 mm): the calibration shot
      # first, then the sweep; PEN_ARGS for the viscosity / spacing studies (--av 0.5:1,2:4 --velocities 180)
      T ${T_PEN:-560} python3 -m sph_warp.studies.penetration --out "$out/penetration" --device cuda:0 \
        ${PEN_ARGS:---velocities 180,400,700,1000} > "$out/penetration.txt" 2>&1 ;;
    penseries)
      # one shot a spacing (PEN_SPACINGS [m]), each in its own process under its own limit, PEN_ARGS for all (e.g.
      # '--switch balsara --velocities 180 --end-time 1.0e-3'); the tables come back as one archive a PEN_LABEL
      lab=${PEN_LABEL:-pen}
      for dx in ${PEN_SPACINGS:-1.0e-3 0.7e-3}; do
        T ${T_PEN:-250} python3 -m sph_warp.studies.penetration --out "/tmp/pen_$lab/$dx" --device cuda:0 --spacing "$dx" \
          ${PEN_ARGS:-} > "$out/${lab}_$dx.txt" 2>&1
        grep -h "^sweep" "$out/${lab}_$dx.txt" | tail -1
      done
      tar -C /tmp -czf "$out/$lab.tar.gz" "pen_$lab" ;;
    spheric2)
      T ${T_SPH2:-400} python3 -m sph_warp.studies.spheric2 --out "$out/spheric2" --device cuda:0 \
        --spacing ${SPH2_DX:-0.01} ${SPH2_ARGS:-} > "$out/spheric2.txt" 2>&1 ;;
    dambreak)
      T ${T_DB:-300} python3 -m sph_warp.studies.dambreak --out "$out/dambreak" --device cuda:0 \
        --resolutions ${DB_RES:-20,40,80,160} > "$out/dambreak.txt" 2>&1 ;;
    taylor)
      T ${T_TAYLOR:-200} python3 -m sph_warp.studies.taylor --out "$out/taylor" --device cuda:0 --spacings ${TAYLOR_DX:-0.2e-3} \
        > "$out/taylor.txt" 2>&1 ;;
    vibration)
      T ${T_VIB:-400} python3 -m sph_warp.studies.vibration --out "$out/vibration" --device cuda:0 ${VIB_ARGS:-} \
        > "$out/vibration.txt" 2>&1 ;;
    corrections)
      T ${T_CORR:-60} python3 -c "import warp as wp; wp.config.log_level = wp.LOG_WARNING
from sph_warp.studies.tradeoff import correction_cost
correction_cost('cuda:0', n1=100, steps=20, rounds=3)" > "$out/corrections.txt" 2>&1 ;;
    render)
      T ${T_RENDER:-100} python3 -m sph_warp.render_bench --baseline "$bench/naive_raycast.py" ${RENDER_ARGS:-} \
        > "$out/render_bench.txt" 2>&1 ;;
    head_scale)
      # the simple head from a phantom of HEAD_DX voxels through the imaging path, in each of HEAD_FORMS (empty: the
      # case's own formulation): particles, steps/s, device bytes a particle
      for f in ${HEAD_FORMS:-case}; do
        form=(); [ "$f" != case ] && form=(--formulation "$f")
        T ${T_SCALE:-90} python3 -m sph_warp.studies.head --out /tmp/head_scale --scale ${HEAD_DX:-0.7e-3} --steps ${HEAD_STEPS:-100} \
          --device cuda:0 "${form[@]}" > "$out/head_scale_$f.txt" 2>&1
        grep -h "^scale" "$out/head_scale_$f.txt"
      done ;;
    stability)
      python3 -m sph_warp.studies.stability --out "$out/stability" --device cuda:0 --precision f32 > "$out/stability.txt" 2>&1 ;;
    head)
      # HEAD_APPEND: TOML added to the cases (e.g. '[density_diffusion]\ndelta = 0.1'), HEAD_LABEL: the rows' suffix
      lab=${HEAD_LABEL:-${HEAD_APPEND:+variant}}
      extra=(); [ -n "${HEAD_APPEND:-}" ] && extra=(--append "$HEAD_APPEND" --label "$lab")
      hout=/tmp/head${lab:+_$lab}
      T ${T_HEAD:-300} python3 -m sph_warp.studies.head --out "$hout" --device cuda:0 \
        ${HEAD_ARGS:---cases simple,precise --levels 0} "${extra[@]}" --quiet > "$out/head${lab:+_$lab}.txt" 2>&1
      cp "$hout"/head_study*.md "$hout"/head_study*.csv "$out/" 2>/dev/null ;;
    tradeoff)
      # (a folder of many files: it comes back as one archive, at most 8 files return from $OUT)
      python3 -m sph_warp.studies.tradeoff --out /tmp/tradeoff_gpu --device cuda:0 --max-minutes ${TRADEOFF_MIN:-8} ${TRADEOFF_ARGS:-} \
        > "$out/tradeoff.txt" 2>&1; tar -C /tmp -czf "$out/tradeoff_gpu.tar.gz" tradeoff_gpu ;;
  esac
  echo "== $part: $(( $(date +%s) - start )) s"
done
# one summary file (at most 8 files come back from $OUT)
for f in "$out"/*.txt; do echo "---- $(basename "$f")"; tail -n ${TAIL:-12} "$f"; done | tee "$out/summary.log"
for f in "$out"/*.txt; do [ "$(basename "$f")" = pytest_full.txt ] || { cat "$f" >> "$out/all_logs.log"; rm -f "$f"; }; done
