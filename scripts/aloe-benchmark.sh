#!/usr/bin/env bash
# The real-pair benchmark of docs/real-pairs.md: Middlebury 2006 "Aloe" at
# half resolution, OpenCV SGBM against DispSegNet trained unsupervised on
# the pair itself, both scored by our `eval` (bad-1/2/4, D1, avgerr).
#
#   scripts/aloe-benchmark.sh [WORK]          fetch, convert, SGBM, ours
#   STEPS=200 scripts/aloe-benchmark.sh       a shorter run of ours
#   OURS=0 scripts/aloe-benchmark.sh          SGBM only
#   TRAIN_FLAGS="--occlusion-mask" scripts/aloe-benchmark.sh   a lever
#
# WORK (default runs/aloe) receives the Debian package, the converted pair
# (WORK/half/aloe: im0.png, im1.png, disp0GT.pfm), SGBM's map, our run and
# every eval JSON. The images are not in the repository: they come from
# Debian's opencv-doc package (Middlebury 2006 data set, Scharstein & Pal,
# CVPR 2007; its terms: cite the paper, research use).
#
# Needs: apt-get and dpkg (the download), python3 with numpy and
# opencv-python-headless (conversion and SGBM: `pip install
# opencv-python-headless numpy`), and release binaries (`cargo build
# --release -p dispsegnet --bins`; BIN overrides target/release).
set -euo pipefail

WORK=${1:-runs/aloe}
BIN=${BIN:-target/release}
STEPS=${STEPS:-1600}
OURS=${OURS:-1}
TRAIN_FLAGS=${TRAIN_FLAGS:-}
HERE=$(cd "$(dirname "$0")" && pwd)
DOC=usr/share/doc/opencv-doc/examples/data

mkdir -p "$WORK"
WORK=$(cd "$WORK" && pwd)

# 1. The pair, from Debian's opencv-doc (about 96 MB, once).
if [ ! -f "$WORK/src/aloeGT.png" ]; then
    mkdir -p "$WORK/deb" "$WORK/src"
    if ! ls "$WORK"/deb/opencv-doc_*.deb >/dev/null 2>&1; then
        (cd "$WORK/deb" && { apt-get download opencv-doc 2>/dev/null \
            || { apt-get update -qq && apt-get download opencv-doc; }; })
    fi
    dpkg -x "$WORK"/deb/opencv-doc_*.deb "$WORK/deb/x"
    for f in aloeL.jpg aloeR.jpg aloeGT.png; do
        cp "$WORK/deb/x/$DOC/$f" "$WORK/src/$f"
    done
    rm -rf "$WORK/deb/x"
fi

# 2. Half resolution, and SGBM's map. A status of 3: no numpy/opencv.
python3 "$HERE/aloe.py" convert "$WORK/src" "$WORK/half"
mkdir -p "$WORK/sgbm"
python3 "$HERE/aloe.py" sgbm "$WORK/half/aloe" "$WORK/sgbm/aloe.pfm"

# 3. Both scored by our eval, under the same rules.
echo "== OpenCV SGBM"
"$BIN/eval" --predicted "$WORK/sgbm" --data "pairs:$WORK/half" --split all \
    --out "$WORK/sgbm.json"

[ "$OURS" = 1 ] || exit 0

# 4. Ours: the tiny preset trained on the pair itself (no ground truth is
# read in training), 128x256 crops; the issue's protocol. A run folder
# named after the flags, so that a lever does not overwrite the default.
name=ours-$(echo "steps$STEPS $TRAIN_FLAGS" | sed 's/--//g; s/[^A-Za-z0-9.,]\+/-/g; s/-$//')
rm -rf "$WORK/$name"
echo "== ours ($STEPS steps, flags: ${TRAIN_FLAGS:-none})"
t0=$SECONDS
# shellcheck disable=SC2086
"$BIN/train" --data "pairs:$WORK/half" --crop 128x256 --steps "$STEPS" \
    --lr-halve-every $((STEPS / 2)) --checkpoint-every "$STEPS" --validate-every "$STEPS" \
    --quiet --out "$WORK/$name" $TRAIN_FLAGS
echo "train: $((SECONDS - t0)) s wall"
ckpt=$(ls "$WORK/$name"/checkpoints/step-*.safetensors | tail -n 1)
"$BIN/eval" --checkpoint "$ckpt" --data "pairs:$WORK/half" --split all \
    --out "$WORK/$name.json"
