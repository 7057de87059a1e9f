//! The render variables of one sequence ([`RenderConfig`]) and their parsers.

use crate::background::{PanoramaOptions, Source};
use crate::camera::MAX_SIDE;
use crate::camera::{CameraJitter, View};
use crate::surface::SurfaceConfig;
use crate::texture::{self, Role};
use crate::thermal::ThermalConfig;
use crate::trace;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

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
    /// The panorama (and a photographic background made from it) turned about the vertical
    /// by this many radians before any pan (absent: not turned): where the light comes from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_yaw_rad: Option<f32>,
    /// The camera moved off the view's pose (absent: the view's camera).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_jitter: Option<CameraJitter>,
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
    /// A coloured or cloudy liquid (absent: clear water).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub liquid_tint: Option<crate::trace::Tint>,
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
    /// Share of a pixel's light (0 to 1) below which a branch of a liquid path stops meeting
    /// the liquid and is traced on as past `max_depth` ([`trace::World::branch_cut`];
    /// [`trace::DEFAULT_BRANCH_CUT`] by default). A `meta.json` written before the field
    /// existed reads as 0, which is what those sequences were rendered with.
    #[serde(default)]
    pub branch_cut: f32,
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
            env_yaw_rad: None,
            camera_jitter: None,
            env_any_aspect: false,
            cup_texture: 0,
            bowl_texture: 0,
            ior: 1.33,
            reflectivity: trace::REFLECTIVITY_NORMAL,
            liquid_tint: None,
            liquid: true,
            width: 400,
            height: 300,
            frames: None,
            spp: 4,
            max_depth: 8,
            branch_cut: trace::DEFAULT_BRANCH_CUT,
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
        if !(self.branch_cut.is_finite() && (0.0..1.0).contains(&self.branch_cut)) {
            return bad(
                "branch_cut",
                self.branch_cut.to_string(),
                "must be in [0, 1)".into(),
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
        if let Some(y) = self
            .env_yaw_rad
            .filter(|y| !(y.is_finite() && y.abs() <= 7.0))
        {
            return bad(
                "env_yaw_rad",
                y.to_string(),
                "must be within +-7 radians".into(),
            );
        }
        if let Some(j) = &self.camera_jitter {
            j.validate()?;
        }
        if let Some(t) = &self.liquid_tint {
            t.validate()?;
        }
        self.surface.validate()
    }

    /// The camera of this configuration for a scene whose pour is at `focus`: the view's,
    /// moved by `camera_jitter`.
    pub fn camera(&self, focus: glam::Vec3) -> crate::camera::Camera {
        let c = self.view.camera(focus, self.width, self.height);
        match &self.camera_jitter {
            Some(j) => c.jittered(j),
            None => c,
        }
    }

    /// The panorama's turn before any pan (radians).
    pub fn env_yaw(&self) -> f32 {
        self.env_yaw_rad.unwrap_or(0.0)
    }

    /// How panoramas are read and mapped.
    pub fn panorama_options(&self) -> PanoramaOptions {
        PanoramaOptions {
            exposure_ev: self.env_exposure_ev,
            any_aspect: self.env_any_aspect,
            yaw_rad: self.env_yaw(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_written_before_the_branch_cut_reads_as_no_cut() {
        let cfg = RenderConfig::default();
        assert_eq!(cfg.branch_cut, trace::DEFAULT_BRANCH_CUT);
        let mut json = serde_json::to_value(&cfg).unwrap();
        json.as_object_mut().unwrap().remove("branch_cut");
        let old: RenderConfig = serde_json::from_value(json).unwrap();
        assert_eq!(old.branch_cut, 0.0);
        assert_eq!(
            RenderConfig {
                branch_cut: cfg.branch_cut,
                ..old
            },
            cfg
        );
    }
}
