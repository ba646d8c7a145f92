#!/usr/bin/env bash
# MOPO pilot (issue 38 item 5; exploratory): MOPO (SAC, and TD3+BC as its base) against TD3+BC with the same budget
# (4,000 x 256 updates, K = 1), on the paper-claim study's 303-episode latents, tested on the world-model pilots'
# 30 tracks (seed 2026122299). Resumable: a finished step is skipped, a killed training resumes (--resume).
# usage: run.sh OUT DATA WM [SEED...]   (DATA: runs/paper-claim/data/latent; WM: an `ldt train-world-model` of it)
# seed 0's folders are ROW, the others' ROW-sSEED; CPU (user sys) of each step lands in ROW.time / ROW.eval.time
set -euo pipefail
OUT=${1:?out}; DATA=${2:?latent dataset}; WM=${3:?world model}; shift 3
SEEDS=("${@:-0}")
mkdir -p "$OUT"
train() {  # folder, seed, model, extra flags...
  local name=$1 seed=$2 model=$3; shift 3
  local resume=(); [ -d "$OUT/$name" ] && resume=(--resume)
  [ -f "$OUT/$name/test.json" ] && return
  /usr/bin/time -a -f "%U %S" -o "$OUT/$name.time" ldt train "$model" --dataset "$DATA" --preset cpu --steps 4000 \
    --batch-size 256 --seed "$seed" --threads 1 --out "$OUT/$name" "${resume[@]}" "$@"
}
test_on_tracks() {
  [ -f "$OUT/$1/test.json" ] && return
  /usr/bin/time -f "%U %S" -o "$OUT/$1.eval.time" ldt eval --policy "$OUT/$1" --episodes 30 --seed 2026122299 \
    --workers 1 --out "$OUT/$1/test.json"
}
for seed in "${SEEDS[@]}"; do
  sfx=""; [ "$seed" != 0 ] && sfx="-s$seed"
  train "td3bc$sfx" "$seed" td3bc && test_on_tracks "td3bc$sfx"
  train "mopo-td3bc$sfx" "$seed" mopo --world-model "$WM" --base td3bc && test_on_tracks "mopo-td3bc$sfx"
  if [ "$seed" = 0 ]; then  # SAC: with the dreams (MOPO's own), and without them (its rollouts unused)
    train mopo 0 mopo --world-model "$WM" && test_on_tracks mopo
    train sac-real 0 mopo --world-model "$WM" --real-ratio 1 && test_on_tracks sac-real
  fi
done
