//! Rendering a simulation into a sequence directory, and the render variables.
//!
//! The directory is assembled as `.NAME.partial/` beside it and renamed when complete, so a
//! finished sequence is never half-written; rerunning an interrupted render starts that
//! sequence again, and rerunning a finished one with the same configuration does nothing.

mod assets;
mod config;
mod live;
mod meta;

mod output;

use crate::background::Video;
pub use crate::background::PLANE_BEHIND;
use crate::bvh::Bvh;
use crate::camera::sample_pattern;
pub use crate::camera::MAX_SIDE;
use crate::sequence_dir::SequenceDir;
use crate::surface;
use crate::texture;
use crate::thermal as thermal_cam;
use crate::trace::{self, BackgroundPlane};
use crate::{io_err, Error, Result, CODE_VERSION};
use liquids_scene::Scene;
use liquids_sim::files::{Existing, Staged};
use liquids_sim::FramesReader;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

pub use assets::{export_scene, export_sequence, SceneAssets};
use assets::{open_sim, sim_err, SimInput};
pub use config::{parse_frames, parse_reflectivity, parse_size, RenderConfig};
pub use live::{LiveRenderer, LiveTiming};
pub use meta::{Legend, RenderMeta, RenderReport, TextureNames, ThermalMeta, Timing};
pub use output::write_frame;
use output::{make_preview, write_rendered, write_thermal_rig, Rendered};

/// Progress of a render: frames done of total.
pub type ProgressFn<'a> = &'a mut dyn FnMut(usize, usize);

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
    let camera = cfg.camera(scene.focus());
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
        path: SequenceDir::new(out).meta(),
        source,
    })?;
    // Finished already?
    let meta_path = SequenceDir::new(out).meta();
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
    let spacing = sim.config.solver.spacing;
    // A frame's liquid: its particles read, the surface made and its BVH built (the surface
    // single-threaded in parts).
    let liquid_of = |k: usize, reader: &mut FramesReader| -> Result<Liquid> {
        let t0 = Instant::now();
        let frame = reader.frame(k).map_err(sim_err(sim_dir))?;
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
        let bvh = mesh
            .filter(|m| !m.triangles.is_empty())
            .map(|m| Arc::new(Bvh::build(&m.positions, &m.normals, &m.triangles)));
        let t3 = Instant::now();
        Ok(Liquid {
            bvh,
            tris,
            times: [
                (t1 - t0).as_secs_f64(),
                (t2 - t1).as_secs_f64(),
                (t3 - t2).as_secs_f64(),
            ],
        })
    };
    // The first frame's liquid is made while the containers, panorama and video are set up:
    // a short render waits on both.
    let (set_up, first_liquid) = rayon::join(
        || -> Result<(SceneAssets, Video)> {
            let assets = SceneAssets::new(scene, cfg)?;
            let video = Video::open(
                &cfg.background,
                end - first,
                &camera,
                assets.scene.focus(),
                (&cfg.env, &*assets.env),
                &cfg.panorama_options(),
            )?;
            Ok((assets, video))
        },
        || liquid_of(first, &mut reader),
    );
    let (assets, video) = set_up?;
    let mut first_liquid = Some(first_liquid?);
    let staged = Staged::begin(out)?;
    let tmp = staged.path().to_path_buf();
    for sub in SequenceDir::FRAME_FOLDERS {
        let d = tmp.join(sub);
        std::fs::create_dir_all(&d).map_err(io_err(&d))?;
    }
    let samples = sample_pattern(cfg.spp);
    let thermal = cfg
        .thermal
        .as_ref()
        .map(|t| write_thermal_rig(&tmp, &assets, &poses.frames[first], &camera, t, &samples))
        .transpose()?;
    let mut timing = Timing {
        threads: rayon::current_num_threads(),
        ..Default::default()
    };
    let mut triangles = 0usize;
    // Frame k+1's inputs, surface and BVH (single-threaded) are prepared while frame k is
    // traced (parallel) and frame k-1's PNGs are written, so both cores stay busy; the stage
    // timings below therefore overlap.
    let prepare =
        |k: usize, liquid: Option<Liquid>, reader: &mut FramesReader| -> Result<Prepared> {
            let Liquid {
                bvh,
                tris,
                mut times,
            } = match liquid {
                Some(l) => l,
                None => liquid_of(k, reader)?,
            };
            let t0 = Instant::now();
            let bg = video.frame(k - first, poses.fps as f32)?;
            times[0] += t0.elapsed().as_secs_f64();
            Ok(Prepared {
                k,
                liquid: bvh,
                bg,
                tris,
                times,
            })
        };
    let mut next = Some(prepare(first, first_liquid.take(), &mut reader)?);
    let mut pending: Option<Rendered> = None;
    let mut done = 0;
    while let Some(cur) = next.take() {
        let k = cur.k;
        let (prepared, (rendered, written)) = rayon::join(
            || {
                (k + 1 < end)
                    .then(|| prepare(k + 1, None, &mut reader))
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
    // A one-frame sequence's PNG is its preview: encoding it as a video took ffmpeg 0.2 s,
    // a quarter of such a render.
    let preview_missing = if end - first == 1 {
        Some("one frame: rgb/ holds it".to_string())
    } else {
        make_preview(&tmp, poses.fps).err()
    };
    timing.total_s = start.elapsed().as_secs_f64();
    let timing_path = tmp.join("timing.json");
    let timing_json = serde_json::to_string_pretty(&timing).map_err(|source| Error::Json {
        path: timing_path.clone(),
        source,
    })?;
    std::fs::write(&timing_path, timing_json).map_err(io_err(&timing_path))?;
    let mp = SequenceDir::new(&tmp).meta();
    std::fs::write(&mp, &meta_json).map_err(io_err(&mp))?;
    staged.commit(Existing::ReplaceEmpty)?;
    Ok(RenderReport {
        skipped: false,
        timing,
        preview_missing,
    })
}

/// A frame's liquid surface, ready to trace.
struct Liquid {
    bvh: Option<Arc<Bvh>>,
    tris: usize,
    /// Seconds: input, mesh, BVH.
    times: [f64; 3],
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
