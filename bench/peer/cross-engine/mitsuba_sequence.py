"""Mitsuba 3 renders of a sequence exported by `liquids render --export-scene DIR --frames A..B`
(one scene per frame in DIR/NNNNNN/): the foreign renderer of `liquids bench cross-engine`.

usage: python mitsuba_sequence.py SCENES_DIR OUT_DIR [--spp 16] [--seed 0] [--variant scalar_rgb]

Writes OUT_DIR/NNNNNN.png (8-bit sRGB, the exported camera's size) for every frame, each
written atomically, skipping frames already there (so an interrupted run resumes), and last
OUT_DIR/mitsuba.json (version, variant, spp, materials, seconds).

What is ours and what is Mitsuba's: the geometry (meshes, camera, panorama, background image,
point lights, index of refraction) is the exported scene's; everything else is Mitsuba's own:
its unidirectional path tracer (max depth 8) and its noise, its smooth dielectric for the
liquid, its rough plastic BSDFs for the containers and the table with one flat colour each (our
procedural textures are not exported), drawn per sequence from a fixed palette by --seed, and
its sRGB clamp where we use a soft-shouldered tone curve.
"""
import argparse
import json
import math
import os
import random
import sys
import time

import mitsuba as mi

CUP = [[0.85, 0.85, 0.82], [0.70, 0.12, 0.10], [0.15, 0.25, 0.60], [0.80, 0.75, 0.60],
       [0.20, 0.45, 0.25], [0.55, 0.55, 0.58]]
BOWL = [[0.90, 0.88, 0.80], [0.10, 0.12, 0.35], [0.25, 0.50, 0.30], [0.85, 0.45, 0.15],
        [0.45, 0.35, 0.30], [0.40, 0.20, 0.45]]
TABLE = [[0.55, 0.38, 0.22], [0.75, 0.72, 0.66], [0.30, 0.30, 0.32], [0.62, 0.50, 0.36]]


def env_to_world(yaw):
    """Mitsuba's envmap is y-up; the exported panorama is z-up (its centre column along +x,
    turned by yaw about z). The turn about x puts Mitsuba's up on z; the azimuth is left in
    Mitsuba's own convention turned by yaw, not matched column for column to ours, so a
    reflection may show another part of the same panorama."""
    T = mi.ScalarTransform4f
    return T().rotate([0, 0, 1], math.degrees(yaw)) @ T().rotate([1, 0, 0], 90.0)


def upright(path):
    """The background image as a bitmap whose first row lands at the top of the exported
    rectangle (Mitsuba's rectangle maps v = 0 to its -y edge, which the look-at below puts
    at the bottom)."""
    import numpy as np
    a = np.array(mi.Bitmap(path))
    return mi.Bitmap(np.ascontiguousarray(a[::-1]))


def scene_dict(d, s, colours, spp):
    T = mi.ScalarTransform4f
    cam = s["camera"]
    bp = s["background_plane"]
    c, n = bp["center"], bp["normal"]
    plane = T().look_at(origin=c, target=[c[i] + n[i] for i in range(3)], up=[0, 0, 1]) @ T().scale(
        [bp["width"] / 2, bp["height"] / 2, 1])
    env = s["environment"]
    out = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 8},
        "sensor": {
            "type": "perspective", "fov": cam["vfov_deg"], "fov_axis": "y",
            "to_world": T().look_at(origin=cam["eye"], target=cam["target"], up=cam["up"]),
            "film": {"type": "hdrfilm", "width": s["width"], "height": s["height"],
                     "rfilter": {"type": "gaussian"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "env": {"type": "envmap", "filename": os.path.join(d, env["image"]),
                "to_world": env_to_world(env.get("yaw_rad", 0.0))},
        "bg": {"type": "rectangle", "to_world": plane,
               "emitter": {"type": "area", "radiance": {
                   "type": "bitmap", "bitmap": upright(os.path.join(d, bp["image"]))}},
               "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}}},
    }
    if os.path.exists(os.path.join(d, "liquid.ply")):
        out["liquid"] = {"type": "ply", "filename": os.path.join(d, "liquid.ply"),
                         "bsdf": {"type": "dielectric", "int_ior": s["ior"], "ext_ior": 1.0}}
    for name in ("cup", "bowl", "table"):
        out[name] = {"type": "ply", "filename": os.path.join(d, f"{name}.ply"),
                     "bsdf": {"type": "roughplastic", "alpha": 0.15 if name == "table" else 0.05,
                              "diffuse_reflectance": {"type": "rgb", "value": colours[name]}}}
    for i, light in enumerate(s["lights"]):
        out[f"light{i}"] = {"type": "point", "position": light["position"],
                            "intensity": {"type": "rgb", "value": light["power_w"] / (4 * math.pi)}}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenes")
    ap.add_argument("out")
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variant", default="scalar_rgb")
    a = ap.parse_args()
    mi.set_variant(a.variant)
    rng = random.Random(a.seed)
    colours = {"cup": rng.choice(CUP), "bowl": rng.choice(BOWL), "table": rng.choice(TABLE)}
    frames = sorted(f for f in os.listdir(a.scenes) if f.isdigit())
    if not frames:
        sys.exit(f"{a.scenes}: no exported frames (NNNNNN/ folders)")
    os.makedirs(a.out, exist_ok=True)
    t0 = time.time()
    done = 0
    for k, f in enumerate(frames):
        target = os.path.join(a.out, f"{f}.png")
        if os.path.exists(target):
            continue
        d = os.path.join(a.scenes, f)
        with open(os.path.join(d, "scene.json")) as fh:
            s = json.load(fh)
        sc = mi.load_dict(scene_dict(d, s, colours, a.spp))
        # Mitsuba's seed is 32-bit.
        img = mi.render(sc, seed=(a.seed * 100003 + int(f)) % 2**32, spp=a.spp)
        bmp = mi.Bitmap(img).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
        tmp = os.path.join(a.out, f".{f}.tmp.png")
        bmp.write(tmp)
        os.replace(tmp, target)
        done += 1
        el = time.time() - t0
        print(f"mitsuba frame {k + 1}/{len(frames)} ({done / el:.2f} frames/s)", file=sys.stderr)
    info = {"engine": "Mitsuba 3", "version": mi.__version__, "variant": a.variant, "spp": a.spp,
            "integrator": "path, max depth 8", "seed": a.seed, "colours": colours,
            "frames": len(frames), "seconds": time.time() - t0}
    tmp = os.path.join(a.out, ".mitsuba.json.tmp")
    with open(tmp, "w") as fh:
        json.dump(info, fh, indent=2)
    os.replace(tmp, os.path.join(a.out, "mitsuba.json"))


if __name__ == "__main__":
    main()
