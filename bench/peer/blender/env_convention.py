"""Which way round does our panorama lookup turn? Compares Blender Cycles' view of an exported
env.exr (env_only.py) with the same camera computed by our convention (column
u = 0.5 - azimuth / 360 deg) and by its mirror image (u = 0.5 + azimuth / 360 deg), both shown
as Blender's Standard view transform shows them (sRGB of the clipped radiance).
usage: python env_convention.py ENV.exr BLENDER.png   (pip install OpenEXR numpy pillow)"""
import math, sys
import numpy as np
import OpenEXR
from PIL import Image

exr, ref = sys.argv[1], sys.argv[2]
with OpenEXR.File(exr) as f:
    L = f.channels()["RGB"].pixels.astype(np.float64)
H, W = L.shape[:2]
az0, th, w, h = math.radians(30), math.tan(math.radians(30)), 160, 120
fwd = np.array([math.cos(az0), math.sin(az0), 0.0])
right = np.cross(fwd, [0, 0, 1]); up = np.cross(right, fwd)
b = np.asarray(Image.open(ref).convert("RGB")).astype(np.float64) / 255
for sign, name in [(-1, "ours, u = 0.5 - az"), (1, "mirrored, u = 0.5 + az")]:
    img = np.zeros((h, w, 3))
    for j in range(h):
        for i in range(w):
            sx = (2 * (i + 0.5) / w - 1) * th * w / h
            sy = (1 - 2 * (j + 0.5) / h) * th
            d = fwd + sx * right + sy * up
            d /= np.linalg.norm(d)
            u = 0.5 + sign * math.atan2(d[1], d[0]) / (2 * math.pi)
            v = math.acos(d[2]) / math.pi
            img[j, i] = L[min(int(v * H), H - 1), int(u * W) % W]
    lin = np.clip(img, 0, 1)
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    print(f"{name}: mean |Blender - prediction| = {np.abs(b - srgb).mean():.4f}")
