"""Blender Cycles peer benchmark.

Run:
  blender -b --factory-startup -noaudio -P cycles_bench.py -- SCENE_DIR \
      [--samples 16] [--threads 2] [--out out.png]

Prints, as the last stdout line, one JSON object:
  {"blender_version", "samples", "threads", "pre_script_s", "load_s",
   "render_s", "total_s"}
  pre_script_s: Blender process start -> this script starts (from /proc)
  load_s:       script start -> scene fully built (PLY parse, meshes, materials)
  render_s:     bpy.ops.render.render(write_still=True) alone
                (includes Cycles scene sync + BVH build + render + PNG write)
  total_s:      null here; run_bench.sh fills it with the process wall time.
"""
import time
T0 = time.perf_counter()

import argparse
import json
import math
import os
import sys

import bpy
from mathutils import Matrix, Vector

# Bounce / light-path settings (reported in the JSON too)
BOUNCES = dict(max_bounces=8, diffuse_bounces=2, glossy_bounces=4,
               transmission_bounces=8, volume_bounces=0,
               transparent_max_bounces=8)


def pre_script_seconds():
    """Seconds since this process started (Linux /proc, 10 ms resolution)."""
    try:
        with open("/proc/self/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        start_ticks = int(fields[19])          # field 22 overall
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return round(uptime - start_ticks / os.sysconf("SC_CLK_TCK"), 3)
    except Exception:
        return None


PRE_SCRIPT_S = pre_script_seconds()


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="cycles_bench.py")
    p.add_argument("scene_dir")
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default="out.png")
    p.add_argument("--world-mis", default="auto",
                   help="world importance sampling: auto (Blender default; builds "
                        "a 1024-res importance map, ~0.9 s here), none, or an "
                        "integer map resolution (manual)")
    return p.parse_args(argv)


# ------------------------------------------------------------------ PLY

def read_ply_ascii(path):
    """Minimal ASCII PLY reader: returns (verts, normals or None, faces)."""
    with open(path, "r") as f:
        if f.readline().strip() != "ply":
            raise ValueError("%s: not a PLY file" % path)
        elements = []          # [name, count, [props]]
        fmt = None
        while True:
            line = f.readline()
            if not line:
                raise ValueError("%s: unexpected EOF in header" % path)
            tok = line.split()
            if not tok:
                continue
            if tok[0] == "format":
                fmt = tok[1]
            elif tok[0] == "element":
                elements.append([tok[1], int(tok[2]), []])
            elif tok[0] == "property":
                elements[-1][2].append(tok[-1] if tok[1] != "list" else ("list", tok[-1]))
            elif tok[0] == "end_header":
                break
        if fmt != "ascii":
            raise ValueError("%s: only ASCII PLY supported (got %s)" % (path, fmt))
        verts, normals, faces = [], [], []
        for name, count, props in elements:
            if name == "vertex":
                ix, iy, iz = props.index("x"), props.index("y"), props.index("z")
                has_n = all(k in props for k in ("nx", "ny", "nz"))
                if has_n:
                    jx, jy, jz = props.index("nx"), props.index("ny"), props.index("nz")
                for _ in range(count):
                    v = f.readline().split()
                    verts.append((float(v[ix]), float(v[iy]), float(v[iz])))
                    if has_n:
                        normals.append((float(v[jx]), float(v[jy]), float(v[jz])))
            elif name == "face":
                for _ in range(count):
                    v = f.readline().split()
                    n = int(v[0])
                    idx = [int(x) for x in v[1:1 + n]]
                    # fan-triangulate (input is expected to be triangles already)
                    for k in range(1, n - 1):
                        faces.append((idx[0], idx[k], idx[k + 1]))
            else:
                for _ in range(count):
                    f.readline()
    return verts, (normals if normals else None), faces


def mesh_object(name, verts, normals, faces, material):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.validate(clean_customdata=False)
    me.update()
    for poly in me.polygons:
        poly.use_smooth = True
    if normals is not None and len(normals) == len(me.vertices):
        # Blender 3.x: custom split normals need auto smooth enabled
        me.use_auto_smooth = True
        me.auto_smooth_angle = math.pi
        me.normals_split_custom_set_from_vertices(normals)
    me.materials.append(material)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


# ------------------------------------------------------------------ materials

def principled(name, color, roughness):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    return mat


def glass(name, ior):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    g = nt.nodes.new("ShaderNodeBsdfGlass")
    g.distribution = "SHARP"
    g.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    g.inputs["Roughness"].default_value = 0.0
    g.inputs["IOR"].default_value = ior
    nt.links.new(g.outputs["BSDF"], out.inputs["Surface"])
    return mat


def emission_image(name, image_path):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    em = nt.nodes.new("ShaderNodeEmission")
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = bpy.data.images.load(image_path)
    em.inputs["Strength"].default_value = 1.0
    nt.links.new(tex.outputs["Color"], em.inputs["Color"])
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


# ------------------------------------------------------------------ scene

def look_at_matrix(eye, target, up):
    eye, target, up = Vector(eye), Vector(target), Vector(up)
    fwd = (target - eye).normalized()
    right = fwd.cross(up).normalized()
    true_up = right.cross(fwd)
    # Blender camera: looks along local -Z, local +Y is up
    rot = Matrix((right, true_up, -fwd)).transposed()
    m = rot.to_4x4()
    m.translation = eye
    return m


def add_background_plane(bp, scene_dir):
    c = Vector(bp["center"])
    n = Vector(bp["normal"]).normalized()
    zup = Vector((0, 0, 1))
    ref = zup if abs(n.dot(zup)) < 0.99 else Vector((0, 1, 0))
    v = (ref - n * ref.dot(n)).normalized()     # image "up" = world up projected
    u = v.cross(n).normalized()                 # image "right" seen from +normal side
    hw, hh = bp["width"] / 2.0, bp["height"] / 2.0
    verts = [tuple(c - u * hw - v * hh), tuple(c + u * hw - v * hh),
             tuple(c + u * hw + v * hh), tuple(c - u * hw + v * hh)]
    me = bpy.data.meshes.new("background_plane")
    me.from_pydata(verts, [], [(0, 1, 2, 3)])
    me.update()
    uv = me.uv_layers.new(name="UVMap")
    for loop, co in zip(me.loops, [(0, 0), (1, 0), (1, 1), (0, 1)]):
        uv.data[loop.index].uv = co
    me.materials.append(emission_image("bg_emission",
                                       os.path.join(scene_dir, bp["image"])))
    ob = bpy.data.objects.new("background_plane", me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build_scene(args):
    scene_dir = os.path.abspath(args.scene_dir)
    with open(os.path.join(scene_dir, "scene.json")) as f:
        sj = json.load(f)

    # clear the factory-startup scene (cube, light, camera)
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob, do_unlink=True)
    for coll in (bpy.data.meshes, bpy.data.materials, bpy.data.lights,
                 bpy.data.cameras):
        for block in list(coll):
            coll.remove(block)

    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = args.samples
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.seed = 0
    for k, val in BOUNCES.items():
        setattr(cy, k, val)
    cy.caustics_reflective = True
    cy.caustics_refractive = True
    cy.sample_clamp_direct = 0.0      # no clamping (default indirect clamp is 10)
    cy.sample_clamp_indirect = 0.0
    cy.blur_glossy = 0.0              # no "filter glossy" (default 1.0)
    scene.render.threads_mode = "FIXED"
    scene.render.threads = args.threads
    scene.render.resolution_x = sj["width"]
    scene.render.resolution_y = sj["height"]
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.render.use_persistent_data = False
    scene.view_settings.view_transform = "Standard"   # 3.4 default is Filmic
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.render.filepath = os.path.abspath(args.out)

    # camera
    cj = sj["camera"]
    cam = bpy.data.cameras.new("camera")
    cam.sensor_fit = "VERTICAL"
    cam.angle_y = math.radians(cj["vfov_deg"])
    cam.clip_start = 0.001
    cam.clip_end = 1000.0
    cam_ob = bpy.data.objects.new("camera", cam)
    scene.collection.objects.link(cam_ob)
    cam_ob.matrix_world = look_at_matrix(cj["eye"], cj["target"], cj.get("up", [0, 0, 1]))
    scene.camera = cam_ob

    # world: equirectangular environment
    world = bpy.data.worlds.get("World") or bpy.data.worlds.new("World")
    scene.world = world
    world.use_nodes = True
    nt = world.node_tree
    nt.nodes.clear()
    wout = nt.nodes.new("ShaderNodeOutputWorld")
    bg = nt.nodes.new("ShaderNodeBackground")
    env = nt.nodes.new("ShaderNodeTexEnvironment")
    env.projection = "EQUIRECTANGULAR"
    # An HDR panorama is exported as env.exr (linear radiance, exposure applied), an 8-bit one
    # as env.png; scene.json names it (older exports have no "environment": env.png).
    env_file = sj.get("environment", {}).get("image", "env.png")
    env.image = bpy.data.images.load(os.path.join(scene_dir, env_file))
    bg.inputs["Strength"].default_value = 1.0
    nt.links.new(env.outputs["Color"], bg.inputs["Color"])
    nt.links.new(bg.outputs["Background"], wout.inputs["Surface"])
    if args.world_mis == "none":
        world.cycles.sampling_method = "NONE"
    elif args.world_mis != "auto":
        world.cycles.sampling_method = "MANUAL"
        world.cycles.sample_map_resolution = int(args.world_mis)

    # meshes
    mats = {
        "cup": principled("cup", (0.8, 0.8, 0.75), 0.3),
        "bowl": principled("bowl", (0.7, 0.15, 0.1), 0.3),
        "table": principled("table", (0.35, 0.2, 0.1), 0.5),
        "liquid": glass("liquid", float(sj.get("ior", 1.33))),
    }
    ntris = 0
    for name, mat in mats.items():
        path = os.path.join(scene_dir, name + ".ply")
        if not os.path.exists(path):
            print("cycles_bench: missing %s, skipped" % path, file=sys.stderr)
            continue
        verts, normals, faces = read_ply_ascii(path)
        ntris += len(faces)
        mesh_object(name, verts, normals, faces, mat)

    # point lights
    for i, lj in enumerate(sj.get("lights", [])):
        ld = bpy.data.lights.new("light%d" % i, type="POINT")
        ld.energy = float(lj["power_w"])
        ld.shadow_soft_size = 0.0          # true point light
        lo = bpy.data.objects.new("light%d" % i, ld)
        lo.location = lj["position"]
        scene.collection.objects.link(lo)

    if sj.get("background_plane"):
        add_background_plane(sj["background_plane"], scene_dir)
    return ntris


def main():
    args = parse_args()
    ntris = build_scene(args)
    t_loaded = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    t_rendered = time.perf_counter()
    result = {
        "blender_version": bpy.app.version_string,
        "samples": args.samples,
        "threads": args.threads,
        "resolution": [bpy.context.scene.render.resolution_x,
                       bpy.context.scene.render.resolution_y],
        "triangles": ntris,
        "bounces": BOUNCES,
        "world_mis": args.world_mis,
        "pre_script_s": PRE_SCRIPT_S,
        "load_s": round(t_loaded - T0, 4),
        "render_s": round(t_rendered - t_loaded, 4),
        "total_s": None,
        "out": bpy.context.scene.render.filepath,
    }
    sys.stdout.flush()
    print(json.dumps(result), flush=True)


main()
