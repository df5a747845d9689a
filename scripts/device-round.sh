#!/usr/bin/env bash
# One device call, three jobs side by side (for a session with device time
# for a single call):
#   - the loss ablation on the GPU (scripts/ablation-device.sh, MODE=cuda);
#   - the Aloe levers on the CPU cores (scripts/aloe-levers-device.sh);
#   - every CUDA test binary with DISPSEGNET_REQUIRE_CUDA=1.
# Benchmarks are left out: timings beside two other jobs mean nothing
# (scripts/gpu-verify.sh times on an otherwise idle machine).
#
# Carry [".device-carry.tar.xz", ".device-carry/aloe", ".device-carry/abl"]:
# the CUDA test binaries (scripts/cuda-build.sh, packed as gpu-verify.sh
# says), the Aloe carry (aloe-levers-device.sh prepare) and
# .device-carry/abl/ablation (a stripped release build). What comes back:
# the ablation's five files, tests.tgz and aloe.tgz (at most 8 files).
set -uo pipefail
cd "$(dirname "$0")/.."
: "${OUT:?set OUT to the folder that comes back}"
final=$OUT
[ -f .device-carry.tar.xz ] && mkdir -p .device-carry && tar -C .device-carry -xJf .device-carry.tar.xz
mkdir -p /tmp/tests /tmp/aloe
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >/tmp/tests/device.txt 2>&1

( OUT=/tmp/aloe TRAIN_LIMIT=${TRAIN_LIMIT:-380} bash scripts/aloe-levers-device.sh run \
    >/tmp/aloe/job.log 2>&1 ) &
aloe=$!
(
    export DISPSEGNET_REQUIRE_CUDA=1
    deadline=$((SECONDS + ${TESTS_S:-480}))
    for t in .device-carry/bin/cuda_*; do
        left=$((deadline - SECONDS))
        [ "$left" -le 5 ] && { echo "=== $(basename "$t"): NOT RUN (time box)"; continue; }
        echo "=== $(basename "$t")"
        timeout "$left" "$t" --test-threads=1 2>&1
        echo "=== $(basename "$t") exit $?"
    done >/tmp/tests/tests.log
    grep -E "^=== .* exit|^test result|NOT RUN|FAILED|panicked" /tmp/tests/tests.log >/tmp/tests/summary.txt
) &
tests=$!
OUT=$final MODE=cuda ABLATION_BIN=.device-carry/abl/ablation \
    BUDGET=${BUDGET:-500} PROCS=${PROCS:-4} VAL_COUNT=${VAL_COUNT:-200} \
    bash scripts/ablation-device.sh >/tmp/ablation-job.log 2>&1
wait "$tests" "$aloe"
cp /tmp/ablation-job.log /tmp/tests/
tar -C /tmp -czf "$final/tests.tgz" tests
tar -C /tmp -czf "$final/aloe.tgz" aloe
cat /tmp/tests/summary.txt
tail -n 25 "$final/ablation.log" 2>/dev/null
cat /tmp/aloe/results.md 2>/dev/null
