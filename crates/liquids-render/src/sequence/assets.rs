//! A scene's static rendering inputs (meshes, textures, panorama, backdrop), the simulation
//! a render reads, and the scene export.

use super::config::RenderConfig;
use crate::background::PLANE_BEHIND;
use crate::background::{Environment, Source, Video};
use crate::bvh::Bvh;
use crate::surface;
use crate::texture::{self, Role, TABLE_TEXTURE};
use crate::trace::{default_lights, BackgroundPlane, Instance, LiquidOptics, Object, World};
use crate::{Error, Result};
use liquids_scene::{FramePoses, Scene};
use liquids_sim::sim_dir::{PosesFile, SimMeta};
use liquids_sim::FramesReader;
use std::path::Path;
use std::sync::Arc;

/// The static part of a scene's rendering: container meshes, panorama, video.
pub struct SceneAssets {
    /// The scene.
    pub scene: Scene,
    cup: Arc<Bvh>,
    bowl: Arc<Bvh>,
    table: Arc<Bvh>,
    cup_texture: texture::Texture,
    bowl_texture: texture::Texture,
    pub(super) env: Arc<Environment>,
    optics: LiquidOptics,
    max_depth: u32,
    branch_cut: f32,
}

fn bvh_of(m: &liquids_scene::TriMesh) -> Arc<Bvh> {
    Arc::new(Bvh::build(&m.positions, &m.normals, &m.triangles))
}

impl SceneAssets {
    /// Meshes the containers and loads the panorama.
    ///
    /// The panorama and the three meshes are made side by side: a one-frame render waits on
    /// them (0.16 s of its 0.77 s on one thread, measured at frame 130 of issue 14's pour).
    pub fn new(scene: Scene, cfg: &RenderConfig) -> Result<SceneAssets> {
        let (env, (cup, (bowl, table))) = rayon::join(
            || load_environment(cfg),
            || {
                rayon::join(
                    || bvh_of(&scene.source.mesh(cfg.mesh_segments)),
                    || {
                        rayon::join(
                            || bvh_of(&scene.target.mesh(cfg.mesh_segments)),
                            || bvh_of(&scene.table.mesh()),
                        )
                    },
                )
            },
        );
        let env = env?;
        Ok(SceneAssets {
            cup,
            bowl,
            table,
            scene,
            cup_texture: texture::find(Role::Cup, &cfg.cup_texture.to_string())?.1,
            bowl_texture: texture::find(Role::Bowl, &cfg.bowl_texture.to_string())?.1,
            env: Arc::new(env),
            optics: LiquidOptics {
                ior: cfg.ior,
                reflectivity: cfg.reflectivity,
                tint: cfg.liquid_tint,
            },
            max_depth: cfg.max_depth,
            branch_cut: cfg.branch_cut,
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
            branch_cut: self.branch_cut,
            ambient: 0.5,
        }
    }
}

/// The environment of `cfg`; an exposure that applies to no HDR panorama (an 8-bit one and no
/// photographic background) is refused rather than ignored.
pub(super) fn load_environment(cfg: &RenderConfig) -> Result<Environment> {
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
pub(super) struct SimInput {
    pub(super) sim: SimMeta,
    pub(super) poses: PosesFile,
    pub(super) reader: FramesReader,
    pub(super) first: usize,
    pub(super) end: usize,
}

pub(super) fn open_sim(sim_dir: &Path, cfg: &RenderConfig) -> Result<SimInput> {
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
    export_frames(sim_dir, cfg, &mut |_| dir.to_path_buf(), true).map(|_| ())
}

/// Writes the scene of every frame `k` of `cfg.frames` into `dir/kkkkkk/` (six digits, as
/// the sequence directory names its frames), the background video advancing as it does in
/// the rendered sequence, for renderers that take one scene at a time. Returns the frames
/// written.
pub fn export_sequence(sim_dir: &Path, cfg: &RenderConfig, dir: &Path) -> Result<usize> {
    export_frames(sim_dir, cfg, &mut |k| dir.join(format!("{k:06}")), false)
}

fn export_frames(
    sim_dir: &Path,
    cfg: &RenderConfig,
    dir_of: &mut dyn FnMut(usize) -> std::path::PathBuf,
    first_only: bool,
) -> Result<usize> {
    cfg.validate()?;
    let SimInput {
        sim,
        poses,
        mut reader,
        first,
        end,
    } = open_sim(sim_dir, cfg)?;
    let end = if first_only { first + 1 } else { end };
    let scene = Scene::new(sim.config.scene)?;
    let camera = cfg.camera(scene.focus());
    let env = load_environment(cfg)?;
    let video = Video::open(
        &cfg.background,
        end - first,
        &camera,
        scene.focus(),
        (&cfg.env, &env),
        &cfg.panorama_options(),
    )?;
    let (cup, bowl) = (
        scene.source.mesh(cfg.mesh_segments),
        scene.target.mesh(cfg.mesh_segments),
    );
    let table = scene.table.mesh();
    for k in first..end {
        let frame = reader.frame(k).map_err(sim_err(sim_dir))?;
        let liquid = if cfg.liquid {
            Some(surface::reconstruct(
                &frame.positions,
                sim.config.solver.spacing,
                &cfg.surface,
            )?)
        } else {
            None
        };
        let bg = video.frame(k - first, poses.fps as f32)?;
        let plane = BackgroundPlane::behind(&camera, scene.focus(), PLANE_BEHIND, bg);
        let p = &poses.frames[k];
        crate::export::write_scene(
            &dir_of(k),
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
        )?;
    }
    Ok(end - first)
}

pub(super) fn sim_err(dir: &Path) -> impl FnOnce(liquids_sim::Error) -> Error + '_ {
    move |source| Error::Sim {
        path: dir.to_path_buf(),
        source,
    }
}
