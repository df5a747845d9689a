#!/usr/bin/env bash
# One device call: `adapt` (docs/real-pairs.md) with the paper preset on the
# Aloe pair (scripts/aloe-benchmark.sh's half-resolution folder), seeds
# in parallel on the one GPU, then `eval --device cuda` of each adapted
# checkpoint on the pair. Every log under $OUT.
#   here:  mkdir -p .adapt-carry/bin && cp .device-carry/bin/{adapt,eval} .adapt-carry/bin/ &&
#          cp -r runs/aloe/half .adapt-carry/aloe && tar -C .adapt-carry -cJf .device-carry-adapt.tar.xz bin aloe
#   there: SEEDS="0 1" bash scripts/gpu-adapt.sh   (carrying .device-carry-adapt.tar.xz)
set -uo pipefail
cd "$(dirname "$0")/.."
out=${OUT:?the device call sets OUT}
mkdir -p .adapt-carry && tar -C .adapt-carry -xJf .device-carry-adapt.tar.xz
bin=.adapt-carry/bin
pairs=.adapt-carry/aloe
nvidia-smi --query-gpu=name,memory.total --format=csv >"$out/device.txt" 2>&1
for seed in ${SEEDS:-0}; do
    (
        /usr/bin/time -f "adapt seed $seed: %e s" timeout "${ADAPT_S:-540}" "$bin/adapt" --data "pairs:$pairs" \
            --preset paper --device cuda --precision tf32 --seed "$seed" --starts /tmp/starts \
            --out "/tmp/adapt-$seed" --quiet >"$out/adapt-$seed.log" 2>&1
        echo "adapt exit $?" >>"$out/adapt-$seed.log"
        cp "/tmp/adapt-$seed/scores.json" "$out/scores-$seed.json" 2>/dev/null
        ckpt=$(ls /tmp/adapt-$seed/train/checkpoints/step-*.safetensors 2>/dev/null | tail -n 1)
        [ -n "$ckpt" ] && timeout 60 "$bin/eval" --checkpoint "$ckpt" --device cuda --data "pairs:$pairs" \
            --split all --out "$out/eval-$seed.json" >"$out/eval-$seed.log" 2>&1
    ) &
done
wait
tail -n 12 "$out"/adapt-*.log "$out"/eval-*.log
