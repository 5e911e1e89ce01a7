#!/bin/sh
# Every GPU measurement in one call (GPU time is scarce; each part has its own
# time limit and writes under $OUT as it goes, so a part cut short keeps what it did):
#   sh scripts/gpu_round.sh OUT_DIR [BASE_CHECKOUT] [PART ...]   (parts: tests bench train prep study identify
#   irregularity evaluate, and side fine study2 studyside studyfine ray raydrivers rounding fastmath kernelside
#   mismatch same beams idside window wholerun,
#   not in the default;
#   default all; a call is limited to 600 s, so a round is usually split over two calls; PACK=1: what
#   the parts wrote in one archive, $OUT/round.tar.xz, for a machine that brings back few files)
# 1. the CUDA tests of the kernels (the layouts against the three-launch step, CPU-free ones);
# 2. bench_gpu.py: throughput against batch size, every layout, old kernel side by side (BASE);
# 3. bench_host_prep.py on all cores; 4. a 1000-sample study end to end (0.5 m elements);
# 5. identify: one 110 m section of en50318 on the default mesh; train: bench_train.py (one
# pantograph against the checkout in $HEAD, the cost of a second one); irregularity: the
# irregularity study (default mesh); evaluate: identify's reported set on seed18; mismatch:
# identify's reported set under every mismatch condition, 6-span en50318 on the default mesh
# (CONDITIONS: which, default all; each up to 200 s, the tension and combined ones the longest: their
# refinement runs a batch for each tension it fits, so a call of 600 s takes two or three).
# (BATCHES: the bench's batch sizes, FINE_BATCHES the part fine's (default 1 256 1024), BENCH_S its time limit, ONLY its layouts (bench_gpu.py --only); STUDY_RUNS: study2's runs, e.g. "w250 w1000" after the bench
# has compiled the kernels)
OUT=${1:?OUT_DIR}; BASE=${2:-}; shift; shift
# the studies need filelock, which the GPU image lacks: carried as a wheel in .device/wheels
if [ -d .device/wheels ] && ls .device/wheels/*.whl > /dev/null 2>&1; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .device/wheels/*.whl \
    && export PYTHONPATH="/tmp/site${PYTHONPATH:+:$PYTHONPATH}"
fi
PARTS=${*:-tests bench train prep study identify irregularity evaluate}
mkdir -p "$OUT"
TMP=$(mktemp -d)  # what need not come back (the studies' tables, the 0.5 m model): at most 8 files do
T() { lim=$1; shift; timeout "$lim" "$@"; echo "rc=$? $*" >> "$OUT/parts.log"; }
has() { case " $PARTS " in *" $1 "*) return 0;; esac; return 1; }
# Warp's, Ray's and this tree's Python files compiled to bytecode, as pip installs them: a wheel
# carried with `pip --target --no-compile` has none, and the GPU image's imports write none
# (PYTHONDONTWRITEBYTECODE=1), so each fresh process would compile them again (on an H100 Ray's
# import took 0.98-1.18 s so, 0.52-0.55 s compiled)
for pkg in warp ray oclwarp; do
  dir=$(python -c "import os, $pkg; print(os.path.dirname($pkg.__file__))" 2>/dev/null) || continue
  python -m compileall -q -j 0 "$dir" > /dev/null 2>&1
  echo "bytecode: $(find "$dir" -name '*.pyc' | wc -l) .pyc files under $dir" >> "$OUT/parts.log"
done
python -m compileall -q -j 0 kernels viz scripts > /dev/null 2>&1
# -o addopts=: the GPU machine has no pytest-xdist (the suite's -n) and runs the CUDA tests alone; on a fresh
# machine they compile every layout's kernels (180-190 s on an H200; TESTS_S, default 300 s, their limit)
has tests && T ${TESTS_S:-300} python -m pytest -q -o addopts= -m "not slow" tests/test_engine.py -k "cuda" -p no:cacheprovider > "$OUT/tests.log" 2>&1
has bench && T ${BENCH_S:-420} python scripts/bench_gpu.py --device cuda:0 --out "$OUT" ${BASE:+--base "$BASE"} --element-m 0.5 \
    --batches ${BATCHES:-1 256 1024 4096} --parts throughput ${ONLY:+--only $ONLY} > "$OUT/bench_gpu.log" 2>&1
has train && T 240 python scripts/bench_train.py --device cuda:0 ${HEAD:+--base "$HEAD"} --pairs 3 \
    --out "$OUT/bench_train_gpu.json" > "$OUT/bench_train.log" 2>&1
has prep && T 60 python scripts/bench_host_prep.py --samples 400 --workers 15 --out "$OUT/host_prep.json" > "$OUT/host_prep.log" 2>&1
{ has study || has study2 || has studyside || has ray; } && python - > "$TMP/model05.toml" <<'PY'
import dataclasses
from oclwarp.model import load_model, model_to_toml
m = load_model("en50318")
print(model_to_toml(dataclasses.replace(m, name="en50318_05", catenary=dataclasses.replace(m.catenary, max_element_length_m=0.5))))
PY
has study && T 120 python -m oclwarp montecarlo --model "$TMP/model05.toml" --samples 1000 --speed 320 --device cuda:0 \
    --batch 1000 --workers 15 --json --out "$TMP/mc.parquet" > "$OUT/mc.json" 2> "$OUT/mc.log"
# side: the older checkout's default kernel and today's fastest layouts only, in one process's
# run each, side by side (a short call where the full bench does not fit)
has side && T 200 python scripts/bench_gpu.py --device cuda:0 --out "$OUT/side" ${BASE:+--base "$BASE"} --element-m 0.5 \
    --batches 1 256 4096 --parts throughput --only fused:160 resident:512 > "$OUT/bench_side.log" 2>&1
# fine: the throughput table on the default mesh (0.22 m), today's candidates and the base side by side
has fine && T 300 python scripts/bench_gpu.py --device cuda:0 --out "$OUT/fine" ${BASE:+--base "$BASE"} --element-m 0.22 \
    --batches-fine ${FINE_BATCHES:-1 256 1024} --parts throughput > "$OUT/bench_fine.log" 2>&1
# study2: the study warm (the first run compiles the kernels a fresh machine lacks), in batches of
# 250 (host preparation of one batch behind the engine's run of the one before) and of 1000
for run in ${STUDY_RUNS:-c250 w250 w1000}; do  # c: cold, w: warm; then the batch
  has study2 && T 60 python -m oclwarp montecarlo --model "$TMP/model05.toml" --samples 1000 --speed 320 --device cuda:0 \
      --batch "${run#?}" --workers 15 --json --out "$TMP/mc_$run.parquet" > "$OUT/mc_$run.json" 2> "$OUT/mc_$run.log"
done
# studyside: the warm 0.5 m study in batches of 250, this tree and BASE (a checkout) alternated, each
# in a fresh process (STUDYSIDE_PAIRS pairs, default 3), after a cold run that compiles the kernels
if has studyside; then
  T 120 python -m oclwarp montecarlo --model "$TMP/model05.toml" --samples 1000 --speed 320 --device cuda:0 \
      --batch 250 --workers 15 --json --out "$TMP/ss_cold.parquet" > "$OUT/studyside_cold.json" 2>&1
  for k in $(seq ${STUDYSIDE_PAIRS:-3}); do
    for tree in . ${BASE:+"$BASE"}; do
      tag=$( [ "$tree" = . ] && echo head || echo base )
      # python -m puts the working folder first on the path: each tree's oclwarp from its own folder
      (cd "$tree" && T 60 python -m oclwarp montecarlo --model "$TMP/model05.toml" --samples 1000 \
          --speed 320 --device cuda:0 --batch 250 --workers 15 --json --out "$TMP/ss_${tag}_$k.parquet" \
          > "$OUT/studyside_${tag}_$k.json" 2>&1)
    done
  done
fi
# studyfine: the same study on the default mesh (0.22 m), cold then warm in batches of 250 and 1000
for run in ${STUDY_RUNS:-c250 w250 w1000}; do
  has studyfine && T 120 python -m oclwarp montecarlo --model en50318 --samples 1000 --speed 320 --device cuda:0 \
      --batch "${run#?}" --workers 15 --json --out "$TMP/mcf_$run.parquet" > "$OUT/mcfine_$run.json" 2> "$OUT/mcfine_$run.log"
done
# ray: the 0.5 m study (RAY_SAMPLES, default 1000) on Ray with the GPU's one engine against the
# same study in one process, cold then warm (RAY_REPEAT studies each way, alternated; Ray's actors
# kept between them), after a small study that compiles the kernels (so that neither way's first
# study pays it); needs ray importable (a wheel carried, unpacked on PYTHONPATH); a study past RAY_DRIVER_S
# (default 120 s) ends it with the stacks (py-spy on PATH) and the Ray session's logs
has ray && T 120 python -m oclwarp montecarlo --model "$TMP/model05.toml" --samples 250 --speed 320 --device cuda:0 \
    --batch ${RAY_BATCH:-250} --workers 15 --json --out "$TMP/ray_compile.parquet" > "$OUT/ray_compile.json" 2>&1
has ray && T ${RAY_S:-300} python scripts/bench_ray.py --device cuda:0 --element-m 0.5 --samples ${RAY_SAMPLES:-1000} \
    --batch ${RAY_BATCH:-250} --repeat ${RAY_REPEAT:-3} --driver-timeout ${RAY_DRIVER_S:-120} --workers 15 \
    --out "$OUT/ray_gpu.json" > "$OUT/ray.log" 2>&1
# raydrivers: the same study, each a driver of its own against a Ray head the bench starts, the
# actors kept between drivers (bench_ray.py --drivers; it compiles the kernels first; a driver past
# RAY_DRIVER_S, default 120 s, ends it with that driver's log, the head's, and with py-spy on PATH every
# Ray process's stacks; the pairs done kept in the report; RAY_WARM=1: the actors brought up by a warm-up
# driver first, bench_ray.py --warm-up)
has raydrivers && T ${RAY_S:-300} python scripts/bench_ray.py --device cuda:0 --element-m 0.5 --samples ${RAY_SAMPLES:-1000} \
    --batch ${RAY_BATCH:-250} --drivers ${RAY_DRIVERS:-3} --driver-timeout ${RAY_DRIVER_S:-120} --workers 15 \
    ${RAY_WARM:+--warm-up} --out "$OUT/ray_drivers.json" > "$OUT/ray_drivers.log" 2>&1
# window: one run, the window kernel in 64 and 128 blocks against the owned fused kernel in 16, side by
# side at both meshes (scripts/bench_window.py), then the engine's measured choice for 1 and 8 runs
# (scripts/bench_choice.py)
has window && T ${WINDOW_S:-240} python scripts/bench_window.py --device cuda:0 --meshes 0.22 0.5 --steps 9 \
    --parts 64 128 --rounds 3 --out "$OUT/window" > "$OUT/window.log" 2>&1
has window && T 150 python scripts/bench_choice.py --device cuda:0 --batches 1 8 --rounds 2 > "$OUT/choice.log" 2>&1
# rounding: one batch of the 0.5 m mesh (ROUNDING_BATCH, default 250) in every candidate layout, their
# forces against each other, and choose_layout's timing of them repeated (scripts/layout_rounding.py)
has rounding && T ${ROUNDING_S:-240} python scripts/layout_rounding.py --device cuda:0 --element-m 0.5 \
    --batch ${ROUNDING_BATCH:-250} --timings 5 --out "$OUT/layout_rounding.json" > "$OUT/layout_rounding.log" 2>&1
# fastmath: the kernels with fast float32 math against IEEE float32, alternated in fresh processes
# (0.5 m and the default mesh in their fastest batch layouts, one run at the default mesh)
has fastmath && T ${FASTMATH_S:-420} python scripts/bench_fast_math.py --device cuda:0 --rows 0.5:resident:512:1:8448 \
    0.22:resident:1024:1:1024 0.22:fused:352:16:1 --rounds ${FASTMATH_ROUNDS:-1} --out "$OUT" > "$OUT/fast_math.log" 2>&1
# kernelside: this tree's kernels against BASE's (a checkout of the same API), alternated in fresh
# processes (KSIDE_ROUNDS rounds, default 2), in the batch layouts that win at each mesh (KSIDE_ROWS)
has kernelside && T ${KSIDE_S:-420} python scripts/bench_fast_math.py --device cuda:0 --base "$BASE" --no-reference \
    --rows ${KSIDE_ROWS:-0.5:resident:512:1:8448 0.22:resident:1024:1:1024} --rounds ${KSIDE_ROUNDS:-2} \
    --out "$OUT/kernelside" > "$OUT/kernelside.log" 2>&1
# beams: the wires with and without bending, the stitched line, the paper study's baseline with
# bending (scripts/beams_study.py), and the default mesh's convergence with bending
has beams && T 300 python scripts/beams_study.py --device cuda:0 --parts stats paper --out "$OUT/beams_gpu.json" \
    > "$OUT/beams.log" 2>&1
has beams && T 240 python scripts/convergence.py --device cuda:0 --levels 3 --out "$OUT/convergence_gpu.json" \
    > "$OUT/convergence.log" 2>&1
# idside: identification side by side with BASE (a checkout with its scripts/): the exact
# condition's 56 sections of 6-span en50318 on the default mesh (15 workers), then a lone section
# twice, alternated (IDSIDE_S: each run's limit, default 240 s)
if has idside; then
  for tree in . ${BASE:+"$BASE"}; do
    tag=$( [ "$tree" = . ] && echo head || echo base )
    T ${IDSIDE_S:-240} python "$tree/scripts/evaluate_identify.py" --model en50318 --spans 6 --set reported --condition exact \
        --device cuda:0 --healthy 20 --dz-mm -7 -5 -4 -3 3 4 5 7 --dz-per-dropper 4 --workers 15 \
        --out "$TMP/idside_$tag" > "$OUT/idside_$tag.log" 2>&1
    [ -d "$TMP/idside_$tag" ] && cp "$TMP/idside_$tag"/*.json "$OUT/idside_many_$tag.json"
  done
  for k in 1 2; do
    for tree in . ${BASE:+"$BASE"}; do
      tag=$( [ "$tree" = . ] && echo head || echo base )
      T 120 python "$tree/scripts/time_identify.py" --device cuda:0 --out "$OUT/idside_one_${tag}_$k.json" \
          >> "$OUT/idside_one.log" 2>&1
    done
  done
fi
# identify: the lone section three times: the first compiles what the machine lacks, the second warm, the
# third with the trace's run and the lines from the line's first support (--lead-spans 4, the wire's entry)
has identify && T 120 python scripts/time_identify.py --device cuda:0 --profile 40 --out "$OUT/identify_h100.json" > "$OUT/identify.log" 2>&1
has identify && T 120 python scripts/time_identify.py --device cuda:0 --out "$OUT/identify_warm.json" > "$OUT/identify_warm.log" 2>&1
has identify && T 120 python scripts/time_identify.py --device cuda:0 --lead-spans 4 --out "$OUT/identify_lead4.json" \
    > "$OUT/identify_lead4.log" 2>&1
# wholerun: a whole inspection run identified section by section (scripts/whole_run_lines.py: 10-span
# en50318 over 110-440 m, the default mesh), twice: the first compiles what the machine lacks
for k in 1 2; do
  has wholerun && T 120 python scripts/whole_run_lines.py --device cuda:0 --element-m 0.22 --workers 15 \
      --out "$OUT/whole_run_$k.json" > "$OUT/whole_run_$k.log" 2>&1
done
has irregularity && T 240 python scripts/irregularity_study.py --model en50318 --std-mm 0 2 4 6 8 10 --lines 8 \
    --corr-m 110 --pantographs 1 2 --spacing 100 --device cuda:0 --workers 15 --out "$OUT" > "$OUT/irregularity.log" 2>&1
has evaluate && T 330 python scripts/evaluate_identify.py --model seed18 --set reported --device cuda:0 --element-m 0.5 \
    --healthy 6 --dz-per-dropper 2 --workers 15 --out "$OUT" > "$OUT/evaluate.log" 2>&1
# same: the same-model sets (the identifier's own line and mesh, 0.5 m), 10-span en50318 and seed18, both at once
# and beside the mismatch conditions
# (SAME_SETS: which sets, default reported; each model and set at once, SAME_WORKERS each, default 7)
for set in ${SAME_SETS:-reported}; do
  for m in en50318 seed18; do
    has same && T ${SAME_S:-300} env OMP_NUM_THREADS=${SAME_WORKERS:-7} python scripts/evaluate_identify.py --model $m \
        --set $set --element-m 0.5 --healthy 6 --dz-per-dropper 2 --device cuda:0 --workers ${SAME_WORKERS:-7} \
        --out "$OUT/same" > "$TMP/same_${m}_$set.log" 2>&1 &
  done
done
# (ID_OPTIONS: the identifier's options for every condition, e.g. "--option speed_probe=0.001";
# MISMATCH_S: each condition's limit, default 200 s; JOBS: conditions run at once, default 1, each with
# 15 / JOBS workers: an identification is mostly host work, so three at once share the GPU well)
J=${JOBS:-1}; W=$((15 / J)); n=0
for cond in ${CONDITIONS:-exact irregularity pantograph tension fine coloured combined beams overlap start}; do
  has mismatch || break
  T ${MISMATCH_S:-200} env OMP_NUM_THREADS=$W python scripts/evaluate_identify.py --model en50318 --spans 6 --set reported \
      --condition "$cond" --device cuda:0 --healthy 20 --dz-mm -7 -5 -4 -3 3 4 5 7 --dz-per-dropper 4 --workers $W ${ID_OPTIONS:-} \
      --out "$TMP/mismatch" > "$TMP/mismatch_$cond.log" 2>&1 &
  n=$((n + 1)); [ $((n % J)) -eq 0 ] && wait
done
wait
tail -n 5 "$TMP"/*.log > "$OUT/tails.log" 2>/dev/null
# every condition's whole record (each case's seed, errors and fit) in one archive (at most 8 files
# come back), and their summaries in one file to read at once
has mismatch && [ -d "$TMP/mismatch" ] && tar -cJf "$OUT/mismatch_cases.tar.xz" -C "$TMP" mismatch
has mismatch && python - "$TMP/mismatch" > "$OUT/mismatch.json" <<'PY'
import json, pathlib, sys
out = {}
for p in sorted(pathlib.Path(sys.argv[1]).glob("*.json")):
    r = json.loads(p.read_text())
    out[r["condition"]] = {k: r[k] for k in ("summary", "traces", "truth_s", "identify_s", "lines_simulated", "device", "element_m")}
    out[r["condition"]]["cases"] = [{k: c[k] for k in ("defects_true", "found", "band_sigma_N", "top_drop")} for c in r["cases"]]
print(json.dumps(out, indent=1))
PY
# PACK=1: every file the parts wrote into one archive, $OUT/round.tar.xz, with parts.log beside it (a
# lent machine's call brings back at most 8 files, the first by name: a round's parts write more)
if [ -n "${PACK:-}" ]; then
  (cd "$OUT" && find . -type f ! -name parts.log ! -name round.tar.xz | tar -cJf round.tar.xz --remove-files -T - \
    && find . -mindepth 1 -type d -empty -delete)
fi
