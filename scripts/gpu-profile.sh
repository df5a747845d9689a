#!/usr/bin/env bash
# One device call: the CUDA model test, then the paper preset's per-op
# profile in each precision (what is left between us and PyTorch).
#   here:  a .device-carry-small.tar.xz holding small/{cuda_model,bench-model}
#   there: bash scripts/gpu-profile.sh
set -uo pipefail
cd "$(dirname "$0")/.."
out=${OUT:?the device call sets OUT}
mkdir -p .device-carry && tar -C .device-carry -xJf .device-carry-small.tar.xz
bin=.device-carry/small
DISPSEGNET_REQUIRE_CUDA=1 timeout 120 "$bin/cuda_model" --nocapture >"$out/cuda_model.log" 2>&1
echo "cuda_model exit $?" | tee -a "$out/cuda_model.log"
for prec in fp32 tf32; do
    timeout 120 "$bin/bench-model" --device cuda --preset paper --precision "$prec" --reps 5 --profile \
        >"$out/profile-paper-$prec.jsonl" 2>"$out/profile-paper-$prec.txt"
    echo "profile $prec exit $?"
done
grep -E "gradient of|Σ|panicked|test result" "$out/cuda_model.log"
