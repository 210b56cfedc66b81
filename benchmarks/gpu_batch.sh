#!/usr/bin/env bash
# The GPU studies of the README, in parts that fit one device call each (at most 10 minutes).
#
#   bash benchmarks/gpu_batch.sh PART [PART ...]
#
# Parts:
#   st3d      3D Laplace pressure and n = 2 oscillation (issue 3), wide-normal curvature at
#             R/dx in $ST3D_RES (default "16 24 32") and the surface-layer estimator at R/dx 16; then the cube
#             relaxing to a sphere at R/dx in $RELAX_RES (default "16 24", $RELAX_T seconds)
#   speed     full impact step against example_sph and the engine before the speed work (issue 5);
#             needs the old engine as .gpu/base (git archive 65d03a9); sizes $SIZES
#   drops     frontier sweep of the drop cases (issue 4): laplace and oscillation on the GPU
#   frontier  the whole frontier sweep on the GPU
#   frontier-tol   CG 1e-3 against CG 1e-4, both in graph form, on every case in one call (one card: session
#             21's 1e-3 graph runs ran on an H200 beside session 20's H100 bases, so their speed-up is unmeasured);
#             merged with the sweep so far as frontier_${TAG}-merged; then the impact at R/dx 24 with both
#             tolerances and WCSPH ($TOL24_T seconds, default 120: session 21's equal-error ratio there was 2.6)
#   frontier-fine  the impact case at R/dx 32, ISPH and WCSPH in graph form, with the run-health fields
#             (max speed / U, smallest frame-mean dt, pieces at the maximum): session 21's ISPH run there took 12244
#             steps (24x R/dx 24's) and 429 s; merged likewise
#   frontier-impact  the impact case at every level ($IMPACT_LEVELS, default "8 12 16 24 32") with CG 1e-4 and 1e-3 and
#             WCSPH with and without artificial viscosity (wcsph-av0-graph, session 28), all in graph form, on one
#             card: session 23's two fixes (the GPU dot, the lagged gradient after removals) touch every ISPH impact
#             run that lost particles; merged likewise
#   cg-fused  the fused CG iteration (kernels/cg_fused.py, session 24) against the plain one on one card: the frontier
#             impact at R/dx $CGF_LEVELS (default "12 16 24 32") to $CGF_UNTIL (0.5) D0/U, graph and host-driven
#             (benchmarks/bench_cg_fused.py)
#   ppe-operator  the cached PPE operator and Jacobi sweep without the neighbour's free-surface flag, four loads in flight
#             (session 25), against session 24's masked loops, on the frontier impact's state at R/dx $PPEOP_LEVELS
#             (default "24 32 48") after 0.3 D0/U (benchmarks/bench_ppe_operator.py)
#   kernel-replay  each kernel of the frame loop's step replayed on its own in a graph (benchmarks/bench_kernel_replay.py,
#             session 26) at $REPLAY_SIZES (default "1e4 1e5 1e6") fluid particles of the speed benchmark's scene, in the
#             row forms $REPLAY_FORMS (default "auto"; "tiles warps" times both of session 27's forms)
#   dt-trace  the frontier impact's dt against its limits and the guard, frame by frame, at R/dx $TRACE_RES (default
#             32) to 2.2 D0/U (benchmarks/impact_dt_trace.py; session 21's R/dx 32 dt collapse, undiagnosed)
#   ppe-probe the frontier impact at R/dx $TRACE_RES (32) traced to $PROBE_AT D0/U (default 1.15: session 23's H100
#             trace collapsed in the next frame) with its checkpoint in $out, then benchmarks/ppe_failure_probe.py from
#             it: the first unconverged PPE taken apart, the state before it as $out/ppe_probe_${TAG}-before.npz, and
#             the trace resumed from the checkpoint to $PROBE_UNTIL (1.3) D0/U; run it without PACK (the checkpoints
#             are ~8 MB each: one tgz of both could pass the 16 MiB a returned file may have)
#   dot-check the fix of session 23 (the GPU dot's stale tile sums after removals) on the card: the R/dx $TRACE_RES (32)
#             impact's live run against the same state resumed at 1.15 D0/U (benchmarks/resume_divergence.py: now
#             bit for bit, as on the CPU), then its dt trace to $DOT_UNTIL (1.6) D0/U (no collapse after 1.15)
#   impact    3D impact beta_max (issue 3) at We 30 / 100 / 200, ghost-filled free surface, Morris walls, theta = 90
#             deg by wall images, R/dx in $IMP_RES (default "24 32"); each run's row is written as it ends
#   wetting3d 3D sessile table (issue 3, within 3 deg on a GPU) at R0/dx in $WET_RES (default 12), with the
#             free-surface-normal shifting of session 18 (numerics.shifting_surface_normal = "surface") and the
#             wall-image mirror plane 0.1 dx above the wall (numerics.wall_image_lift, session 19); $WET_DURATION
#             capillary times per case instead of the auto length (session 20: the advancing lines are slow),
#             $WET_CASES "theta_eq:theta_start ..." for a subset
#   profile   per-kernel time of host-driven steps (`dropsph plan --profile`) of the 3D Laplace drop at R/dx 16
#             (wide normals: 8x the impact step's time on the H100 in session 20, unexplained) and of the impact
#             scene at R/dx 16, h/dx 3 (the frontier's); JSON to profile_${TAG}-{drop3d,impact}.json; with
#             $PROFILE_BASE (a checkout, e.g. .gpu/prev = git archive of an earlier commit, carried) the drop is
#             profiled with that engine too, first, on the same card: profile_${TAG}-drop3d-base.json
#   same-results  benchmarks/check_same_results.py on the card against .gpu/prev (write it with the `prev` part here
#             first): each kernel form of this checkout against the same form of that one, bit for bit (session 27: the
#             tile form's lane sums moved into kernels/lanes.py's functions)
#   row-form-diff  benchmarks/row_form_diff.py: every row-kernel launch of a few host-driven steps run in the TILES and
#             the WARPS form from one state, compared bit for bit (session 27: which kernel gives the contact-force
#             scene's one-ulp differences), cases $DIFF_CASES (default "laplace_wetting cg")
#   impact-variants  the frontier impact with one option changed (benchmarks/impact_variants.py, graph form) at R/dx
#             $VAR_LEVELS (default "24 32 40"), variants $VAR_NAMES (default: all): session 28, which option sets
#             ISPH's beta rising with resolution while WCSPH's falls; each row is written as it ends
#   cudatests the tests that need a GPU (tests/test_cuda.py: CPU against CUDA; tests/test_wide_normal_rows.py: the
#             CellGrid wide-normal row form against the HashGrid row form, bit for bit), with the CPU ones beside them
#   prev      (run here, before the device calls) write .gpu/prev = git archive $PREV (default HEAD~1), the checkout
#             that `profile` compares against with PROFILE_BASE=.gpu/prev; carry .gpu to the device
#   base      (run here, before the device calls) write .gpu/base = git archive 65d03a9, the engine before the
#             speed work that `speed` compares against; carry .gpu to the device
# COMMIT=<short hash> (the checkout sent) is exported as DROPSPH_COMMIT, every result's `commit` field.
# Each part runs under `timeout` ($PART_T seconds, default 280) so that what it finished is kept;
# results (JSON, markdown, PNG, a log per part) are copied to $OUT (default benchmarks/results), and with $PACK set
# packed there into one gpu_${TAG}.tgz instead (a device call returns only a handful of files: session 21 lost
# five to that limit); the packing removes only that run's logs, so two runs with two tags may share $OUT.
# Warp must import: on the lent machine run the two receive.sh calls of stage-warp.sh first and
# export PYTHONPATH=$PWD:/root/stage/site (this checkout, run from source) before this script.
set -uo pipefail
cd "$(dirname "$0")/.."
# the lent machine's git metadata is older than the tree it is sent: the caller names the commit (README, staging)
[ -z "${COMMIT:-}" ] || export DROPSPH_COMMIT="$COMMIT"
# run both engines from source on the device (no install there): their packages map kernels/ and scenes/ in
# (see pyproject.toml), so the parts that run Python link them into the package folders first
from_source() {
  for root in . .gpu/base ${PROFILE_BASE:-}; do
    for sub in kernels scenes; do
      [ ! -d "$root/$sub" ] || [ -e "$root/dropsph_warp/$sub" ] || ln -s "../$sub" "$root/dropsph_warp/$sub"
    done
  done
}
# the sweep so far (session 20's H100 sweep with session 21's H200 parts) and whatever frontier-tol /
# frontier-fine have written, as frontier_${tag}-merged (the analysis compares times within one card only)
merge_frontier() {
  local parts=(benchmarks/results/frontier_gpu-s21-merged.json)
  for f in benchmarks/results/frontier_"${tag}"-{tol,tol24,fine,impact}.json; do
    [ ! -f "$f" ] || parts+=("$f")
  done
  python3 -m benchmarks.frontier --merge "${parts[@]}" --tag "${tag}-merged"
}
# an earlier commit's engine beside this checkout (git archive, without its results and tests): .gpu/base, .gpu/prev
write_checkout() {
  rm -rf "$1" && mkdir -p "$1" && git archive "$2" | tar -x -C "$1" && rm -rf "$1/benchmarks/results" "$1/tests" \
    && echo "wrote $1 ($(git rev-parse --short "$2"))" | tee -a "$log"
}
out=${OUT:-benchmarks/results}
mkdir -p "$out"
tag=${TAG:-gpu}
part_t=${PART_T:-280}
stamp=$(mktemp)
for part in "$@"; do
  log="$out/gpu_batch_${tag}_${part}.log"
  echo "== $part ($(date -u +%H:%M:%S))" | tee "$log"
  case "$part" in
    st3d)
      from_source
      timeout "$part_t" python3 -m benchmarks.validate_surface_tension --device cuda:0 --dims 3 \
        --resolutions3d ${ST3D_RES:-16 24 32} --set 'numerics.curvature_estimator="wide_normal"' \
        --tag "${tag}-3d-wide" >>"$log" 2>&1
      timeout "${STL_T:-60}" python3 -m benchmarks.validate_surface_tension --device cuda:0 --dims 3 \
        --resolutions3d 16 --set 'numerics.curvature_estimator="surface_layer"' \
        --tag "${tag}-3d-layer" >>"$log" 2>&1
      timeout "${RELAX_T:-60}" python3 -m benchmarks.validate_surface_tension --device cuda:0 --dims 3 \
        --resolutions3d ${RELAX_RES:-16 24} --cases relaxation --tag "${tag}-3d-relax" >>"$log" 2>&1 ;;
    speed)
      from_source
      timeout "$part_t" python3 -m benchmarks.bench_gpu_speed --device cuda:0 --base .gpu/base \
        --sizes ${SIZES:-1e4 1e5 1e6 4e6} --tag "$tag" --role-timeout "${ROLE_T:-150}" >>"$log" 2>&1 ;;
    drops)
      from_source
      timeout "$part_t" python3 -m benchmarks.frontier --device cuda --cases laplace oscillation \
        --budget $((part_t - 40)) --tag "${tag}-drops" >>"$log" 2>&1 ;;
    dt-trace)
      from_source
      timeout "$part_t" python3 -m benchmarks.impact_dt_trace --device cuda:0 --r-over-dx "${TRACE_RES:-32}" \
        --until 2.2 --budget $((part_t - 60)) --tag "${tag}-r${TRACE_RES:-32}" >>"$log" 2>&1 ;;
    ppe-probe)
      from_source
      res=${TRACE_RES:-32}
      ck="$out/impact_r${res}_at${PROBE_AT:-1.15}.npz"
      timeout "$part_t" python3 -m benchmarks.impact_dt_trace --device cuda:0 --r-over-dx "$res" \
        --until "${PROBE_AT:-1.15}" --checkpoint "$ck" --tag "${tag}-r${res}-to${PROBE_AT:-1.15}" >>"$log" 2>&1
      timeout "$part_t" python3 -m benchmarks.ppe_failure_probe --device cuda:0 --r-over-dx "$res" --checkpoint "$ck" \
        --max-steps "${PROBE_STEPS:-400}" --out-checkpoint "$out/ppe_probe_${tag}-before.npz" --tag "${tag}-r${res}" \
        >>"$log" 2>&1
      cp "$ck" "$ck.resume.npz"  # the resumed trace overwrites its checkpoint
      timeout "$part_t" python3 -m benchmarks.impact_dt_trace --device cuda:0 --r-over-dx "$res" \
        --until "${PROBE_UNTIL:-1.3}" --checkpoint "$ck.resume.npz" --resume --tag "${tag}-r${res}-resumed" >>"$log" 2>&1
      rm -f "$ck.resume.npz" ;;
    dot-check)
      from_source
      res=${TRACE_RES:-32}
      timeout $((part_t / 2)) python3 -m benchmarks.resume_divergence --device cuda:0 --r-over-dx "$res" \
        --live-until 1.15 --tag "${tag}-r${res}" >>"$log" 2>&1
      timeout $((part_t / 2)) python3 -m benchmarks.impact_dt_trace --device cuda:0 --r-over-dx "$res" \
        --until "${DOT_UNTIL:-1.6}" --budget $((part_t / 2 - 30)) --tag "${tag}-r${res}-dotfix" >>"$log" 2>&1 ;;
    impact)
      from_source
      timeout "$part_t" python3 -m benchmarks.validate_impact --device cuda:0 --r-over-dx ${IMP_RES:-24 32} \
        --set 'numerics.free_surface_condition="ghost_fill"' 'numerics.wall_velocity="morris"' \
        'physics.wetting="contact_angle"' 'solid.0.contact_angle=90.0' --tag "${tag}-ghost-ca90" >>"$log" 2>&1 ;;
    wetting3d)
      from_source
      timeout "$part_t" python3 -m benchmarks.validate_wetting --device cuda:0 --dim 3 --r-over-dx ${WET_RES:-12} \
        --set 'numerics.shifting_surface_normal="surface"' --set numerics.wall_image_lift=0.1 \
        --duration "${WET_DURATION:-auto}" ${WET_CASES:+--cases $WET_CASES} \
        --tag "${tag}-3d-snorm-lift01${WET_DURATION:+-t$WET_DURATION}" >>"$log" 2>&1 ;;
    cudatests)
      from_source
      timeout "$part_t" python3 -m pytest -q -rs -p no:cacheprovider tests/test_cuda.py tests/test_wide_normal_rows.py \
        tests/test_cg_fused.py tests/test_reductions.py tests/test_dirichlet_rows.py tests/test_warp_rows.py \
        >>"$log" 2>&1 ;;
    impact-variants)
      from_source
      timeout "$part_t" python3 -m benchmarks.impact_variants --device cuda:0 --graph --levels ${VAR_LEVELS:-24 32 40} \
        ${VAR_NAMES:+--variants $VAR_NAMES} --tag "${tag}-${VAR_TAG:-variants}" >>"$log" 2>&1 ;;
    row-form-diff)
      from_source
      timeout "$part_t" python3 -m benchmarks.row_form_diff --device cuda:0 --forms tiles warps \
        --case ${DIFF_CASES:-laplace_wetting cg} --steps 3 --tag "$tag" >>"$log" 2>&1 ;;
    same-results)
      PROFILE_BASE=.gpu/prev from_source
      timeout "$part_t" python3 -m benchmarks.check_same_results --device cuda:0 --base .gpu/prev --tag "$tag" \
        >>"$log" 2>&1 ;;
    prev)
      write_checkout .gpu/prev "${PREV:-HEAD~1}" ;;
    base)
      write_checkout .gpu/base 65d03a9 ;;
    frontier)
      from_source
      timeout "$part_t" python3 -m benchmarks.frontier --device cuda --budget $((part_t - 40)) \
        --tag "${tag}-full" >>"$log" 2>&1 ;;
    frontier-tol)
      from_source
      timeout "$part_t" python3 -m benchmarks.frontier --device cuda --configs isph-cg-1e-4-graph isph-cg-1e-3-graph \
        --budget $((part_t - 20)) --tag "${tag}-tol" >>"$log" 2>&1
      # and at the impact's R/dx 24, where the equal-error ratio was 2.6 (session 21): does CG 1e-3 reach 3x?
      timeout "${TOL24_T:-120}" python3 -m benchmarks.frontier --device cuda --cases impact --levels 24 \
        --configs isph-cg-1e-4-graph isph-cg-1e-3-graph wcsph-graph --tag "${tag}-tol24" >>"$log" 2>&1
      merge_frontier >>"$log" 2>&1 ;;
    frontier-fine)
      from_source
      timeout "$part_t" python3 -m benchmarks.frontier --device cuda --cases impact --levels 32 \
        --configs isph-cg-1e-4-graph wcsph-graph --budget $((part_t - 20)) --tag "${tag}-fine" >>"$log" 2>&1
      merge_frontier >>"$log" 2>&1 ;;
    cg-fused)
      from_source
      timeout "$part_t" python3 -m benchmarks.bench_cg_fused --device cuda:0 --levels ${CGF_LEVELS:-12 16 24 32} \
        --until "${CGF_UNTIL:-0.5}" --tag "$tag" >>"$log" 2>&1 ;;
    ppe-operator)
      from_source
      timeout "$part_t" python3 -m benchmarks.bench_ppe_operator --device cuda:0 --levels ${PPEOP_LEVELS:-24 32 48} \
        --tag "$tag" >>"$log" 2>&1 ;;
    kernel-replay)
      from_source
      timeout "$part_t" python3 -m benchmarks.bench_kernel_replay --device cuda:0 --sizes ${REPLAY_SIZES:-1e4 1e5 1e6} \
        --forms ${REPLAY_FORMS:-auto} \
        --tag "$tag" >>"$log" 2>&1 ;;
    frontier-impact)
      from_source
      timeout "$part_t" python3 -m benchmarks.frontier --device cuda --cases impact --levels ${IMPACT_LEVELS:-8 12 16 24 32} \
        --configs isph-cg-1e-4-graph isph-cg-1e-3-graph wcsph-graph wcsph-av0-graph --budget $((part_t - 20)) \
        --tag "${tag}-impact" \
        >>"$log" 2>&1
      merge_frontier >>"$log" 2>&1 ;;
    profile)
      from_source
      drop3d=(--set numerics.particle_spacing=3.125e-4 --set scene.dimension=3 --set "domain.lower=[-0.012, -0.012, -0.012]"
        --set "domain.upper=[0.012, 0.012, 0.012]" --set "physics.gravity=[0.0, 0.0, 0.0]"
        --set "fluid.0.center=[0.0, 0.0, 0.0]" --set numerics.support_ratio=3.0)
      impact=(--set numerics.particle_spacing=1.25e-4 --set physics.surface_tension=0.07
        --set 'physics.surface_tension_model="laplace_pressure"' --set "fluid.0.center=[0.0, 0.0023, 0.0]"
        --set "fluid.0.velocity=[0.0, -1.32, 0.0]" --set numerics.support_ratio=3.0)
      if [ -n "${PROFILE_BASE:-}" ]; then
        (cd "$PROFILE_BASE" && PYTHONPATH="$PWD:${PYTHONPATH#*:}" timeout $((part_t / 4)) python3 -m dropsph_warp plan \
          scenes/laplace_2d.toml "${drop3d[@]}" --profile 20 --device cuda:0 \
          --json "$OLDPWD/benchmarks/results/profile_${tag}-drop3d-base.json") >>"$log" 2>&1
      fi
      timeout $((part_t / 2)) python3 -m dropsph_warp plan scenes/laplace_2d.toml "${drop3d[@]}" --profile 20 \
        --device cuda:0 --json "benchmarks/results/profile_${tag}-drop3d.json" >>"$log" 2>&1
      timeout $((part_t / 2)) python3 -m dropsph_warp plan scenes/droplet_on_plate.toml "${impact[@]}" --profile 20 \
        --device cuda:0 --json "benchmarks/results/profile_${tag}-impact.json" >>"$log" 2>&1 ;;
    *) echo "unknown part $part" | tee -a "$log" ;;
  esac
  echo "== $part rc=$? ($(date -u +%H:%M:%S))" | tee -a "$log"
  tail -25 "$log"
done
if [ "$out" != benchmarks/results ]; then
  if [ -n "${PACK:-}" ]; then
    # this run's results and logs only: another run's archive in the same $OUT (session 28 lost one) stays
    find benchmarks/results -newer "$stamp" -type f -print0 | tar czf "$out/gpu_${tag}.tgz" --null -T - \
      "$out"/gpu_batch_"${tag}"_*.log
    rm -f "$out"/gpu_batch_"${tag}"_*.log
  else
    find benchmarks/results -newer "$stamp" -type f -exec cp {} "$out"/ \;
  fi
fi
rm -f "$stamp"
