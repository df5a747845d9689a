#!/usr/bin/env bash
# `adapt` (docs/real-pairs.md) with the paper preset on one GPU, on Aloe and
# Motorcycle (scripts/aloe-benchmark.sh, scripts/motorcycle-benchmark.sh),
# seeds 0, 1, 2, then `eval --device cuda` of each adapted checkpoint.
#
# The whole job outlasts one device call (10 minutes), so it runs in the
# background of the machine (setsid) and two calls sent back to back, while
# the machine is still warm, see it through:
#   here:   cargo build --release --features cuda -p dispsegnet --bin adapt --bin eval
#           scripts/gpu-adapt.sh pack        # -> .device-carry-adapt.tar.xz
#   there:  scripts/gpu-adapt.sh launch      # carrying .device-carry-adapt.tar.xz
#           scripts/gpu-adapt.sh collect     # the next call, at once
# Each call returns in $OUT what has finished: summary.txt (every run's
# wall time and figures), results.tar.xz (logs, scores.json and eval JSON
# of every run) and maps.tar.xz (seed 0's maps, PNGs).
#
# Order: seed 0 on Aloe alone first, so its wall time is that of one
# command on an idle GPU (synthetic start made, adaptation, maps); then
# seed 0 on Motorcycle (its start reused) beside seeds 1 and 2 (each its
# own start, Aloe then Motorcycle), three processes sharing the GPU.
#
#   there:  LEVER="--occlusion-mask" scripts/gpu-adapt.sh lever
# one call (under 10 minutes): seed 0's start, then both pairs adapted
# side by side with the flags of LEVER added, reported as above.
set -uo pipefail
cd "$(dirname "$0")/.."
work=/tmp/gpu-adapt
carry=.device-carry-adapt.tar.xz
wait_s=${WAIT_S:-560}

pack() {
    local stage=.adapt-carry
    rm -rf "$stage" && mkdir -p "$stage/bin" "$stage/pairs/aloe" "$stage/pairs/motorcycle"
    for b in adapt eval; do
        cp "target/release/$b" "$stage/bin/" && strip "$stage/bin/$b"
    done
    cp -r runs/aloe/half/aloe "$stage/pairs/aloe/"
    cp -r runs/motorcycle/pair/motorcycle "$stage/pairs/motorcycle/"
    tar -C "$stage" -cJf "$carry" bin pairs
    ls -l "$carry"
}

# One command on one pair, then eval of its checkpoint; every line to
# $work/log/PAIR-SEED.log.
one_run() {
    local pair=$1 seed=$2 log="$work/log/$1-$2.log" t0=$SECONDS
    local out="$work/runs/$pair-$seed"
    # shellcheck disable=SC2086
    "$work/bin/adapt" --data "pairs:$work/pairs/$pair" --preset paper --device cuda \
        --precision tf32 --seed "$seed" --starts "$work/starts-$seed" --out "$out" \
        --quiet ${LEVER:-} >"$log" 2>&1
    echo "adapt exit $? after $((SECONDS - t0)) s wall" >>"$log"
    local ckpt
    ckpt=$(ls "$out"/train/checkpoints/step-*.safetensors 2>/dev/null | tail -n 1)
    if [ -n "$ckpt" ]; then
        "$work/bin/eval" --checkpoint "$ckpt" --device cuda --data "pairs:$work/pairs/$pair" \
            --split all --out "$work/log/eval-$pair-$seed.json" >>"$log" 2>&1
        echo "eval exit $?" >>"$log"
    fi
    cp "$out/scores.json" "$work/log/scores-$pair-$seed.json" 2>/dev/null
    echo "$pair seed $seed: done at $SECONDS s of the job" >>"$work/log/progress.log"
}

job() {
    SECONDS=0
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >"$work/log/device.txt" 2>&1
    one_run aloe 0
    one_run motorcycle 0 &
    (one_run aloe 1; one_run motorcycle 1) &
    (one_run aloe 2; one_run motorcycle 2) &
    wait
    echo "job done at $SECONDS s" >>"$work/log/progress.log"
    touch "$work/done"
}

# What has finished, into $OUT (at most 8 files come back).
report() {
    local out=${OUT:?the device call sets OUT}
    {
        cat "$work/log/device.txt" "$work/log/progress.log" 2>/dev/null
        for log in "$work"/log/*-[0-9].log; do
            echo "=== $(basename "$log")"
            tail -n 20 "$log"
        done
    } >"$out/summary.txt"
    tar -C "$work" -cJf "$out/results.tar.xz" log
    (cd "$work/runs" 2>/dev/null && find . -path './*-0/*' -name '*.png' -not -path '*/train/*' |
        tar -cJf "$out/maps.tar.xz" -T -)
}

wait_done() {
    local t0=$SECONDS
    while [ ! -e "$work/done" ] && [ $((SECONDS - t0)) -lt "$wait_s" ]; do sleep 5; done
}

# Seed 0 on Aloe makes the start; Motorcycle starts once the adaptation
# on Aloe has (so that the start is there to reuse), both then at once.
lever() {
    SECONDS=0
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >"$work/log/device.txt" 2>&1
    echo "lever: ${LEVER:-none}" >>"$work/log/progress.log"
    one_run aloe 0 &
    until grep -q "^adaptation: .* into" "$work/log/aloe-0.log" 2>/dev/null || [ $SECONDS -gt 400 ]; do
        sleep 2
    done
    one_run motorcycle 0 &
    wait
}

case ${1:-} in
pack) pack ;;
launch)
    rm -rf "$work" && mkdir -p "$work/log" "$work/runs"
    tar -C "$work" -xJf "$carry"
    setsid bash "$0" job </dev/null >"$work/log/job.log" 2>&1 &
    wait_done
    report
    ;;
job) job ;;
lever)
    rm -rf "$work" && mkdir -p "$work/log" "$work/runs"
    tar -C "$work" -xJf "$carry"
    lever
    report
    ;;
collect)
    wait_done
    report
    ;;
*)
    echo "usage: $0 pack|launch|collect|lever" >&2
    exit 2
    ;;
esac
