# Blender Cycles renders only an equirectangular panorama (env.exr from `liquids render
# --export-scene`) from a camera at the origin looking at azimuth 30 deg, z up, vertical fov 60
# deg, 160x120: the reference for bench/peer/blender/env_convention.py.
# usage: blender -b --factory-startup -noaudio -P env_only.py -- ENV.exr OUT.png
import bpy, math, sys
argv = sys.argv[sys.argv.index("--") + 1:]
exr, out = argv[0], argv[1]
sc = bpy.context.scene
for ob in list(bpy.data.objects): bpy.data.objects.remove(ob)
sc.render.engine = "CYCLES"; sc.cycles.samples = 4; sc.cycles.use_denoising = False
sc.render.resolution_x, sc.render.resolution_y = 160, 120
sc.view_settings.view_transform = "Standard"
w = bpy.data.worlds.new("W"); sc.world = w; w.use_nodes = True; nt = w.node_tree; nt.nodes.clear()
o = nt.nodes.new("ShaderNodeOutputWorld"); b = nt.nodes.new("ShaderNodeBackground"); e = nt.nodes.new("ShaderNodeTexEnvironment")
e.image = bpy.data.images.load(exr); nt.links.new(e.outputs["Color"], b.inputs["Color"]); nt.links.new(b.outputs["Background"], o.inputs["Surface"])
cam = bpy.data.cameras.new("c"); cam.sensor_fit = "VERTICAL"; cam.angle_y = math.radians(60)
co = bpy.data.objects.new("c", cam); sc.collection.objects.link(co); sc.camera = co
# Blender cameras look along local -Z with +Y up: rotate so it looks along world +x (azimuth 30 deg), z up.
co.rotation_euler = (math.radians(90), 0, math.radians(-90 + 30))
sc.render.filepath = out; sc.render.image_settings.file_format = "PNG"
bpy.ops.render.render(write_still=True)
