#!/usr/bin/env bash
# The paper preset trained on Aloe from scratch (no synthetic start), on one
# GPU: the preset's range (192 px: the soft argmin starts at 95.5 px) beside
# --maxdisp 128 (63.5 px), side by side, each cut at TRAIN_S seconds and
# scored by `eval --device cuda` from its last checkpoint (every 250 steps).
#   here:   mkdir -p .scratch-carry/bin .scratch-carry/pairs &&
#           cp target/release/{train,eval} .scratch-carry/bin/ && strip .scratch-carry/bin/* &&
#           cp -r runs/aloe/half/aloe .scratch-carry/pairs/ &&
#           tar -C .scratch-carry -cJf .device-carry-scratch.tar.xz bin pairs
#   there:  scripts/gpu-scratch.sh          (carrying .device-carry-scratch.tar.xz)
set -uo pipefail
cd "$(dirname "$0")/.."
out=${OUT:?the device call sets OUT}
work=/tmp/gpu-scratch
rm -rf "$work" && mkdir -p "$work" && tar -C "$work" -xJf .device-carry-scratch.tar.xz
one() {
    local name=$1
    shift
    timeout "${TRAIN_S:-190}" "$work/bin/train" --data "pairs:$work/pairs" --preset paper \
        --device cuda --precision tf32 --crop 128x256 --steps 3000 --lr-halve-every 1500 \
        --checkpoint-every 250 --validate-every 3000 --quiet --out "$work/$name" "$@" \
        >"$out/$name.log" 2>&1
    echo "train exit $?" >>"$out/$name.log"
    local ckpt
    ckpt=$(ls "$work/$name"/checkpoints/step-*.safetensors | tail -n 1)
    echo "scored: $ckpt" >>"$out/$name.log"
    "$work/bin/eval" --checkpoint "$ckpt" --device cuda --data "pairs:$work/pairs" --split all \
        --out "$out/$name.json" >>"$out/$name.log" 2>&1
}
one range192 &
one range128 --maxdisp 128 &
wait
tail -n 8 "$out"/*.log
