#!/usr/bin/env bash
# Run the CUDA test binaries that scripts/cuda-build.sh left in
# .device-carry/bin (all, or those whose name starts with $1).
set -uo pipefail
cd "$(dirname "$0")/.."
# On the GPU machine a test that finds no GPU is a failure, not a skip.
export DISPSEGNET_REQUIRE_CUDA=1
failed=0
for t in .device-carry/bin/${1:-cuda_}*; do
    echo "=== $(basename "$t")"
    "$t" --test-threads=1 --nocapture || failed=$((failed + 1))
done
echo "=== $failed test binaries failed"
exit $((failed > 0))
