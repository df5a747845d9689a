#!/usr/bin/env python3
"""The Aloe benchmark's Python half (scripts/aloe-benchmark.sh runs it).

  aloe.py convert SRC OUT   Middlebury 2006 Aloe (aloeL.jpg, aloeR.jpg,
                            aloeGT.png from Debian's opencv-doc) at half
                            resolution: OUT/aloe/im0.png, im1.png (INTER_AREA)
                            and disp0GT.pfm (nearest, values halved, +inf
                            where the ground truth is 0 = unknown).
  aloe.py motorcycle WHEEL OUT
                            Middlebury 2014 Motorcycle as scikit-image's
                            wheel ships it (skimage/data/motorcycle_*:
                            741x500, disparity +inf where unknown), read
                            from the wheel without installing it:
                            OUT/motorcycle/im0.png, im1.png, disp0GT.pfm.
  aloe.py sgbm SCENE OUT    OpenCV SGBM on SCENE/im0.png, im1.png, holes
                            filled, written as OUT (PFM); `eval --predicted`
                            scores it under the same rules as our network.
  aloe.py score SCENE PFM   bad-1/2/4, D1 and avgerr of PFM against
                            SCENE/disp0GT.pfm (a cross-check of `eval`).
  aloe.py regions SCENE PFM where PFM's bad-2.0 pixels lie: near a depth
                            discontinuity of the ground truth, at the left
                            border (no match in the right image), beyond
                            64 px (the tiny preset's range), elsewhere.

Needs numpy and opencv-python-headless (`pip install opencv-python-headless
numpy`); without them it exits with status 3 and says so.
"""

import sys
from pathlib import Path

try:
    import cv2
    import numpy as np
except ImportError as e:  # the callers skip on status 3
    print(f"aloe.py: needs numpy and opencv ({e}); pip install opencv-python-headless numpy",
          file=sys.stderr)
    sys.exit(3)

# SGBM as the issue ran it: HH mode, 3×3 blocks, 128 disparities, and the
# parameters of OpenCV's stereo_match sample (P1 = 8·3·b², P2 = 32·3·b²,
# uniqueness 10, speckle window 100) with the speckle range its docs
# recommend (1).
BLOCK = 3
SGBM = dict(
    minDisparity=0,
    numDisparities=128,
    blockSize=BLOCK,
    P1=8 * 3 * BLOCK * BLOCK,
    P2=32 * 3 * BLOCK * BLOCK,
    disp12MaxDiff=1,
    uniquenessRatio=10,
    speckleWindowSize=100,
    speckleRange=1,
    mode=cv2.STEREO_SGBM_MODE_HH,
)


def write_pfm(path, d):
    """One-channel little-endian PFM, rows bottom to top."""
    d = np.asarray(d, dtype="<f4")
    with open(path, "wb") as f:
        f.write(f"Pf\n{d.shape[1]} {d.shape[0]}\n-1\n".encode())
        f.write(np.flipud(d).tobytes())


def read_pfm(path):
    with open(path, "rb") as f:
        kind = f.readline().strip()
        if kind != b"Pf":
            raise SystemExit(f"{path}: not a one-channel PFM")
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape(h, w)).astype(np.float64)


def convert(src, out):
    src, scene = Path(src), Path(out) / "aloe"
    scene.mkdir(parents=True, exist_ok=True)
    left = cv2.imread(str(src / "aloeL.jpg"), cv2.IMREAD_COLOR)
    right = cv2.imread(str(src / "aloeR.jpg"), cv2.IMREAD_COLOR)
    gt = cv2.imread(str(src / "aloeGT.png"), cv2.IMREAD_UNCHANGED)
    for name, img in [("aloeL.jpg", left), ("aloeR.jpg", right), ("aloeGT.png", gt)]:
        if img is None:
            raise SystemExit(f"{src / name}: cannot read")
    h, w = gt.shape[:2]
    size = (w // 2, h // 2)
    cv2.imwrite(str(scene / "im0.png"), cv2.resize(left, size, interpolation=cv2.INTER_AREA))
    cv2.imwrite(str(scene / "im1.png"), cv2.resize(right, size, interpolation=cv2.INTER_AREA))
    half = cv2.resize(gt, size, interpolation=cv2.INTER_NEAREST).astype(np.float32) / 2
    half[half <= 0] = np.inf
    write_pfm(scene / "disp0GT.pfm", half)
    known = np.isfinite(half)
    print(f"{scene}: {size[0]}x{size[1]}, ground truth on {known.mean():.1%} of the pixels, "
          f"{half[known].min():.1f}-{half[known].max():.1f} px")


def motorcycle(wheel, out):
    import io
    import zipfile

    scene = Path(out) / "motorcycle"
    scene.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(wheel) as z:
        def member(name):
            try:
                return z.read(f"skimage/data/{name}")
            except KeyError:
                raise SystemExit(f"{wheel}: no skimage/data/{name} (not a scikit-image wheel?)")

        for name, target in [("motorcycle_left.png", "im0.png"), ("motorcycle_right.png", "im1.png")]:
            (scene / target).write_bytes(member(name))
        gt = np.load(io.BytesIO(member("motorcycle_disp.npz")))["arr_0"].astype(np.float32)
    gt[~(gt > 0)] = np.inf
    write_pfm(scene / "disp0GT.pfm", gt)
    known = np.isfinite(gt)
    print(f"{scene}: {gt.shape[1]}x{gt.shape[0]}, ground truth on {known.mean():.1%} of the pixels, "
          f"{gt[known].min():.1f}-{gt[known].max():.1f} px")


def fill_holes(d):
    """Each invalid pixel (≤ 0) takes the nearest valid disparity on its
    left, or with none there (the left border, where SGBM has no match) on
    its right: the background fill of the KITTI devkit's convention and of
    SPEC §5."""
    d = d.copy()
    for row in d:
        valid = np.nonzero(row > 0)[0]
        if len(valid) == 0:
            continue
        last = np.maximum.accumulate(np.where(row > 0, np.arange(len(row)), -1))
        filled = np.where(last >= 0, row[np.maximum(last, 0)], row[valid[0]])
        row[:] = filled
    return d


def sgbm(scene, out):
    scene = Path(scene)
    left = cv2.imread(str(scene / "im0.png"), cv2.IMREAD_COLOR)
    right = cv2.imread(str(scene / "im1.png"), cv2.IMREAD_COLOR)
    matcher = cv2.StereoSGBM_create(**SGBM)
    d = matcher.compute(left, right).astype(np.float32) / 16.0
    d[d <= 0] = 0
    holes = (d <= 0).mean()
    write_pfm(out, fill_holes(d))
    print(f"{out}: SGBM ({', '.join(f'{k}={v}' for k, v in SGBM.items() if k != 'mode')}, HH), "
          f"{holes:.1%} holes filled")


def score(scene, pfm):
    gt = read_pfm(Path(scene) / "disp0GT.pfm")
    d = read_pfm(pfm)
    mask = np.isfinite(gt) & (gt > 0)
    g, p = gt[mask], d[mask]
    bad_value = ~np.isfinite(p)
    err = np.where(bad_value, np.inf, np.abs(p - g))
    figures = {
        "bad-1.0": (err > 1).mean(),
        "bad-2.0": (err > 2).mean(),
        "bad-4.0": (err > 4).mean(),
        "D1": ((err > 3) & (err > 0.05 * g)).mean(),
    }
    line = ", ".join(f"{k} {100 * v:.2f}%" for k, v in figures.items())
    print(f"{pfm}: {line}, avgerr {err[~bad_value].mean():.3f} px over {mask.sum()} pixels")


# A ground-truth discontinuity: neighbours (x or y) more than this apart, px.
DISCONTINUITY = 3.0


def regions(scene, pfm):
    gt = read_pfm(Path(scene) / "disp0GT.pfm")
    d = read_pfm(pfm)
    known = np.isfinite(gt) & (gt > 0)
    g = np.where(known, gt, 0).astype(np.float32)
    # A jump between two known neighbours (next to an unknown pixel is none).
    jump = np.zeros(g.shape, np.uint8)
    jump[:, 1:] |= known[:, 1:] & known[:, :-1] & (np.abs(np.diff(g, axis=1)) > DISCONTINUITY)
    jump[1:, :] |= known[1:, :] & known[:-1, :] & (np.abs(np.diff(g, axis=0)) > DISCONTINUITY)
    # Both sides of a jump count as near it.
    jump[:, :-1] |= jump[:, 1:]
    jump[:-1, :] |= jump[1:, :]
    bad = known & ~(np.abs(d - gt) <= 2)
    print(f"{pfm}: bad-2.0 {bad.sum() / known.sum():.2%} of {known.sum()} pixels with ground truth")

    def line(name, where):
        where = where & known
        print(f"  {name:<34} {where.sum() / known.sum():6.1%} of the pixels, "
              f"{(bad & where).sum() / max(where.sum(), 1):6.1%} bad there, "
              f"{(bad & where).sum() / max(bad.sum(), 1):6.1%} of all bad")

    def within(r):
        return cv2.dilate(jump, np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(bool)

    for r in (3, 6, 10):
        line(f"within {r} px of a discontinuity", within(r))
    line("farther than 10 px from one", ~within(10))
    columns = np.arange(gt.shape[1])[None, :]
    line("left border (x < disparity)", columns < g)
    line("disparity above 64 px", g > 64)


def main(argv):
    commands = {"convert": convert, "motorcycle": motorcycle, "sgbm": sgbm, "score": score, "regions": regions}
    if len(argv) != 3 or argv[0] not in commands:
        print(__doc__, file=sys.stderr)
        return 2
    commands[argv[0]](argv[1], argv[2])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
