#!/usr/bin/env bash
# MOPO pilot (issue 38 item 5; exploratory, one training seed): MOPO (SAC, and TD3+BC as its base) against
# TD3+BC with the same budget, on the paper-claim study's 303-episode latents, tested on the world-model pilots'
# 30 tracks (seed 2026122299). Resumable: a finished step is skipped, a killed training resumes (--resume).
# usage: run.sh OUT DATA WM   (DATA: runs/paper-claim/data/latent; WM: an `ldt train-world-model` of it)
set -euo pipefail
OUT=${1:?out}; DATA=${2:?latent dataset}; WM=${3:?world model}
mkdir -p "$OUT"
common=(--dataset "$DATA" --preset cpu --steps 4000 --batch-size 256 --seed 0 --threads 1)
train() {  # name, model, extra flags...
  local name=$1 model=$2; shift 2
  local resume=(); [ -d "$OUT/$name" ] && resume=(--resume)
  /usr/bin/time -a -f "%U %S" -o "$OUT/$name.time" ldt train "$model" "${common[@]}" --out "$OUT/$name" "${resume[@]}" "$@"
}
test_on_tracks() {
  [ -f "$OUT/$1/test.json" ] && return
  /usr/bin/time -f "%U %S" -o "$OUT/$1.eval.time" ldt eval --policy "$OUT/$1" --episodes 30 --seed 2026122299 \
    --threads 1 --out "$OUT/$1/test.json"
}
train td3bc td3bc
train mopo mopo --world-model "$WM"
train mopo-td3bc mopo --world-model "$WM" --base td3bc
for row in td3bc mopo mopo-td3bc; do test_on_tracks "$row"; done
