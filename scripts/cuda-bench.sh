#!/usr/bin/env bash
# On the GPU machine, after scripts/cuda-build.sh: time the paper preset
# with bench-model and, given the folder of the PyTorch peer (a copy of
# ../shared/peers), the peer's bench_ref.py in the same run, with
# cudnn.benchmark on (the time to compare) and off (the memory to compare).
#
#     scripts/cuda-bench.sh [PEER_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
.device-carry/bin/bench-model --device cuda
if [ $# -ge 1 ]; then
    cd "$1"
    python3 bench_ref.py --preset paper --device cuda | tail -2
    python3 bench_ref.py --preset paper --device cuda --no-cudnn-bench | tail -2
fi
