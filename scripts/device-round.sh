#!/usr/bin/env bash
# One device call, up to three jobs side by side:
#   - the loss ablation (scripts/ablation-device.sh), unless ABL=0, on the CPU cores
#     (ABL_MODE=cpu, the default: PROCS runs of THREADS threads each) or on
#     the GPU (ABL_MODE=cuda);
#   - the Aloe levers on the CPU cores (scripts/aloe-levers-device.sh), only
#     when ALOE=1;
#   - every CUDA test binary with DISPSEGNET_REQUIRE_CUDA=1, unless TESTS=0.
# Benchmarks are left out: timings beside other jobs mean nothing
# (scripts/gpu-verify.sh times on an otherwise idle machine).
#
# Carry [".device-carry.tar.xz", ".device-carry/abl", ".device-carry/ablation-state",
# ".device-carry/aloe"] as far as they exist: the CUDA test binaries
# (scripts/cuda-build.sh, packed as gpu-verify.sh says), the ablation binary
# (.device-carry/abl/ablation, a stripped release build), the ablation's
# state from the last call, and the Aloe carry (aloe-levers-device.sh
# prepare). What comes back: the ablation's files (ablation-device.sh),
# tests.tgz and, with ALOE=1, aloe.tgz (at most 8 files).
set -uo pipefail
cd "$(dirname "$0")/.."
: "${OUT:?set OUT to the folder that comes back}"
final=$OUT
[ -f .device-carry.tar.xz ] && mkdir -p .device-carry && tar -C .device-carry -xJf .device-carry.tar.xz
mkdir -p /tmp/tests /tmp/aloe
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv; nproc; date; } >/tmp/tests/device.txt 2>&1

aloe=
if [ "${ALOE:-0}" = 1 ]; then
    ( OUT=/tmp/aloe TRAIN_LIMIT=${TRAIN_LIMIT:-380} bash scripts/aloe-levers-device.sh run \
        >/tmp/aloe/job.log 2>&1 ) &
    aloe=$!
fi
tests=
if [ "${TESTS:-1}" = 1 ]; then
    (
        export DISPSEGNET_REQUIRE_CUDA=1
        deadline=$((SECONDS + ${TESTS_S:-480}))
        for t in .device-carry/bin/cuda_*; do
            left=$((deadline - SECONDS))
            [ "$left" -le 5 ] && { echo "=== $(basename "$t"): NOT RUN (time box)"; continue; }
            echo "=== $(basename "$t")"
            RAYON_NUM_THREADS=${TEST_THREADS:-1} timeout "$left" "$t" --test-threads=1 2>&1
            echo "=== $(basename "$t") exit $?"
        done >/tmp/tests/tests.log
        grep -E "^=== .* exit|^test result|NOT RUN|FAILED|panicked" /tmp/tests/tests.log >/tmp/tests/summary.txt
    ) &
    tests=$!
fi
if [ "${ABL:-1}" = 1 ]; then
    OUT=$final MODE=${ABL_MODE:-cpu} ABLATION_BIN=.device-carry/abl/ablation \
        BUDGET=${BUDGET:-500} PROCS=${PROCS:-4} VAL_COUNT=${VAL_COUNT:-400} \
        bash scripts/ablation-device.sh >/tmp/ablation-job.log 2>&1
fi
# shellcheck disable=SC2086
wait $tests $aloe
cp /tmp/ablation-job.log /tmp/tests/ 2>/dev/null
tar -C /tmp -czf "$final/tests.tgz" tests
[ -n "$aloe" ] && tar -C /tmp -czf "$final/aloe.tgz" aloe
cat /tmp/tests/summary.txt 2>/dev/null
tail -n 25 "$final/ablation.log" 2>/dev/null
cat /tmp/aloe/results.md 2>/dev/null
