#!/usr/bin/env bash
# The census-term experiment of docs/custom-loss.md on one machine: the
# default run with the census term, then without it, each 1600 steps, and
# their figures side by side. WEIGHT (default 0.01) is the term's weight.
# About 15 minutes on an idle 16-core machine; needs only the toolchain.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${OUT:-runs/census-experiment}
rm -rf "$out"; mkdir -p "$(dirname "$out")"
cargo run --release --locked -p dispsegnet --example census_loss -- \
    --weight "${WEIGHT:-0.01}" --out "$out" --quiet | tee "$out.txt"
