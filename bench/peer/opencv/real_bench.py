#!/usr/bin/env python3
"""OpenCV peer of `liquids real calibrate` / `liquids real import`.

The same pipeline, written the way a researcher would with OpenCV + numpy:

  calibrate: cv2.findChessboardCorners (ADAPTIVE_THRESH | NORMALIZE_IMAGE) on 8-bit images
             (the 16-bit thermal image is stretched to 8 bits by its 1st-99th percentile),
             cv2.cornerSubPix, cv2.findHomography(RANSAC, 3.0) thermal -> RGB.
  import:    per frame cv2.imread, cv2.warpPerspective (INTER_LINEAR, float32, 640x480),
             pooled Otsu threshold over every warped pixel of every frame (one bin per integer
             value, maximum between-class variance; same definition as liquids, including the
             middle of a tied run), mask, cv2.morphologyEx(MORPH_OPEN, 3x3 cross),
             connectedComponentsWithStats (8-connected) dropping blobs < 12 px, RGBA labels PNG
             (B = A = 255 on liquid) by cv2.imwrite, RGB PNG copied by shutil.copy.
  eval:      calibration accuracy against the exact corners, label IoU against the truth.

Pixel conventions. OpenCV puts pixel centres at integers; liquids (and the render's
thermal.json) put them at +0.5. The OpenCV homography H_cv is estimated in OpenCV's own
coordinates from OpenCV's own corners and is used as is by cv2.warpPerspective. To compare it
with the exact corners it is converted: H = T H_cv T^-1, T = translation by +0.5. A liquids
homography H (calibration.json; also this script's own file, which stores both) is used in
OpenCV as T^-1 H T.
"""
import argparse
import json
import os
import shutil
import sys
import time

import cv2
import numpy as np

BOARD = (8, 6)  # inner corners (columns, rows) of a 9x7-square board
RANSAC_PX = 3.0
MIN_BLOB_PX = 12
T = np.array([[1, 0, 0.5], [0, 1, 0.5], [0, 0, 1]], dtype=np.float64)
TI = np.linalg.inv(T)


DETECTED = {}  # image -> which detector attempt found the board


def to8(img):
    """8-bit version for the corner detector: 16-bit stretched by its 1st-99th percentile."""
    if img.dtype == np.uint8:
        return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    g = img.astype(np.float32)
    if g.ndim == 3:
        g = cv2.cvtColor(g, cv2.COLOR_BGR2GRAY)
    lo, hi = np.percentile(g, [1, 99])
    return np.clip((g - lo) * (255.0 / max(hi - lo, 1e-6)), 0, 255).astype(np.uint8)


def corners(path):
    """Inner corners in OpenCV coordinates (pixel centres at integers), OpenCV's order."""
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        sys.exit(f"cannot read {path}")
    g = to8(img)
    ad, norm = cv2.CALIB_CB_ADAPTIVE_THRESH, cv2.CALIB_CB_NORMALIZE_IMAGE
    # The classic detector finds the dark squares as quads and needs a light margin around the
    # board. A heated board on a cooler table is the opposite (its cool squares touch the dark
    # background), so fall back to the inverted image, then to fewer flags.
    tries = [("adaptive|normalize", g, ad | norm), ("inverted, adaptive|normalize", 255 - g, ad | norm),
             ("inverted, adaptive", 255 - g, ad), ("adaptive", g, ad)]
    for how, gg, flags in tries:
        ok, c = cv2.findChessboardCorners(gg, BOARD, flags=flags)
        if ok:
            break
    else:
        sys.exit(f"no {BOARD[0]}x{BOARD[1]} board found in {path}")
    DETECTED[path] = how
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)
    c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1), crit)
    return c.reshape(-1, 2).astype(np.float64), (img.shape[1], img.shape[0])


def apply_h(h, p):
    p = np.asarray(p, dtype=np.float64)
    q = np.c_[p, np.ones(len(p))] @ h.T
    return q[:, :2] / q[:, 2:3]


def calibrate(rgb, thermal):
    """Homography thermal -> RGB in OpenCV coordinates, plus both corner sets (OpenCV coords)."""
    cr, rgb_size = corners(rgb)
    ct, th_size = corners(thermal)
    # findChessboardCorners may start the two boards at opposite ends (a 180 degree turn of the
    # order); keep whichever pairing reprojects better.
    best = None
    for cand in (ct, ct[::-1].copy()):
        h, inl = cv2.findHomography(cand, cr, cv2.RANSAC, RANSAC_PX)
        if h is None:
            continue
        e = np.linalg.norm(apply_h(h, cand) - cr, axis=1)
        rms = float(np.sqrt(np.mean(e[inl.ravel() > 0] ** 2)))
        if best is None or rms < best[0]:
            best = (rms, h, cand, inl, e)
    if best is None:
        sys.exit("findHomography failed")
    rms, h, ct, inl, e = best
    return h, cr, ct, rgb_size, th_size, int(inl.sum()), rms, float(e.max())


def cmd_calibrate(a):
    t0 = time.perf_counter()
    h, cr, ct, rgb_size, th_size, inl, rms, mx = calibrate(a.rgb, a.thermal)
    dt = time.perf_counter() - t0
    out = {
        "format": "opencv-peer-calibration/1",
        "opencv": cv2.__version__,
        "thermal_to_rgb_opencv_coords": h.ravel().tolist(),
        # converted to the liquids convention (pixel centres at +0.5)
        "thermal_to_rgb": (T @ h @ TI).ravel().tolist(),
        "rgb_size": list(rgb_size),
        "thermal_size": list(th_size),
        "corners_rgb": (cr + 0.5).tolist(),
        "corners_thermal": (ct + 0.5).tolist(),
        "detector": DETECTED,
        "inliers": inl,
        "rms_px": rms,
        "max_px": mx,
        "seconds": dt,
    }
    with open(a.out, "w") as f:
        json.dump(out, f, indent=1)
    print(f"detector: {DETECTED}")
    print(f"calibrated: {inl}/{len(cr)} inliers, RMS {rms:.3f} px, max {mx:.3f} px, {dt*1000:.1f} ms")


def pngs(d):
    return sorted(os.path.join(d, f) for f in os.listdir(d) if f.lower().endswith(".png"))


def otsu_pooled(hist):
    """Otsu with liquids' definition: bin b holds values in [b, b+1), centre b + 0.5; the
    threshold is the upper edge of the split bin (hot: value >= threshold); ties (an empty gap
    between the classes) resolved to the middle of the tied run."""
    n = len(hist)
    c = hist.astype(np.float64)
    centre = np.arange(n) + 0.5
    w0 = np.cumsum(c)[:-1]
    s0 = np.cumsum(c * centre)[:-1]
    total, s = c.sum(), (c * centre).sum()
    w1 = total - w0
    with np.errstate(divide="ignore", invalid="ignore"):
        var = w0 * w1 * (s0 / w0 - (s - s0) / w1) ** 2
    var[(w0 == 0) | (w1 == 0)] = -np.inf
    top = var.max()
    if not np.isfinite(top):
        sys.exit("the thermal frames are all one value")
    tied = var >= top * (1 - 1e-12)
    first = int(np.argmax(tied))
    run = int(np.argmin(tied[first:])) if not tied[first:].all() else len(tied) - first
    b = (first + first + run - 1) // 2
    return float(b + 1)


def cmd_import(a):
    cv2.setNumThreads(a.threads)
    t0 = time.perf_counter()
    rgbs, ths = pngs(a.rgb), pngs(a.thermal)
    n = min(len(rgbs), len(ths))  # same fps, no offset: frame i with frame i
    with open(a.calibration) as f:
        c = json.load(f)
    # both liquids' and this script's calibration files carry thermal_to_rgb in the liquids
    # convention (pixel centres at +0.5); convert to OpenCV's (for this script's own file
    # this gives back the H_cv it estimated, up to rounding)
    h = TI @ np.array(c["thermal_to_rgb"], dtype=np.float64).reshape(3, 3) @ T
    W, H = c["rgb_size"]
    src = c.get("format", "?")
    os.makedirs(os.path.join(a.out, "labels"), exist_ok=True)
    os.makedirs(os.path.join(a.out, "rgb"), exist_ok=True)

    def warp(p):
        t = cv2.imread(p, cv2.IMREAD_UNCHANGED).astype(np.float32)
        # outside the thermal image: NaN, kept out of the histogram and never hot
        return cv2.warpPerspective(t, h, (W, H), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))

    # Pass 1: pooled histogram (one bin per integer value, 16-bit range).
    hist = np.zeros(65536, dtype=np.int64)
    keep = [] if a.keep_warped else None
    for p in ths[:n]:
        v = warp(p)
        f = v[~np.isnan(v)]
        hist += np.bincount(np.floor(f).astype(np.int64), minlength=65536)[:65536]
        if keep is not None:
            keep.append(v)
    thr = otsu_pooled(hist)
    t_p1 = time.perf_counter() - t0
    # Pass 2: masks, labels, RGB copies.
    kern = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    liquid = 0
    for k in range(n):
        v = keep[k] if keep is not None else warp(ths[k])
        m = (v >= thr).astype(np.uint8)  # NaN compares false
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, kern)
        nl, lab, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        good = st[:, cv2.CC_STAT_AREA] >= MIN_BLOB_PX
        good[0] = False
        mask = good[lab]
        out = np.zeros((H, W, 4), np.uint8)  # BGRA
        out[mask, 0] = 255  # B
        out[mask, 3] = 255  # A
        liquid += int(mask.sum())
        name = f"{k:06d}.png"
        cv2.imwrite(os.path.join(a.out, "labels", name), out)
        shutil.copy(rgbs[k], os.path.join(a.out, "rgb", name))
    dt = time.perf_counter() - t0
    print(f"opencv {cv2.__version__} threads={cv2.getNumThreads()} calibration={src}: "
          f"{n} frames in {dt:.3f} s = {n/dt:.1f} frames/s "
          f"(pass 1 {t_p1:.3f} s); threshold {thr:.0f}; "
          f"liquid {liquid} px")


def cmd_eval(a):
    with open(a.exact) as f:
        ex = json.load(f)
    er = np.array(ex["board_corners_rgb"], dtype=np.float64)
    et = np.array(ex["board_corners_thermal"], dtype=np.float64)
    res = {}

    def herr(hl):
        e = np.linalg.norm(apply_h(hl, et) - er, axis=1)
        return float(np.sqrt(np.mean(e ** 2))), float(e.max())

    def match(det, exact):
        """Detected corners (liquids coords) vs exact, each detected corner paired with its
        nearest exact corner (OpenCV's order need not be the render's); the pairing must be
        one-to-one."""
        d = np.linalg.norm(det[:, None, :] - exact[None, :, :], axis=2)
        nn = d.argmin(axis=1)
        assert len(set(nn.tolist())) == len(exact), "nearest-corner pairing is not one-to-one"
        e = d[np.arange(len(det)), nn]
        return float(np.sqrt(np.mean(e ** 2))), float(e.max())

    for name, path in (("opencv", a.opencv_calib), ("ours", a.ours_calib)):
        if path:
            with open(path) as f:
                c = json.load(f)
            res[f"H_{name}_rms_max_px"] = herr(np.array(c["thermal_to_rgb"]).reshape(3, 3))
            if "corners_rgb" in c:
                res[f"detector_{name}_rgb_rms_max_px"] = match(np.array(c["corners_rgb"]), er)
                res[f"detector_{name}_thermal_rms_max_px"] = match(np.array(c["corners_thermal"]), et)
    for name, d in (("opencv", a.opencv_labels), ("ours", a.ours_labels)):
        if not d:
            continue
        inter = union = 0
        for k in range(a.frames):
            p = cv2.imread(os.path.join(d, f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
            t = cv2.imread(os.path.join(a.truth, f"{a.truth_first + k:06d}.png"), cv2.IMREAD_UNCHANGED)
            mp = p[..., 0] == 255  # B (BGRA order in OpenCV)
            mt = t[..., 3] == 255  # A
            inter += int((mp & mt).sum())
            union += int((mp | mt).sum())
        res[f"iou_{name}"] = (inter / union if union else float("nan"), inter, union)
    print(json.dumps(res, indent=1))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("calibrate")
    c.add_argument("--rgb", required=True)
    c.add_argument("--thermal", required=True)
    c.add_argument("--out", required=True)
    i = sub.add_parser("import")
    i.add_argument("--rgb", required=True)
    i.add_argument("--thermal", required=True)
    i.add_argument("--calibration", required=True,
                   help="this script's calibrate output, or a liquids calibration.json")
    i.add_argument("--out", required=True)
    i.add_argument("--threads", type=int, default=2)
    i.add_argument("--keep-warped", action="store_true",
                   help="keep the warped frames in memory between the passes (110 MB for 90 frames) "
                        "instead of reading and warping twice")
    e = sub.add_parser("eval")
    e.add_argument("--exact", required=True, help="render/thermal.json")
    e.add_argument("--opencv-calib")
    e.add_argument("--ours-calib")
    e.add_argument("--opencv-labels")
    e.add_argument("--ours-labels")
    e.add_argument("--truth")
    e.add_argument("--truth-first", type=int, default=60)
    e.add_argument("--frames", type=int, default=90)
    a = ap.parse_args()
    {"calibrate": cmd_calibrate, "import": cmd_import, "eval": cmd_eval}[a.cmd](a)


if __name__ == "__main__":
    main()
