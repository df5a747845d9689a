#!/usr/bin/env bash
# The loss ablation (docs/ablation.md) on the device machine: 16 cores, one
# GPU, no Rust toolchain. Resumable across calls of at most 10 minutes.
#
# Here (with the toolchain), once: scripts/cuda-build.sh (which leaves
# .device-carry/bin/ablation among others), or only
#
#     cargo build --release --features cuda -p dispsegnet --bin ablation
#     mkdir -p .device-carry/bin && cp target/release/ablation .device-carry/bin/
#     strip .device-carry/bin/ablation
#
# Each call, on the device machine, from the repository root, with
# `.device-carry` carried (it is git-ignored):
#
#     scripts/ablation-device.sh
#
# then copy what came back from $OUT into .device-carry/ablation-state/ here
# (ablation-runs.tgz, or its parts ablation-runs.tgz.part-*), and call again
# until the log says "all N runs finished". What comes back in $OUT:
#   ablation.md, ablation.json, ablation.png  the table of the runs finished so far
#   ablation.log                              every process's output, and the timings
#   ablation-runs.tgz[.part-*]                the runs' state for the next call: the
#                                             finished runs' records and summaries, the
#                                             half-done runs' newest checkpoint and log
#
# Settings (environment), with their defaults:
#   ROWS=2,4,6  SEEDS=5  FIRST_SEED=0  STEPS=1600  VAL_COUNT=400
#   MODE=cuda   (or cpu: the runs on the CPU cores, no GPU)
#   PROCS=4     ablation processes at once; each takes every PROCS-th run
#               (row × seed) of the plan, so no two share a run folder
#   THREADS     CPU threads of each process (default: 16 / PROCS)
#   BUDGET=540  seconds after which the runs are stopped (a killed run
#               resumes from its newest checkpoint, every 50 steps, next call)
#   EXTRA       more flags for every ablation call, e.g.
#               EXTRA="--w-ref-smoothness 0.0005" (give it its own OUT_NAME)
#   OUT_NAME=ablation  the runs' folder under runs/ (another table, another name)
# Seed s sets both the scene set and the initialisation (the default of
# `ablation`); the table says so.
set -uo pipefail
cd "$(dirname "$0")/.."
: "${OUT:?set OUT to the folder that comes back}"
ROWS=${ROWS:-2,4,6}
SEEDS=${SEEDS:-5}
FIRST_SEED=${FIRST_SEED:-0}
STEPS=${STEPS:-1600}
VAL_COUNT=${VAL_COUNT:-400}
MODE=${MODE:-cuda}
PROCS=${PROCS:-4}
THREADS=${THREADS:-$(( $(nproc) / PROCS > 0 ? $(nproc) / PROCS : 1 ))}
BUDGET=${BUDGET:-540}
EXTRA=${EXTRA:-}
OUT_NAME=${OUT_NAME:-ablation}
BIN=${ABLATION_BIN:-.device-carry/bin/ablation}
STATE=.device-carry/ablation-state
RUNS=runs/$OUT_NAME
LOG=$OUT/ablation.log
start=$(date +%s)
[ -x "$BIN" ] || { echo "no ablation binary at $BIN (see the top of $0)" >&2; exit 1; }
mkdir -p "$RUNS"
if ls "$STATE"/ablation-runs.tgz* >/dev/null 2>&1; then
    cat "$STATE"/ablation-runs.tgz* | tar -xzf - -C runs
    echo "state restored: $(ls "$RUNS" | grep -c '^row') run folders" | tee -a "$LOG"
fi
common=(--steps "$STEPS" --val-count "$VAL_COUNT" --out "$RUNS" --synth-dir runs/data
        --device "$MODE")
# shellcheck disable=SC2206
common+=($EXTRA)
plan=(--rows "$ROWS" --seeds "$SEEDS" --first-seed "$FIRST_SEED")
# Every scene set once, before processes that share one start; and the
# table of what is finished already.
"$BIN" "${plan[@]}" "${common[@]}" --threads "$(nproc)" --no-train >"$OUT/report.tmp" 2>&1 ||
    { echo "the plan was refused:" >&2; grep "^error" "$OUT/report.tmp" | tee -a "$LOG" >&2; exit 1; }
grep "not finished" "$OUT/report.tmp" | wc -l | xargs echo "runs to train:" | tee -a "$LOG"
echo "data ready after $(( $(date +%s) - start )) s" | tee -a "$LOG"
units=()
for ((s = FIRST_SEED; s < FIRST_SEED + SEEDS; s++)); do
    for r in ${ROWS//,/ }; do units+=("$r:$s"); done
done
left=$(( BUDGET - ($(date +%s) - start) ))
for ((p = 0; p < PROCS; p++)); do
    (
        for ((k = p; k < ${#units[@]}; k += PROCS)); do
            r=${units[k]%%:*}
            s=${units[k]##*:}
            t0=$(date +%s)
            "$BIN" --rows "$r" --first-seed "$s" --seeds 1 "${common[@]}" --threads "$THREADS" >"$OUT/proc$p.tmp" 2>&1
            rc=$?
            grep -E "^(row |error|warning)" "$OUT/proc$p.tmp" | sed "s/^/[proc $p] /"
            echo "[proc $p] row $r seed $s: exit $rc after $(( $(date +%s) - t0 )) s"
            [ $rc -eq 0 ] || break
        done
    ) >>"$LOG.proc$p" 2>&1 &
done
# Stop every process at the budget; a killed run resumes next call.
waited=0
while [ "$(jobs -rp | wc -l)" -gt 0 ] && [ $waited -lt "$left" ]; do
    sleep 5
    waited=$(( waited + 5 ))
done
running=$(jobs -rp)
[ -n "$running" ] && echo "budget of $BUDGET s reached: stopping the runs in flight" | tee -a "$LOG"
for pid in $running; do pkill -TERM -P "$pid"; kill -TERM "$pid" 2>/dev/null; done
wait
for ((p = 0; p < PROCS; p++)); do cat "$LOG.proc$p" >>"$LOG" 2>/dev/null; rm -f "$LOG.proc$p" "$OUT/proc$p.tmp"; done
# The table of every run finished so far.
"$BIN" "${plan[@]}" "${common[@]}" --threads "$(nproc)" --no-train >"$OUT/report.tmp" 2>&1
grep -E "not finished|^error" "$OUT/report.tmp" | tee -a "$LOG"
missing=$(grep -c "not finished" "$OUT/report.tmp")
rm -f "$OUT/report.tmp"
echo "$(( ${#units[@]} - missing )) of ${#units[@]} runs finished after $(( $(date +%s) - start )) s" | tee -a "$LOG"
[ "$missing" -eq 0 ] && echo "all ${#units[@]} runs finished" | tee -a "$LOG"
for f in ablation.md ablation.json ablation.png; do cp "$RUNS/$f" "$OUT/" 2>/dev/null; done
# The state: small files of every run; checkpoints only of half-done runs.
(
    cd runs
    for d in "$OUT_NAME"/row*; do
        [ -d "$d" ] || continue
        ls "$d"/*.json 2>/dev/null
        if [ ! -f "$d/ablation-run.json" ]; then
            ls "$d"/checkpoints/step-*.safetensors 2>/dev/null | tail -1
            ls "$d"/log.jsonl 2>/dev/null
        fi
    done
) >"$OUT/files.tmp"
tar -czf "$OUT/ablation-runs.tgz" -C runs -T "$OUT/files.tmp"
rm -f "$OUT/files.tmp"
# What comes back: at most 16 MiB a file.
if [ "$(stat -c %s "$OUT/ablation-runs.tgz")" -gt $((15 * 1024 * 1024)) ]; then
    split -b 15M -d "$OUT/ablation-runs.tgz" "$OUT/ablation-runs.tgz.part-"
    rm "$OUT/ablation-runs.tgz"
fi
ls -la "$OUT" | tee -a "$LOG"
