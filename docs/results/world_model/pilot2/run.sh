#!/bin/bash
# Exploratory pilot 2 for issue 38 (not pre-registered), after fixing three things the first pilot exposed: dreaming
# policies now start from the real prefix (their context, true timesteps), an imagined window learns only its dreamt
# actions (its real prefix was a behaviour policy's), and a world model trained 3x longer with a cosine learning rate
# (wm2). Same data, same bc-10% baseline (pilot/bc10, seed 0) and the same 30 fresh test tracks (2026122299).
# Each step is skipped when its output exists (resumable); CPU-seconds per step go to cpu.log.
set -u
cd /work/runs/pilot2
export HF_HUB_OFFLINE=1 PYTHONPATH=${CODE:-/work/wt2}
L=/work/runs/paper-claim/data/latent
P=/work/runs/pilot
LDT=/work/main/.venv/bin/ldt
TEST=2026122299
step() {  # name, output, command...
  local name=$1 out=$2; shift 2
  [ -e "$out" ] && { echo "skip $name"; return; }
  local t0=$(date +%s)
  /usr/bin/time -f "$name %U user %S sys %e wall" -a -o cpu.log "$@" > "logs/$name.log" 2>&1 || { echo "FAILED $name"; return 1; }
  echo "done $name in $(( $(date +%s) - t0 )) s"
}
mkdir -p logs
v1() {  # imagination with horizon 50 (where the replayed return still tracks the real one), filter on
  step imagine-h50 img-h50/meta/info.json $LDT imagine --world-model wm2 --policy $P/dt/selected --policy $P/bc10/selected --segments 1024 --horizon 50 --seed 0 --threads 1 --out img-h50
  step bc10-img-h50 bc10-img-h50/config.json $LDT train bc --dataset $L --imagined img-h50 --imagined-fraction 0.25 --out bc10-img-h50 --preset cpu --steps 3000 --batch-size 64 --seed 0 --snapshots 5 --threads 1 --top-percent 10
  step bc10-img-h50-real bc10-img-h50/validation.json $LDT select-checkpoint --policy bc10-img-h50 --episodes 10 --renderer fast
  step test-bc10-img-h50 test_bc10_img_h50.json $LDT eval --policy bc10-img-h50/selected --episodes 30 --seed $TEST --out test_bc10_img_h50.json
}
v2() {  # the same, but dreams only bc-10% (not the whole-mixture DT) and start only in the top 10% of episodes
  step imagine-top10 img-top10/meta/info.json $LDT imagine --world-model wm2 --policy $P/bc10/selected --top-percent 10 --segments 1024 --horizon 50 --seed 0 --threads 1 --out img-top10
  step bc10-img-top10 bc10-img-top10/config.json $LDT train bc --dataset $L --imagined img-top10 --imagined-fraction 0.25 --out bc10-img-top10 --preset cpu --steps 3000 --batch-size 64 --seed 0 --snapshots 5 --threads 1 --top-percent 10
  step bc10-img-top10-real bc10-img-top10/validation.json $LDT select-checkpoint --policy bc10-img-top10 --episodes 10 --renderer fast
  step test-bc10-img-top10 test_bc10_img_top10.json $LDT eval --policy bc10-img-top10/selected --episodes 30 --seed $TEST --out test_bc10_img_top10.json
}
chain() {  # name, extra train flags...: train bc-10% (seed and data in the flags), choose on 10 real episodes, test
  local name=$1; shift
  step $name $name/config.json $LDT train bc --dataset $L --out $name --preset cpu --steps 3000 --batch-size 64 --snapshots 5 --threads 1 --top-percent 10 "$@"
  step $name-real $name/validation.json $LDT select-checkpoint --policy $name --episodes 10 --renderer fast
  step test-$name test_$name.json $LDT eval --policy $name/selected --episodes 30 --seed $TEST --out test_$name.json
}
v3() {  # a second training seed of bc-10% alone and of v2 (the same imagined data)
  chain bc10-s1 --seed 1 &
  chain bc10-img-top10-s1 --seed 1 --imagined img-top10 --imagined-fraction 0.25 &
  wait
}
v4() {  # v2's ablation: the same dreams, every continuation kept (no filter)
  step imagine-top10-all img-top10-all/meta/info.json $LDT imagine --world-model wm2 --policy $P/bc10/selected --top-percent 10 --segments 1024 --horizon 50 --seed 0 --threads 1 --keep-all --out img-top10-all
  chain bc10-img-top10-all --seed 0 --imagined img-top10-all --imagined-fraction 0.25
}
v5() {  # a third training seed of bc-10% alone and of v2
  chain bc10-s2 --seed 2 &
  chain bc10-img-top10-s2 --seed 2 --imagined img-top10 --imagined-fraction 0.25 &
  wait
}
case "${1:-v1}" in
  v1) v1 ;;
  v2) v2 ;;
  v3) v3 ;;
  v4) v4 ;;
  v5) v5 ;;
esac
echo pilot2 $1 finished
