#!/usr/bin/env bash
# Build, on a machine without a GPU, every CUDA test binary (the test files
# named cuda_*.rs in any crate) and the CUDA programs, stripped, into
# .device-carry/bin. Then, on the GPU machine, from the repository root:
#
#     scripts/cuda-run.sh            # every CUDA test
#     scripts/cuda-run.sh cuda_conv  # only the binaries whose name matches
#
# The GPU machine needs the NVIDIA driver (libcuda), NVRTC and, for the
# cuDNN convolutions, libcudnn; nothing is compiled there.
set -euo pipefail
cd "$(dirname "$0")/.."
out=.device-carry/bin
rm -rf "$out"
mkdir -p "$out"
filter=${1:-cuda_}
# Test targets only (their profile says "test":true), not examples.
cargo test --workspace --features cuda --no-run --message-format=json 2>/dev/null |
    grep '"test":true' | grep -o '"executable":"[^"]*"' | sed 's/"executable":"//; s/"$//' |
    while read -r exe; do
        name=$(basename "$exe")
        case "$name" in
        ${filter}*) cp "$exe" "$out/${name%-*}" ;;
        esac
    done
# The programs in the release profile, or with BIN_PROFILE=test in the
# tests' (optimised too, and its dependencies are built already: a quick
# build for a verification run, not for the benchmarks).
profile=${BIN_PROFILE:-release}
dir=$([ "$profile" = test ] && echo debug || echo "$profile")
cargo build --profile "$profile" --features cuda -p dispsegnet --bins 2>/dev/null
# What travels must stay small (a device call carries at most 64 MiB).
for b in train bench-model ablation infer eval adapt; do
    [ -f "target/$dir/$b" ] && cp "target/$dir/$b" "$out/"
done
strip "$out"/* 2>/dev/null || true
ls -la "$out"
du -sh "$out"
