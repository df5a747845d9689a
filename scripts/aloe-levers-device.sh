#!/usr/bin/env bash
# The Aloe levers of docs/real-pairs.md on a 16-core device machine, each
# with RAYON_NUM_THREADS=2 (about the 2 cores of the target) and at most
# JOBS at once (default: cores / 2, so that each run has its 2 cores and
# a run cut at the limit reaches a step count that does not depend on how
# many others run beside it). No Rust, Python or network there: it runs carried
# release binaries on the carried half-resolution pair and scores with our
# `eval`.
#
# Here (once; needs runs/aloe/half from scripts/aloe-benchmark.sh):
#   cargo build --release -p dispsegnet --bins
#   scripts/aloe-levers-device.sh prepare     # fills .device-carry/aloe
# On the device (carry [".device-carry/aloe"]):
#   scripts/aloe-levers-device.sh run         # logs and results.md in $OUT
#
# Every run trains unsupervised on the pair itself and is cut at
# TRAIN_LIMIT seconds (default 400); a run cut short is scored from its
# last checkpoint and the table says how many steps it made. LEVERS=name,name runs a subset.
set -uo pipefail

CARRY=.device-carry/aloe
MODE=${1:-run}

if [ "$MODE" = prepare ]; then
    set -e
    HALF=${HALF:-runs/aloe/half}
    [ -f "$HALF/aloe/disp0GT.pfm" ] || { echo "no $HALF/aloe: run scripts/aloe-benchmark.sh first" >&2; exit 1; }
    rm -rf "$CARRY" && mkdir -p "$CARRY/bin" "$CARRY/half"
    for b in train eval; do
        cp target/release/$b "$CARRY/bin/$b"
        strip "$CARRY/bin/$b" 2>/dev/null || true
    done
    cp -r "$HALF/aloe" "$CARRY/half/aloe"
    du -sh "$CARRY"
    echo "carry [\"$CARRY\"], then: scripts/aloe-levers-device.sh run"
    exit 0
fi

[ "$MODE" = run ] || { echo "usage: $0 prepare|run" >&2; exit 2; }
OUT=${OUT:-runs/aloe-levers}
mkdir -p "$OUT"
TRAIN_LIMIT=${TRAIN_LIMIT:-400}
BIN=$CARRY/bin
DATA=pairs:$CARRY/half
[ -x "$BIN/train" ] && [ -f "$CARRY/half/aloe/im0.png" ] || {
    echo "no carried binaries or pair in $CARRY (run '$0 prepare' here and carry it)" >&2; exit 1; }

# name|checkpoint interval|flags: the issue's protocol (tiny preset,
# 128x256 crops, 1600 steps halved at 800), at two more seeds (the spread a
# lever's one run is to be read against), then each lever by itself (the
# longer schedule at seed 1 too, and fitted to 15 minutes: 3600 steps at
# about 0.24 s, the rate halved twice; and two stages, 64 px then 128 px
# of range from the first stage's weights, since --maxdisp 128 from scratch
# starts beyond most of Aloe's disparities), all levers together, and the paper
# preset under the issue's protocol (slow on 2 threads: checkpointed
# often, scored wherever the limit cuts it). Last, L_s at a tenth of its
# weight, without it and at ten times its weight: on a folder of pairs
# without labels its semantic weight comes from an embedding that only L_s
# trains.
BASE="--crop 128x256 --steps 1600 --lr-halve-every 800"
ALL_LEVERS="baseline|100|$BASE
baseline1|100|$BASE --seed 1
baseline2|100|$BASE --seed 2
occlusion|100|$BASE --occlusion-mask
maxdisp128|100|$BASE --maxdisp 128
cropscales|100|$BASE --crop-scales 1,0.5
fullres|20|--crop 576x640 --steps 400 --lr-halve-every 200
longer|100|--crop 128x256 --steps 4000 --lr-halve-every 2000
longerfit|100|--crop 128x256 --steps 3600 --lr-halve-every 1200
longer1|100|--crop 128x256 --steps 4000 --lr-halve-every 2000 --seed 1
range2stage|100|--crop 128x256 --steps 2000 --lr-halve-every 1000 then --crop 128x256 --maxdisp 128 --steps 800 --lr 0.0005 --lr-halve-every 400
combined|100|--crop 128x256 --steps 4000 --lr-halve-every 2000 --occlusion-mask --maxdisp 128 --crop-scales 1,0.5
paper|10|--preset paper $BASE
smoothtenth|100|$BASE --w-ref-smoothness 0.0005
smoothoff|100|$BASE --w-ref-smoothness 0
smoothten|100|$BASE --w-ref-smoothness 0.05"
# A synthetic start, where a checkpoint of the default run is given (also
# with the schedule lengthened to fill the 15 minutes).
[ -n "${INIT_CKPT:-}" ] && ALL_LEVERS="$ALL_LEVERS
synthinit|100|$BASE --init $INIT_CKPT
synthlonger|100|--crop 128x256 --steps 3000 --lr-halve-every 1500 --init $INIT_CKPT"

# Logs and figures go to $OUT/NAME; the run folders (checkpoints, tens of
# MB for the paper preset) stay in $RUNS, and only their log.jsonl and
# summary come back.
RUNS=${RUNS:-/tmp/aloe-levers-runs}

# The last checkpoint a run folder holds, and its step.
last_ckpt() { ls "$1"/checkpoints/step-*.safetensors 2>/dev/null | tail -n 1; }
ckpt_step() { local s=${1##*/step-}; echo $((10#${s%.safetensors})); }

# train NAME-DIR RUN-FOLDER SECONDS FLAGS...: one training, cut at SECONDS.
train_for() {
    local dir=$1 run=$2 secs=$3
    shift 3
    RAYON_NUM_THREADS=2 timeout "$secs" "$BIN/train" --data "$DATA" "$@" \
        --validate-every 100000 --keep-checkpoints 1 --quiet --out "$run" >>"$dir/train.log" 2>&1
}

# A lever's flags may be two stages, "FLAGS1 then FLAGS2": the second
# starts from the first one's last checkpoint (--init), in the time left.
one() {
    local name=$1 every=$2 flags=$3 dir=$OUT/$1 run=$RUNS/$1
    rm -rf "$dir" "$run" && mkdir -p "$dir" "$RUNS"
    local t0=$SECONDS rc steps=0 ckpt
    if [[ $flags == *" then "* ]]; then
        # shellcheck disable=SC2086
        train_for "$dir" "$run/stage1" "$TRAIN_LIMIT" ${flags%% then *} --checkpoint-every "$every"
        rc=$?
        # Each stage's status: "STAGE1,STAGE2" (one alone if the second
        # did not start).
        ckpt=$(last_ckpt "$run/stage1")
        [ -n "$ckpt" ] && steps=$(ckpt_step "$ckpt")
        local left=$((TRAIN_LIMIT - (SECONDS - t0)))
        if [ -n "$ckpt" ] && [ "$left" -gt 10 ]; then
            # shellcheck disable=SC2086
            train_for "$dir" "$run" "$left" ${flags#* then } --init "$ckpt" --checkpoint-every "$every"
            rc="$rc,$?"
        fi
    else
        # shellcheck disable=SC2086
        train_for "$dir" "$run" "$TRAIN_LIMIT" $flags --checkpoint-every "$every"
        rc=$?
    fi
    local t1=$SECONDS
    cp "$run/log.jsonl" "$run/summary.json" "$dir/" 2>/dev/null
    ckpt=$(last_ckpt "$run")
    if [ -z "$ckpt" ]; then
        echo "$name|$flags|no checkpoint (train status $rc)|$((t1 - t0))" >"$dir/row"
        return
    fi
    RAYON_NUM_THREADS=2 timeout 100 "$BIN/eval" --checkpoint "$ckpt" --data "$DATA" --split all \
        --out "$dir/eval.json" >"$dir/eval.log" 2>&1
    steps=$((steps + $(ckpt_step "$ckpt")))
    echo "$name|$flags|$steps|$((t1 - t0))|$rc" >"$dir/row"
}

selected=$ALL_LEVERS
if [ -n "${LEVERS:-}" ]; then
    selected=$(echo "$ALL_LEVERS" | grep -E "^(${LEVERS//,/|})\|")
fi
JOBS=${JOBS:-$(($(nproc) / 2))}
[ "$JOBS" -ge 1 ] || JOBS=1
start=$SECONDS
while IFS='|' read -r name every flags; do
    while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n; done
    one "$name" "$every" "$flags" &
done <<<"$selected"
wait
echo "all runs done in $((SECONDS - start)) s" | tee "$OUT/time.txt"

# A figure of eval.json's raw block (first) or post-processed block (second).
fig() {
    local file=$1 key=$2 which=$3
    [ -f "$file" ] || { echo "—"; return; }
    local v
    v=$(grep "\"$key\":" "$file" | sed -n "${which}p" | sed 's/.*: *//; s/,$//')
    case "$v" in
        ""|null) echo "—" ;;
        *) if [ "$key" = epe ]; then printf '%.2f' "$v"; else awk -v x="$v" 'BEGIN{printf "%.1f %%", 100*x}'; fi ;;
    esac
}

{
    echo "Aloe, half resolution (641x555), unsupervised on the pair itself; each run RAYON_NUM_THREADS=2, at most $JOBS at once, cut at ${TRAIN_LIMIT} s; train status: the exit status of train (124: cut at the limit), for a two-stage run each stage's, \"STAGE1,STAGE2\"."
    echo
    echo "| run | flags | steps | train s | train status | bad-2.0 | D1 | avgerr | bad-2.0 post | D1 post | avgerr post |"
    echo "|---|---|---|---|---|---|---|---|---|---|---|"
    while IFS='|' read -r name _ flags; do
        dir=$OUT/$name
        IFS='|' read -r _ _ steps secs status <"$dir/row"
        j=$dir/eval.json
        echo "| $name | \`$flags\` | $steps | $secs | ${status:-—} | $(fig "$j" bad2 1) | $(fig "$j" d1_all 1) | $(fig "$j" epe 1) | $(fig "$j" bad2 2) | $(fig "$j" d1_all 2) | $(fig "$j" epe 2) |"
    done <<<"$selected"
} >"$OUT/results.md"
cat "$OUT/results.md"
