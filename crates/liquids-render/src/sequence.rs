//! Rendering a simulation into a sequence directory, and the render variables.
//!
//! The directory is assembled as `.NAME.partial/` beside it and renamed when complete, so a
//! finished sequence is never half-written; rerunning an interrupted render starts that
//! sequence again, and rerunning a finished one with the same configuration does nothing.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use image::{ImageBuffer, Luma, Rgb, Rgba};
use liquids_scene::{FramePoses, Scene};
use liquids_sim::files::{Existing, Staged};
use liquids_sim::sim_dir::{PosesFile, SimMeta};
use liquids_sim::{FramesReader, SimConfig};
use serde::{Deserialize, Serialize};

pub use crate::background::PLANE_BEHIND;
use crate::background::{Environment, PanoramaOptions, Source, Video};
use crate::bvh::Bvh;
use crate::camera::{sample_pattern, Camera, View};
use crate::sequence_dir::SequenceDir;
use crate::surface::{self, SurfaceConfig};
use crate::texture::{self, Role, TABLE_TEXTURE};
use crate::thermal::{self as thermal_cam, CalibrationBoard, ThermalConfig};
use crate::trace::{self, default_lights, BackgroundPlane, Instance, LiquidOptics, Object, World};
use crate::{io_err, Error, Result, CODE_VERSION};

pub use crate::camera::MAX_SIDE;

/// Every render variable and setting of one sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderConfig {
    /// Camera viewpoint, `AZIMUTH-ELEVATION-DISTANCE`.
    pub view: View,
    /// Background video on the plane behind the objects.
    pub background: Source,
    /// Environment panorama.
    pub env: Source,
    /// Exposure of HDR panoramas, the environment's and a photographic background's (stops;
    /// [`crate::background::DEFAULT_EXPOSURE_EV`] when absent). 8-bit panoramas hold display
    /// values and are used as they are.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_exposure_ev: Option<f32>,
    /// Accept a panorama that is not 2:1 (stretched over the sphere).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub env_any_aspect: bool,
    /// Source-container texture, 0..6.
    pub cup_texture: usize,
    /// Target-container texture, 0..6.
    pub bowl_texture: usize,
    /// Liquid index of refraction (the paper's 1.1, 1.2, 1.33).
    pub ior: f32,
    /// Liquid reflectivity (`normal` 0.2: physical Fresnel; `none` 0.0).
    pub reflectivity: f32,
    /// Render the liquid (false: a negative sequence; labels then have no liquid).
    pub liquid: bool,
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Frames `[first, end)` of the simulation; all when absent.
    pub frames: Option<[usize; 2]>,
    /// Samples per pixel of the colour image (fixed stratified pattern).
    pub spp: u32,
    /// Largest number of liquid interfaces a path meets.
    pub max_depth: u32,
    /// Segments around the axis of the container meshes.
    pub mesh_segments: usize,
    /// Liquid surface reconstruction.
    pub surface: SurfaceConfig,
    /// A thermal camera beside the colour one (the synthetic rig for real-video labelling):
    /// adds `thermal/NNNNNN.png`, `thermal.json` and `calibration/` (see [`crate::thermal`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thermal: Option<ThermalConfig>,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            view: "s-level-mid".parse().unwrap_or(View {
                azimuth: crate::camera::Azimuth::S,
                elevation: crate::camera::Elevation::Level,
                distance: crate::camera::Distance::Mid,
            }),
            background: Source::Builtin(0),
            env: Source::Builtin(0),
            env_exposure_ev: None,
            env_any_aspect: false,
            cup_texture: 0,
            bowl_texture: 0,
            ior: 1.33,
            reflectivity: trace::REFLECTIVITY_NORMAL,
            liquid: true,
            width: 400,
            height: 300,
            frames: None,
            spp: 4,
            max_depth: 8,
            mesh_segments: 96,
            surface: SurfaceConfig::default(),
            thermal: None,
        }
    }
}

/// `normal` is 0.2, `none` 0.0, or a number in [0, 1].
pub fn parse_reflectivity(s: &str) -> Result<f32> {
    match s {
        "normal" => Ok(trace::REFLECTIVITY_NORMAL),
        "none" => Ok(0.0),
        _ => s
            .parse::<f32>()
            .ok()
            .filter(|v| (0.0..=1.0).contains(v))
            .ok_or_else(|| Error::UnknownName {
                what: "reflectivity",
                given: s.to_string(),
                valid: "normal (0.2), none (0.0), or a number in [0, 1]".into(),
            }),
    }
}

/// Parses `WIDTHxHEIGHT`.
pub fn parse_size(s: &str) -> Result<(u32, u32)> {
    let bad = |why: &str| Error::BadValue {
        name: "size",
        value: s.to_string(),
        why: why.to_string(),
    };
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| bad("expected WIDTHxHEIGHT, e.g. 400x300"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| bad("expected WIDTHxHEIGHT, e.g. 400x300"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| bad("expected WIDTHxHEIGHT, e.g. 400x300"))?;
    Ok((w, h))
}

/// Parses `A..B` (frames A to B-1), `A..` (to the end) or `K` (one frame).
pub fn parse_frames(s: &str) -> Result<(usize, Option<usize>)> {
    let bad = || Error::BadValue {
        name: "frames",
        value: s.to_string(),
        why: "expected A..B (frames A to B-1), A.. or a single frame K".into(),
    };
    match s.split_once("..") {
        Some((a, b)) => {
            let a = a.parse().map_err(|_| bad())?;
            let b = if b.is_empty() {
                None
            } else {
                Some(b.parse().map_err(|_| bad())?)
            };
            Ok((a, b))
        }
        None => {
            let k: usize = s.parse().map_err(|_| bad())?;
            Ok((k, Some(k + 1)))
        }
    }
}

impl RenderConfig {
    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: String, why: String| {
            Err(Error::BadValue { name, value, why })
        };
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if v == 0 || v > MAX_SIDE {
                return bad(
                    name,
                    v.to_string(),
                    format!("must be 1..={MAX_SIDE} pixels"),
                );
            }
        }
        if !(1..=1024).contains(&self.spp) {
            return bad("spp", self.spp.to_string(), "must be 1..=1024".into());
        }
        if !(self.ior.is_finite() && (1.0..=3.0).contains(&self.ior)) {
            return bad("ior", self.ior.to_string(), "must be in [1, 3]".into());
        }
        if !(self.reflectivity.is_finite() && (0.0..=1.0).contains(&self.reflectivity)) {
            return bad(
                "reflectivity",
                self.reflectivity.to_string(),
                "must be in [0, 1]".into(),
            );
        }
        if !(1..=64).contains(&self.max_depth) {
            return bad(
                "max_depth",
                self.max_depth.to_string(),
                "must be 1..=64".into(),
            );
        }
        if !(8..=4096).contains(&self.mesh_segments) {
            return bad(
                "mesh_segments",
                self.mesh_segments.to_string(),
                "must be 8..=4096".into(),
            );
        }
        texture::find(Role::Cup, &self.cup_texture.to_string())?;
        texture::find(Role::Bowl, &self.bowl_texture.to_string())?;
        if let Some([a, b]) = self.frames {
            if b <= a {
                return bad("frames", format!("{a}..{b}"), "the range is empty".into());
            }
        }
        if let Some(t) = &self.thermal {
            t.validate()?;
        }
        for (name, src) in [("background", &self.background), ("env", &self.env)] {
            if let Some(b) = src.builtin().filter(|b| !b.is_valid()) {
                return bad(
                    name,
                    b.to_string(),
                    format!(
                        "the procedural built-ins are 0..{}",
                        crate::background::BUILTIN - 1
                    ),
                );
            }
        }
        if let Some(ev) = self.env_exposure_ev {
            // Whether any panorama is HDR, only loading tells (`load_environment`).
            crate::background::environment::check_exposure(ev)?;
        }
        self.surface.validate()
    }

    /// How panoramas are read and mapped.
    pub fn panorama_options(&self) -> PanoramaOptions {
        PanoramaOptions {
            exposure_ev: self.env_exposure_ev,
            any_aspect: self.env_any_aspect,
        }
    }
}

/// `meta.json` of a sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderMeta {
    /// Document format.
    pub format: String,
    /// Code that produced it.
    pub code_version: String,
    /// Simulation id.
    pub sim_id: String,
    /// The simulation's configuration (scene, solver, seed).
    pub sim_config: SimConfig,
    /// The render configuration.
    pub config: RenderConfig,
    /// Names of the textures used.
    pub textures: TextureNames,
    /// Frame rate (frames/s).
    pub fps: f64,
    /// Frames rendered, `[first, end)`; file names are the simulation's frame numbers.
    pub frames: [usize; 2],
    /// The camera.
    pub camera: Camera,
    /// What the label and depth images hold.
    pub legend: Legend,
}

/// Texture names of a sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TextureNames {
    /// Source container.
    pub cup: String,
    /// Target container.
    pub bowl: String,
}

/// The label convention, written into every `meta.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Legend {
    /// Label image channels.
    pub labels: String,
    /// Depth image.
    pub depth: String,
}

impl Default for Legend {
    fn default() -> Self {
        Legend {
            labels:
                "RGBA PNG: R=255 where the cup covers the pixel centre, G the bowl, B the liquid \
                     (each rendered alone, hidden or not); A = the visible object: 0 background or \
                     table, 85 cup, 170 bowl, 255 liquid"
                    .into(),
            depth: "16-bit grey PNG: depth of the visible cup, bowl, liquid or table along the \
                    camera axis in millimetres; 0 where only the background is seen"
                .into(),
        }
    }
}

/// Seconds spent per stage, summed over the frames (not reproducible; `timing.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Frames rendered.
    pub frames: usize,
    /// Reading particles and the background frame.
    pub input_s: f64,
    /// Liquid surface reconstruction.
    pub mesh_s: f64,
    /// BVH builds.
    pub bvh_s: f64,
    /// Colour image.
    pub trace_s: f64,
    /// Label and depth images.
    pub labels_s: f64,
    /// PNG encoding and writing.
    pub png_s: f64,
    /// Liquid triangles, mean per frame.
    pub liquid_triangles: f64,
    /// Rayon threads.
    pub threads: usize,
    /// Wall time of the whole render.
    pub total_s: f64,
}

/// What a render did.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderReport {
    /// The sequence was already complete with this configuration: nothing was done.
    pub skipped: bool,
    /// Stage timings.
    pub timing: Timing,
    /// Why no preview.mp4 was made, if none was.
    pub preview_missing: Option<String>,
}

/// Progress of a render: frames done of total.
pub type ProgressFn<'a> = &'a mut dyn FnMut(usize, usize);

/// The static part of a scene's rendering: container meshes, panorama, video.
pub struct SceneAssets {
    /// The scene.
    pub scene: Scene,
    cup: Arc<Bvh>,
    bowl: Arc<Bvh>,
    table: Arc<Bvh>,
    cup_texture: texture::Texture,
    bowl_texture: texture::Texture,
    env: Arc<Environment>,
    optics: LiquidOptics,
    max_depth: u32,
}

fn bvh_of(m: &liquids_scene::TriMesh) -> Arc<Bvh> {
    Arc::new(Bvh::build(&m.positions, &m.normals, &m.triangles))
}

impl SceneAssets {
    /// Meshes the containers and loads the panorama.
    pub fn new(scene: Scene, cfg: &RenderConfig) -> Result<SceneAssets> {
        let env = load_environment(cfg)?;
        Ok(SceneAssets {
            cup: bvh_of(&scene.source.mesh(cfg.mesh_segments)),
            bowl: bvh_of(&scene.target.mesh(cfg.mesh_segments)),
            table: bvh_of(&scene.table.mesh()),
            scene,
            cup_texture: texture::find(Role::Cup, &cfg.cup_texture.to_string())?.1,
            bowl_texture: texture::find(Role::Bowl, &cfg.bowl_texture.to_string())?.1,
            env: Arc::new(env),
            optics: LiquidOptics {
                ior: cfg.ior,
                reflectivity: cfg.reflectivity,
            },
            max_depth: cfg.max_depth,
        })
    }

    /// The world at one frame: containers at `poses`, the liquid's surface BVH if any, the
    /// background plane if any.
    pub fn world(
        &self,
        poses: &FramePoses,
        liquid: Option<Arc<Bvh>>,
        plane: Option<BackgroundPlane>,
    ) -> World {
        let mut instances = vec![
            Instance::new(
                Object::Cup,
                self.cup.clone(),
                poses.source,
                Some(self.cup_texture),
            ),
            Instance::new(
                Object::Bowl,
                self.bowl.clone(),
                poses.target,
                Some(self.bowl_texture),
            ),
            Instance::new(
                Object::Table,
                self.table.clone(),
                liquids_scene::Pose::IDENTITY,
                Some(TABLE_TEXTURE),
            ),
        ];
        if let Some(l) = liquid {
            instances.push(Instance::new(
                Object::Liquid,
                l,
                liquids_scene::Pose::IDENTITY,
                None,
            ));
        }
        World {
            instances,
            plane,
            env: self.env.clone(),
            lights: default_lights(),
            optics: self.optics,
            max_depth: self.max_depth,
            ambient: 0.5,
        }
    }
}

/// The environment of `cfg`; an exposure that applies to no HDR panorama (an 8-bit one and no
/// photographic background) is refused rather than ignored.
fn load_environment(cfg: &RenderConfig) -> Result<Environment> {
    let env = Environment::load(&cfg.env, &cfg.panorama_options())?;
    if let (Some(ev), false, false) = (
        cfg.env_exposure_ev,
        env.is_hdr(),
        matches!(cfg.background, Source::Photo(_)),
    ) {
        return Err(Error::BadValue {
            name: "env_exposure_ev",
            value: ev.to_string(),
            why: "applies to HDR panoramas, and this panorama is an 8-bit image of display \
                  values (used as it is)"
                .into(),
        });
    }
    Ok(env)
}

/// A simulation opened for rendering, with the frame range resolved.
struct SimInput {
    sim: SimMeta,
    poses: PosesFile,
    reader: FramesReader,
    first: usize,
    end: usize,
}

fn open_sim(sim_dir: &Path, cfg: &RenderConfig) -> Result<SimInput> {
    let sim = liquids_sim::sim_dir::read_meta(sim_dir).map_err(sim_err(sim_dir))?;
    let poses = liquids_sim::sim_dir::read_poses(sim_dir).map_err(sim_err(sim_dir))?;
    let particles_path = sim_dir.join(&sim.files.particles);
    let reader = FramesReader::open(&particles_path).map_err(sim_err(sim_dir))?;
    let n = reader.len().min(poses.frames.len());
    if n == 0 {
        return Err(Error::Image {
            path: particles_path,
            what: "the simulation has no frames".into(),
        });
    }
    let [first, end] = cfg.frames.unwrap_or([0, n]);
    if end > n {
        return Err(Error::BadValue {
            name: "frames",
            value: format!("{first}..{end}"),
            why: format!("the simulation has frames 0..{n}"),
        });
    }
    Ok(SimInput {
        sim,
        poses,
        reader,
        first,
        end,
    })
}

/// Writes the scene of the first frame of `cfg.frames` into `dir` (see [`crate::export`]).
pub fn export_scene(sim_dir: &Path, cfg: &RenderConfig, dir: &Path) -> Result<()> {
    cfg.validate()?;
    let SimInput {
        sim,
        poses,
        mut reader,
        first,
        ..
    } = open_sim(sim_dir, cfg)?;
    let scene = Scene::new(sim.config.scene)?;
    let camera = cfg.view.camera(scene.focus(), cfg.width, cfg.height);
    let frame = reader.frame(first).map_err(sim_err(sim_dir))?;
    let liquid = if cfg.liquid {
        Some(surface::reconstruct(
            &frame.positions,
            sim.config.solver.spacing,
            &cfg.surface,
        )?)
    } else {
        None
    };
    let env = load_environment(cfg)?;
    let bg = Video::open(
        &cfg.background,
        1,
        &camera,
        scene.focus(),
        (&cfg.env, &env),
        &cfg.panorama_options(),
    )?
    .frame(0, poses.fps as f32)?;
    let plane = BackgroundPlane::behind(&camera, scene.focus(), PLANE_BEHIND, bg);
    let (cup, bowl) = (
        scene.source.mesh(cfg.mesh_segments),
        scene.target.mesh(cfg.mesh_segments),
    );
    let table = scene.table.mesh();
    let p = &poses.frames[first];
    crate::export::write_scene(
        dir,
        &crate::export::ExportMeshes {
            cup: (&cup, p.source),
            bowl: (&bowl, p.target),
            table: &table,
            liquid: liquid.as_ref(),
        },
        &camera,
        scene.focus(),
        &default_lights(),
        cfg.ior,
        &env,
        &plane,
    )
}

fn sim_err(dir: &Path) -> impl FnOnce(liquids_sim::Error) -> Error + '_ {
    move |source| Error::Sim {
        path: dir.to_path_buf(),
        source,
    }
}

/// Renders `sim_dir` into `out` with `cfg`.
pub fn render_sequence(
    sim_dir: &Path,
    out: &Path,
    cfg: &RenderConfig,
    progress: ProgressFn,
) -> Result<RenderReport> {
    let start = Instant::now();
    cfg.validate()?;
    let SimInput {
        sim,
        poses,
        mut reader,
        first,
        end,
    } = open_sim(sim_dir, cfg)?;
    let scene = Scene::new(sim.config.scene)?;
    let camera = cfg.view.camera(scene.focus(), cfg.width, cfg.height);
    let meta = RenderMeta {
        format: "liquids-sequence/1".into(),
        code_version: CODE_VERSION.into(),
        sim_id: sim.id.clone(),
        sim_config: sim.config.clone(),
        config: cfg.clone(),
        textures: TextureNames {
            cup: texture::CUP_TEXTURES[cfg.cup_texture].name.into(),
            bowl: texture::BOWL_TEXTURES[cfg.bowl_texture].name.into(),
        },
        fps: poses.fps,
        frames: [first, end],
        camera,
        legend: Legend::default(),
    };
    let meta_json = serde_json::to_string_pretty(&meta).map_err(|source| Error::Json {
        path: out.join("meta.json"),
        source,
    })?;
    // Finished already?
    let meta_path = out.join("meta.json");
    if meta_path.exists() {
        let old = std::fs::read_to_string(&meta_path).map_err(io_err(&meta_path))?;
        if old == meta_json {
            return Ok(RenderReport {
                skipped: true,
                timing: Timing::default(),
                preview_missing: None,
            });
        }
        return Err(Error::OutputExists(out.to_path_buf()));
    }
    if out.exists()
        && std::fs::read_dir(out)
            .map_err(io_err(out))?
            .next()
            .is_some()
    {
        return Err(Error::OutputExists(out.to_path_buf()));
    }
    let assets = SceneAssets::new(scene, cfg)?;
    let video = Video::open(
        &cfg.background,
        end - first,
        &camera,
        assets.scene.focus(),
        (&cfg.env, &*assets.env),
        &cfg.panorama_options(),
    )?;
    let staged = Staged::begin(out)?;
    let tmp = staged.path().to_path_buf();
    for sub in ["rgb", "labels", "depth"] {
        let d = tmp.join(sub);
        std::fs::create_dir_all(&d).map_err(io_err(&d))?;
    }
    let samples = sample_pattern(cfg.spp);
    let thermal = cfg
        .thermal
        .as_ref()
        .map(|t| write_thermal_rig(&tmp, &assets, &poses.frames[first], &camera, t, &samples))
        .transpose()?;
    let spacing = sim.config.solver.spacing;
    let mut timing = Timing {
        threads: rayon::current_num_threads(),
        ..Default::default()
    };
    let mut triangles = 0usize;
    // Frame k+1's inputs, surface and BVH (single-threaded) are prepared while frame k is
    // traced (parallel) and frame k-1's PNGs are written, so both cores stay busy; the stage
    // timings below therefore overlap.
    let prepare = |k: usize, reader: &mut FramesReader| -> Result<Prepared> {
        let t0 = Instant::now();
        let frame = reader.frame(k).map_err(sim_err(sim_dir))?;
        let bg = video.frame(k - first, poses.fps as f32)?;
        let t1 = Instant::now();
        let mesh = if cfg.liquid {
            Some(surface::reconstruct(
                &frame.positions,
                spacing,
                &cfg.surface,
            )?)
        } else {
            None
        };
        let t2 = Instant::now();
        let tris = mesh.as_ref().map_or(0, |m| m.triangles.len());
        let liquid = mesh
            .filter(|m| !m.triangles.is_empty())
            .map(|m| Arc::new(Bvh::build(&m.positions, &m.normals, &m.triangles)));
        let t3 = Instant::now();
        Ok(Prepared {
            k,
            liquid,
            bg,
            tris,
            times: [
                (t1 - t0).as_secs_f64(),
                (t2 - t1).as_secs_f64(),
                (t3 - t2).as_secs_f64(),
            ],
        })
    };
    let mut next = Some(prepare(first, &mut reader)?);
    let mut pending: Option<Rendered> = None;
    let mut done = 0;
    while let Some(cur) = next.take() {
        let k = cur.k;
        let (prepared, (rendered, written)) = rayon::join(
            || {
                (k + 1 < end)
                    .then(|| prepare(k + 1, &mut reader))
                    .transpose()
            },
            || {
                rayon::join(
                    || {
                        let t3 = Instant::now();
                        let plane = BackgroundPlane::behind(
                            &camera,
                            assets.scene.focus(),
                            PLANE_BEHIND,
                            cur.bg,
                        );
                        let mut world = assets.world(&poses.frames[k], cur.liquid, Some(plane));
                        let yaw = video.yaw(k - first, poses.fps as f32);
                        if yaw != 0.0 {
                            world.env = Arc::new(world.env.with_yaw(yaw));
                        }
                        let rgb = trace::render_rgb(&world, &camera, &samples);
                        let t4 = Instant::now();
                        let (labels, depth) = trace::render_labels(&world, &camera);
                        let thermal = thermal.as_ref().map(|(t, tcam)| {
                            thermal_cam::render_thermal(&world, tcam, t, None, k as u64)
                        });
                        let t5 = Instant::now();
                        Rendered {
                            k,
                            rgb,
                            labels,
                            depth,
                            thermal,
                            times: [(t4 - t3).as_secs_f64(), (t5 - t4).as_secs_f64()],
                        }
                    },
                    || {
                        pending
                            .take()
                            .map(|r| write_rendered(&tmp, cfg, r))
                            .transpose()
                    },
                )
            },
        );
        if let Some(png_s) = written? {
            timing.png_s += png_s;
            done += 1;
            progress(done, end - first);
        }
        let [input_s, mesh_s, bvh_s] = cur.times;
        timing.input_s += input_s;
        timing.mesh_s += mesh_s;
        timing.bvh_s += bvh_s;
        triangles += cur.tris;
        timing.trace_s += rendered.times[0];
        timing.labels_s += rendered.times[1];
        pending = Some(rendered);
        next = prepared?;
    }
    if let Some(r) = pending.take() {
        timing.png_s += write_rendered(&tmp, cfg, r)?;
        progress(end - first, end - first);
    }
    timing.frames = end - first;
    timing.liquid_triangles = triangles as f64 / timing.frames as f64;
    let preview_missing = make_preview(&tmp, poses.fps).err();
    timing.total_s = start.elapsed().as_secs_f64();
    let timing_path = tmp.join("timing.json");
    let timing_json = serde_json::to_string_pretty(&timing).map_err(|source| Error::Json {
        path: timing_path.clone(),
        source,
    })?;
    std::fs::write(&timing_path, timing_json).map_err(io_err(&timing_path))?;
    let mp = tmp.join("meta.json");
    std::fs::write(&mp, &meta_json).map_err(io_err(&mp))?;
    staged.commit(Existing::ReplaceEmpty)?;
    Ok(RenderReport {
        skipped: false,
        timing,
        preview_missing,
    })
}

/// A frame's inputs, ready to trace.
struct Prepared {
    k: usize,
    liquid: Option<Arc<Bvh>>,
    bg: crate::background::Image,
    tris: usize,
    /// Seconds: input, mesh, BVH.
    times: [f64; 3],
}

/// A traced frame, to be written.
struct Rendered {
    k: usize,
    rgb: Vec<[u8; 3]>,
    labels: Vec<[u8; 4]>,
    depth: Vec<u16>,
    /// The thermal camera's image (centikelvin), with a thermal rig.
    thermal: Option<Vec<u16>>,
    /// Seconds: colour, labels (and thermal).
    times: [f64; 2],
}

fn write_rendered(dir: &Path, cfg: &RenderConfig, r: Rendered) -> Result<f64> {
    let t = Instant::now();
    if let (Some(img), Some(tc)) = (r.thermal, &cfg.thermal) {
        let p = SequenceDir::new(dir).thermal(r.k);
        save_png::<Luma<u16>>(&p, tc.width, tc.height, img)?;
    }
    write_frame(dir, r.k, cfg.width, cfg.height, r.rgb, r.labels, r.depth)?;
    Ok(t.elapsed().as_secs_f64())
}

/// `thermal.json` of a sequence rendered with a thermal rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThermalMeta {
    /// The thermal camera.
    pub camera: Camera,
    /// Its settings.
    pub config: ThermalConfig,
    /// PNG value per kelvin.
    pub kelvin_scale: f32,
    /// The calibration board of `calibration/`.
    pub board: CalibrationBoard,
    /// The board's inner corners (row by row along x) in the colour image (pixels, the
    /// top-left corner of the image at (0, 0)), exact.
    pub board_corners_rgb: Vec<[f32; 2]>,
    /// The same corners in the thermal image, exact.
    pub board_corners_thermal: Vec<[f32; 2]>,
}

/// Renders the rig's calibration pair (`calibration/rgb.png`, `calibration/thermal.png`: the
/// heated board on the empty table) and writes `thermal.json` and `thermal/`; returns the
/// thermal settings and camera for the frames.
fn write_thermal_rig(
    dir: &Path,
    assets: &SceneAssets,
    poses: &FramePoses,
    camera: &Camera,
    t: &ThermalConfig,
    samples: &[(f32, f32)],
) -> Result<(ThermalConfig, Camera)> {
    let tcam = t.camera(camera);
    let board = CalibrationBoard::under(assets.scene.focus());
    let mut world = assets.world(poses, None, None);
    world.instances.retain(|i| i.object == Object::Table);
    world.instances.push(board.instance());
    let cal = dir.join("calibration");
    for d in [cal.clone(), dir.join("thermal")] {
        std::fs::create_dir_all(&d).map_err(io_err(&d))?;
    }
    let rgb = trace::render_rgb(&world, camera, samples);
    save_png::<Rgb<u8>>(
        &cal.join("rgb.png"),
        camera.width,
        camera.height,
        rgb.into_flattened(),
    )?;
    let th = thermal_cam::render_thermal(&world, &tcam, t, Some(&board), u64::MAX);
    save_png::<Luma<u16>>(&cal.join("thermal.png"), tcam.width, tcam.height, th)?;
    let project = |c: &Camera| -> Vec<[f32; 2]> {
        board
            .inner_corners()
            .iter()
            .filter_map(|p| c.project(*p).map(|(x, y, _)| [x, y]))
            .collect()
    };
    let meta = ThermalMeta {
        camera: tcam,
        config: t.clone(),
        kelvin_scale: thermal_cam::KELVIN_SCALE,
        board,
        board_corners_rgb: project(camera),
        board_corners_thermal: project(&tcam),
    };
    let p = dir.join("thermal.json");
    let text = serde_json::to_string_pretty(&meta).map_err(|source| Error::Json {
        path: p.clone(),
        source,
    })?;
    std::fs::write(&p, text).map_err(io_err(&p))?;
    Ok((t.clone(), tcam))
}

fn png_err(path: &Path) -> impl FnOnce(image::ImageError) -> Error + '_ {
    move |e| Error::Image {
        path: path.to_path_buf(),
        what: e.to_string(),
    }
}

fn save_png<P>(path: &Path, width: u32, height: u32, raw: Vec<P::Subpixel>) -> Result<()>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    let img: ImageBuffer<P, Vec<P::Subpixel>> = ImageBuffer::from_raw(width, height, raw)
        .ok_or_else(|| Error::Image {
            path: path.to_path_buf(),
            what: format!("pixel buffer does not match {width}x{height}"),
        })?;
    img.save(path).map_err(png_err(path))
}

/// Encodes and writes the three PNGs of frame `k` (in parallel).
pub fn write_frame(
    dir: &Path,
    k: usize,
    width: u32,
    height: u32,
    rgb: Vec<[u8; 3]>,
    labels: Vec<[u8; 4]>,
    depth: Vec<u16>,
) -> Result<()> {
    let d = SequenceDir::new(dir);
    let (rp, lp, dp) = (d.rgb(k), d.labels(k), d.depth(k));
    let (a, (b, c)) = rayon::join(
        || save_png::<Rgb<u8>>(&rp, width, height, rgb.into_flattened()),
        || {
            rayon::join(
                || save_png::<Rgba<u8>>(&lp, width, height, labels.into_flattened()),
                || save_png::<Luma<u16>>(&dp, width, height, depth),
            )
        },
    );
    a.and(b).and(c)
}

/// Encodes `dir/rgb/*.png` as `dir/preview.mp4` with ffmpeg; the reason when it cannot.
fn make_preview(dir: &Path, fps: f64) -> std::result::Result<(), String> {
    let encoder = crate::video::VideoEncoder::default();
    if !encoder.available() {
        return Err("ffmpeg not available".into());
    }
    encoder
        .write_mp4(&dir.join("rgb"), fps, &dir.join("preview.mp4"))
        .map_err(|e| e.to_string())
}
