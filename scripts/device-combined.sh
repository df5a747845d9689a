#!/usr/bin/env bash
# One device call that does two jobs at once: the GPU verification
# (scripts/gpu-verify.sh, on the GPU) and the Aloe levers
# (scripts/aloe-levers-device.sh, on the CPU cores). A call brings back at
# most 8 files, so each job's folder comes back as one archive, and the
# tables are printed.
#
# Carry [".device-carry.tar.xz", ".device-carry/aloe"] (see the two scripts
# for how each is made), then: bash scripts/device-combined.sh
set -uo pipefail
cd "$(dirname "$0")/.."
: "${OUT:?set OUT to the folder that comes back}"
final=$OUT
mkdir -p /tmp/verify /tmp/aloe
( OUT=/tmp/aloe TRAIN_LIMIT=${TRAIN_LIMIT:-380} bash scripts/aloe-levers-device.sh run \
    >/tmp/aloe/job.log 2>&1 ) &
aloe=$!
OUT=/tmp/verify bash scripts/gpu-verify.sh >/tmp/verify/job.log 2>&1
wait "$aloe"
tar -C /tmp -czf "$final/verify.tgz" verify
tar -C /tmp -czf "$final/aloe.tgz" aloe
cat /tmp/verify/tests-summary.txt
cat /tmp/verify/bench.jsonl
tail -c 1500 /tmp/verify/train.log
cat /tmp/aloe/results.md
