//! Rendering frame by frame from particles in memory, as a loop that watches a simulation
//! while it runs needs (closed-loop pouring): the same assets, camera, backdrop, surface and
//! tracer as [`super::render_sequence`], so a live frame is the frame a sequence directory of
//! the same simulation would hold.

use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use liquids_scene::{FramePoses, Scene};

use super::assets::SceneAssets;
use super::config::RenderConfig;
use crate::background::{Video, PLANE_BEHIND};
use crate::bvh::Bvh;
use crate::camera::{sample_pattern, Camera};
use crate::trace::{self, BackgroundPlane, FrameImages};
use crate::{surface, Result};

/// Seconds one live frame took, by stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LiveTiming {
    /// Liquid surface and its BVH.
    pub surface_s: f64,
    /// Colour (the tracer at the configuration's samples per pixel).
    pub rgb_s: f64,
    /// Labels and depth.
    pub labels_s: f64,
}

/// A scene's renderer for frames given one at a time.
pub struct LiveRenderer {
    assets: SceneAssets,
    camera: Camera,
    video: Video,
    samples: Vec<(f32, f32)>,
    cfg: RenderConfig,
    spacing: f32,
    fps: f32,
}

impl LiveRenderer {
    /// The renderer of `scene` with `cfg` (its `frames` unused), for particles of `spacing`
    /// (m) at `fps` frames per second; a decoded background video holds its first
    /// `max_frames` frames.
    pub fn new(
        scene: Scene,
        cfg: &RenderConfig,
        spacing: f32,
        fps: f64,
        max_frames: usize,
    ) -> Result<LiveRenderer> {
        let mut cfg = cfg.clone();
        cfg.frames = None;
        cfg.validate()?;
        let camera = cfg.camera(scene.focus());
        let assets = SceneAssets::new(scene, &cfg)?;
        let video = Video::open(
            &cfg.background,
            max_frames.max(1),
            &camera,
            assets.scene.focus(),
            (&cfg.env, &*assets.env),
            &cfg.panorama_options(),
        )?;
        Ok(LiveRenderer {
            assets,
            camera,
            video,
            samples: sample_pattern(cfg.spp),
            cfg,
            spacing,
            fps: fps as f32,
        })
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.assets.scene
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The configuration.
    pub fn config(&self) -> &RenderConfig {
        &self.cfg
    }

    /// Frame `poses.frame`: the containers at `poses`, the liquid's surface from `positions`
    /// (m, world); colour, labels and depth, and the seconds each stage took.
    pub fn render(
        &self,
        poses: &FramePoses,
        positions: &[Vec3],
    ) -> Result<(FrameImages, LiveTiming)> {
        let t0 = Instant::now();
        let liquid = if self.cfg.liquid && !positions.is_empty() {
            let mesh = surface::reconstruct(positions, self.spacing, &self.cfg.surface)?;
            (!mesh.triangles.is_empty())
                .then(|| Arc::new(Bvh::build(&mesh.positions, &mesh.normals, &mesh.triangles)))
        } else {
            None
        };
        let t1 = Instant::now();
        let bg = self.video.frame(poses.frame, self.fps)?;
        let plane =
            BackgroundPlane::behind(&self.camera, self.assets.scene.focus(), PLANE_BEHIND, bg);
        let mut world = self.assets.world(poses, liquid, Some(plane));
        let yaw = self.video.yaw(poses.frame, self.fps);
        if yaw != 0.0 {
            world.env = Arc::new(world.env.with_yaw(yaw));
        }
        let rgb = trace::render_rgb(&world, &self.camera, &self.samples);
        let t2 = Instant::now();
        let (labels, depth) = trace::render_labels(&world, &self.camera);
        let t3 = Instant::now();
        Ok((
            FrameImages {
                width: self.cfg.width,
                height: self.cfg.height,
                rgb,
                labels,
                depth,
            },
            LiveTiming {
                surface_s: (t1 - t0).as_secs_f64(),
                rgb_s: (t2 - t1).as_secs_f64(),
                labels_s: (t3 - t2).as_secs_f64(),
            },
        ))
    }
}
