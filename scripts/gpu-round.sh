#!/usr/bin/env bash
# One device call of the GPU verification (scripts/gpu-verify.sh, its
# settings passed through: BENCH, TESTS_S, TRAIN_S, ...), its logs packed
# into $OUT/verify.tgz (a call brings back at most 8 files) beside the
# summary and the cuDNN search log of the precision test.
#   here:  scripts/cuda-build.sh; tar -C .device-carry -cJf .device-carry.tar.xz bin peers
#   there: bash scripts/gpu-round.sh       (carrying .device-carry.tar.xz)
set -uo pipefail
cd "$(dirname "$0")/.."
out=${OUT:?the device call sets OUT}
logs=/tmp/gpu-round
rm -rf "$logs" && mkdir -p "$logs"
OUT=$logs bash scripts/gpu-verify.sh >"$logs/verify.txt" 2>&1
status=$?
echo "gpu-verify exit $status" >>"$logs/verify.txt"
DISPSEGNET_REQUIRE_CUDA=1 DISPSEGNET_CUDNN_LOG=1 timeout 60 .device-carry/bin/cuda_precision \
    --nocapture >"$logs/precision-cudnn-log.txt" 2>&1
tar -C "$logs" -czf "$out/verify.tgz" .
cp "$logs/tests-summary.txt" "$out/"
tail -n 25 "$logs/verify.txt"
exit $status
