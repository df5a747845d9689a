#!/usr/bin/env bash
# The GPU verification job, in one device call (each part time-boxed so the
# call ends inside its 10-minute limit; every log under $OUT):
#   1. every CUDA test binary with DISPSEGNET_REQUIRE_CUDA=1 (a skip fails);
#   2. bench-model --device cuda for both presets, fp32 and tf32, each
#      beside the PyTorch peer's bench_ref.py (cudnn.benchmark on and off);
#   3. the default `train --device cuda` run, its D1 and steps/s;
#   4. with ALOE=1, beside the tests: the paper preset trained on the Aloe
#      pair on the GPU under the issue's protocol (docs/real-pairs.md),
#      scored by `eval` on the CPU cores (carry .device-carry/aloe too).
# BENCH=0 leaves the benchmarks out (their timings beside the Aloe run
# would mean nothing).
#
# Here (no GPU needed):
#     scripts/cuda-build.sh
#     mkdir -p .device-carry/peers && cp ../shared/peers/*.py .device-carry/peers/
#     tar -C .device-carry -cJf .device-carry.tar.xz bin peers
# then a device call carrying `.device-carry.tar.xz`, running
#     bash scripts/gpu-verify.sh
# Budgets (seconds) may be set: TESTS_S, BENCH_S, TRAIN_S.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-/tmp/gpu-verify}
mkdir -p "$OUT"
if [ -f .device-carry.tar.xz ]; then
    mkdir -p .device-carry && tar -C .device-carry -xJf .device-carry.tar.xz
fi
bin=.device-carry/bin
peers=.device-carry/peers
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv; date; } >"$OUT/device.txt" 2>&1

# 4. (started first, it runs beside the tests) The paper preset on Aloe.
aloe=
if [ "${ALOE:-0}" = 1 ]; then
    (
        a=.device-carry/aloe
        timeout "${ALOE_S:-420}" "$bin/train" --device cuda --preset paper --data "pairs:$a/half" \
            --crop 128x256 --steps 1600 --lr-halve-every 800 --checkpoint-every 100 \
            --keep-checkpoints 1 --validate-every 100000 --quiet --out /tmp/aloe-paper \
            >"$OUT/aloe-paper-train.log" 2>&1
        echo "train exit $?" >>"$OUT/aloe-paper-train.log"
        cp /tmp/aloe-paper/log.jsonl "$OUT/aloe-paper-log.jsonl" 2>/dev/null
        ckpt=$(ls /tmp/aloe-paper/checkpoints/step-*.safetensors 2>/dev/null | tail -n 1)
        [ -n "$ckpt" ] && timeout 120 "$a/bin/eval" --checkpoint "$ckpt" --data "pairs:$a/half" \
            --split all --out "$OUT/aloe-paper-eval.json" >"$OUT/aloe-paper-eval.log" 2>&1
        echo "scored $ckpt" >>"$OUT/aloe-paper-eval.log"
    ) &
    aloe=$!
fi

# 1. CUDA tests.
export DISPSEGNET_REQUIRE_CUDA=1
deadline=$((SECONDS + ${TESTS_S:-200}))
: >"$OUT/tests.log"
failed=0 not_run=0 binaries=0
for t in "$bin"/cuda_*; do
    name=$(basename "$t")
    binaries=$((binaries + 1))
    left=$((deadline - SECONDS))
    if [ "$left" -le 5 ]; then
        echo "=== $name: NOT RUN (time box)" >>"$OUT/tests.log"
        not_run=$((not_run + 1))
        continue
    fi
    echo "=== $name" >>"$OUT/tests.log"
    # The status is read on the next line, before anything else runs (a
    # command substitution in the echo would replace it with its own).
    # --nocapture: the tests' figures (errors against float64, ...) too.
    timeout "$left" "$t" --test-threads=1 --nocapture >>"$OUT/tests.log" 2>&1
    status=$?
    [ "$status" -ne 0 ] && failed=$((failed + 1))
    echo "=== $name exit $status" >>"$OUT/tests.log"
done
{
    grep -E "^=== .* exit|^test result|NOT RUN|^---- |panicked" "$OUT/tests.log"
    echo "=== CUDA test binaries: $binaries, $failed failed, $not_run not run"
} >"$OUT/tests-summary.txt"

# 2. Benchmarks, ours and PyTorch's interleaved.
deadline=$((SECONDS + ${BENCH_S:-240}))
: >"$OUT/bench.jsonl"
run_box() { # label, command...
    local label=$1 left=$((deadline - SECONDS))
    shift
    [ "$left" -le 5 ] && { echo "{\"label\":\"$label\",\"skipped\":\"time box\"}" >>"$OUT/bench.jsonl"; return; }
    timeout "$left" "$@" 2>>"$OUT/bench.err" | sed "s/^{/{\"label\":\"$label\",/" >>"$OUT/bench.jsonl"
}
[ "${BENCH:-1}" = 1 ] && for preset in paper tiny; do
    for prec in fp32 tf32; do
        tf=""
        [ "$prec" = tf32 ] && tf="--tf32"
        run_box "ours $preset $prec" "$bin/bench-model" --device cuda --preset "$preset" --precision "$prec"
        run_box "torch $preset $prec bench" python3 "$peers/bench_ref.py" --device cuda --preset "$preset" $tf
        run_box "torch $preset $prec nobench" python3 "$peers/bench_ref.py" --device cuda --preset "$preset" $tf --no-cudnn-bench
    done
done

# 3. The default training run on the GPU.
timeout "${TRAIN_S:-150}" "$bin/train" --device cuda --out /tmp/train-cuda >"$OUT/train.log" 2>&1
echo "train exit $?" >>"$OUT/train.log"
cp /tmp/train-cuda/summary.json "$OUT/train-summary.json" 2>/dev/null
cp /tmp/train-cuda/validation.json "$OUT/train-validation.json" 2>/dev/null
# 3b. Its last checkpoint scored by `eval` on the GPU and on the CPU, and
# one validation pair through `infer --device cuda`.
ckpt=$(ls /tmp/train-cuda/checkpoints/step-*.safetensors 2>/dev/null | tail -n 1)
if [ -n "$ckpt" ] && [ -x "$bin/eval" ]; then
    for d in cuda cpu; do
        /usr/bin/time -f "eval --device $d: %e s" timeout 120 "$bin/eval" --checkpoint "$ckpt" --data synthetic \
            --device "$d" --out "$OUT/eval-$d.json" >"$OUT/eval-$d.log" 2>&1
    done
    pair=$(ls -d runs/data/*/ 2>/dev/null | head -n 1)
    left=$(ls "$pair"/training/image_2/*.png 2>/dev/null | tail -n 1)
    [ -n "$left" ] && /usr/bin/time -f "infer --device cuda: %e s" timeout 60 "$bin/infer" \
        --checkpoint "$ckpt" --device cuda --left "$left" --right "${left/image_2/image_3}" \
        --out /tmp/infer-cuda >"$OUT/infer-cuda.log" 2>&1
fi
# shellcheck disable=SC2086
wait $aloe
tail -c 3000 "$OUT/train.log"
tail -n 30 "$OUT/aloe-paper-eval.log" 2>/dev/null
tail -n 4 "$OUT"/eval-*.log "$OUT/infer-cuda.log" 2>/dev/null
cat "$OUT/tests-summary.txt"
[ "$failed" -eq 0 ] && [ "$not_run" -eq 0 ]
