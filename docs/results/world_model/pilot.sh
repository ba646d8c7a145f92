#!/bin/bash
# Exploratory pilot for issue 38 at the 303-episode scale (not pre-registered): world model, dream vs real
# ranking of snapshots, dream cost, and BC-10% with / without imagined data, 1 training seed, 30 fresh test seeds.
# Each step is skipped when its output exists (resumable); CPU-seconds per step go to cpu.log.
set -u
mkdir -p "${PILOT_DIR:-runs/pilot}"; cd "${PILOT_DIR:-runs/pilot}"  # run from the repository root after the study's data stage
export HF_HUB_OFFLINE=1
L=${LATENT:-$OLDPWD/runs/paper-claim/data/latent}
LDT=${LDT:-ldt}
TEST=2026122299   # a fresh draw: not the paper-claim study's registered 2026122201
step() {  # name, output, command...
  local name=$1 out=$2; shift 2
  [ -e "$out" ] && { echo "skip $name"; return; }
  local t0=$(date +%s)
  /usr/bin/time -f "$name %U user %S sys %e wall" -a -o cpu.log "$@" > "logs/$name.log" 2>&1 || { echo "FAILED $name"; return 1; }
  echo "done $name in $(( $(date +%s) - t0 )) s"
}
mkdir -p logs
chainA() {
  step wm wm/config.json $LDT train-world-model --dataset $L --out wm --preset cpu --threads 1
  step bc10 bc10/config.json $LDT train bc --dataset $L --out bc10 --preset cpu --steps 3000 --batch-size 64 --seed 0 --snapshots 5 --threads 1 --top-percent 10
  step bc10-real bc10/validation.json $LDT select-checkpoint --policy bc10 --episodes 10 --renderer fast
  [ -e bc10-real.json ] || cp bc10/validation.json bc10-real.json
  [ -d bc10-dream ] || { mkdir bc10-dream && cp -r bc10/snapshots bc10/config.json bc10-dream/ 2>/dev/null; cp bc10/*.json bc10-dream/ 2>/dev/null; rm -f bc10-dream/validation.json; }
  step bc10-dream bc10-dream/validation.json $LDT select-checkpoint --policy bc10-dream --world-model wm --episodes 50
  step bench-dream bench_dream.json python ${REPO:-$OLDPWD}/scripts/bench_dream.py --policy bc10/selected --world-model wm --episodes 8 --rounds 3 --json bench_dream.json
}
chainB() {
  step dt dt/config.json $LDT train dt --dataset $L --out dt --preset cpu --steps 3000 --batch-size 64 --seed 0 --snapshots 5 --threads 1
  step dt-real dt/validation.json $LDT select-checkpoint --policy dt --episodes 10 --renderer fast
  [ -e dt-real.json ] || cp dt/validation.json dt-real.json
  [ -d dt-dream ] || { mkdir dt-dream && cp -r dt/snapshots dt-dream/ && cp dt/*.json dt-dream/; rm -f dt-dream/validation.json; }
  while [ ! -e wm/config.json ]; do sleep 20; done
  step dt-dream dt-dream/validation.json $LDT select-checkpoint --policy dt-dream --world-model wm --episodes 50
}
chainC() {  # after both: imagination as data, then the filtered BC with and without it on the same test seeds
  step imagine imagined/meta/info.json $LDT imagine --world-model wm --policy dt/selected --policy bc10/selected --segments 512 --horizon 200 --seed 0 --threads 1 --out imagined
  step bc10-img bc10-img/config.json $LDT train bc --dataset $L --imagined imagined --imagined-fraction 0.25 --out bc10-img --preset cpu --steps 3000 --batch-size 64 --seed 0 --snapshots 5 --threads 1 --top-percent 10
  step bc10-img-real bc10-img/validation.json $LDT select-checkpoint --policy bc10-img --episodes 10 --renderer fast
  step test-bc10 test_bc10.json $LDT eval --policy bc10/selected --episodes 30 --seed $TEST --out test_bc10.json &
  step test-bc10-img test_bc10_img.json $LDT eval --policy bc10-img/selected --episodes 30 --seed $TEST --out test_bc10_img.json
  wait
}
case "${1:-all}" in
  A) chainA ;; B) chainB ;; C) chainC ;;
  all) chainA & chainB & wait; chainC ;;
esac
echo pilot finished
