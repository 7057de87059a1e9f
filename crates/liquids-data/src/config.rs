//! The dataset configuration (a TOML file, or the `quick` and `paper` presets) and its
//! resolution into concrete sets of values.

use std::str::FromStr;

use liquids_render::background::{Builtin, Photo};
use liquids_render::camera::View;
use liquids_render::texture::{BOWL_TEXTURES, CUP_TEXTURES};
use liquids_scene::{ContainerKind, SceneConfig, Trajectory};
use liquids_sim::Preset;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Everything that determines a dataset's bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// Name of the preset or file this came from.
    pub name: String,
    /// Dataset seed: every sequence's variables and every simulation's seed derive from it.
    pub seed: u64,
    /// Simulations: `["all"]` for the 81, or scene ids like `cup-bowl-60-fast`.
    pub scenes: Vec<String>,
    /// Solver preset of the simulations (`quick`, `default`, `fine`).
    pub sim_preset: String,
    /// Particle spacing (m), overriding the solver preset's (for tests and experiments).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_spacing: Option<f32>,
    /// Simulated seconds (the paper: 15).
    pub sim_seconds: f64,
    /// Number of sequences to render.
    pub sequences: usize,
    /// Share of sequences rendered without the liquid (negative examples).
    pub negative_share: f64,
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Frames `[first, end)` of each simulation that each sequence renders.
    pub frames: [usize; 2],
    /// Samples per pixel.
    pub spp: u32,
    /// The render variables sequences are sampled from.
    pub grid: GridConfig,
    /// The camera and the light randomised per sequence, around the grid's values (absent:
    /// off, the grid's values alone).
    #[serde(default, skip_serializing_if = "crate::randomise::Randomise::is_off")]
    pub randomise: crate::randomise::Randomise,
    /// Share of simulations held out for testing (whole simulations).
    pub test_share: f64,
}

/// The sets of render-variable values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridConfig {
    /// View names, or `["all"]` for the 48.
    pub views: Vec<String>,
    /// Built-in backgrounds: procedural lab-wall videos by number (0..7) and photographic
    /// backgrounds by a real panorama's name (`"courtyard"`); a list may mix them.
    pub backgrounds: Vec<Builtin>,
    /// Built-in panoramas: procedural rooms by number (0..7), real ones by name; or empty: the
    /// panorama with the background's number or name (the original paired each video with its
    /// photo sphere). A photographic background always comes with its own panorama, so that
    /// backdrop and reflections agree; the others draw from this list.
    pub envs: Vec<Builtin>,
    /// Cup textures (0..6).
    pub cup_textures: Vec<usize>,
    /// Bowl textures (0..6).
    pub bowl_textures: Vec<usize>,
    /// Indices of refraction.
    pub iors: Vec<f32>,
    /// Reflectivities (`normal` is 0.2, `none` 0.0).
    pub reflectivities: Vec<f32>,
}

impl DatasetConfig {
    /// A named preset: `quick` (finishes in a few minutes on 2 cores), `standard` (the
    /// standard experiment's), `pour` (closed-loop pouring's perception data) or `paper` (the
    /// paper's dataset: 81 simulations, 10,122 sequences of 450 frames at 400x300).
    pub fn preset(name: &str) -> Result<DatasetConfig> {
        match name {
            "paper" => Ok(DatasetConfig {
                name: "paper".into(),
                seed: 0,
                scenes: vec!["all".into()],
                sim_preset: "default".into(),
                sim_spacing: None,
                sim_seconds: 15.0,
                sequences: 10_122,
                negative_share: 0.1,
                width: 400,
                height: 300,
                frames: [0, 450],
                spp: 4,
                grid: GridConfig {
                    views: vec!["all".into()],
                    // The paper's 8 videos, and 8 photographic backgrounds beside them; its 8
                    // photo spheres are the 8 real panoramas.
                    backgrounds: Builtin::all(),
                    envs: Builtin::photos(),
                    // The paper's 6 of each (its grid, 8 videos each with its panorama, had
                    // 165,888 renders per simulation; with the photographic backgrounds and
                    // real panoramas ours has 1,492,992).
                    cup_textures: (0..6).collect(),
                    bowl_textures: (0..6).collect(),
                    iors: vec![1.1, 1.2, 1.33],
                    reflectivities: vec![0.2, 0.0],
                },
                randomise: Default::default(),
                test_share: 0.2,
            }),
            "quick" => Ok(DatasetConfig {
                name: "quick".into(),
                seed: 0,
                scenes: vec![
                    "cup-bowl-60-fast".into(),
                    "mug-dog-dish-60-fast".into(),
                    "bottle-fruit-bowl-60-fast".into(),
                ],
                sim_preset: "quick".into(),
                sim_spacing: None,
                sim_seconds: 4.5,
                sequences: 12,
                negative_share: 0.1,
                width: 160,
                height: 120,
                frames: [75, 135],
                spp: 4,
                grid: GridConfig {
                    views: [
                        "s-level-mid",
                        "n-level-mid",
                        "s-level-near",
                        "n-level-far",
                        "s-level-far",
                        "sw-down-mid",
                        "e-level-mid",
                    ]
                    .map(String::from)
                    .to_vec(),
                    backgrounds: Builtin::all(),
                    envs: Builtin::photos(),
                    cup_textures: (0..7).collect(),
                    bowl_textures: (0..7).collect(),
                    iors: vec![1.1, 1.2, 1.33],
                    reflectivities: vec![0.2, 0.0],
                },
                randomise: Default::default(),
                test_share: 0.34,
            }),
            // The quick grid on 36 pours: each source into each target at 60 and 90 % fills,
            // poured fast and part-way (both tilt through the pour inside the frames: 36-90
            // and 40-100 degrees), 144 sequences of 90 frames (3 s around the pour), 12
            // simulations held out. The standard diagnosis (docs/results/diagnosis-standard/)
            // found the networks over-fit 6 training simulations (training F1 0.9, held-out
            // 0.3-0.4) and that twice the training simulations moved E1 most (0.418 -> 0.729);
            // on the glassy water 12 over-fit again, so the budget goes to the simulations and
            // sequences rather than to longer training. 160x120 like quick: a network's
            // iteration costs its pixels.
            "standard" => {
                let mut c = DatasetConfig::preset("quick")?;
                c.name = "standard".into();
                c.scenes = ["cup", "mug", "bottle"]
                    .iter()
                    .flat_map(|src| {
                        ["bowl", "dog-dish", "fruit-bowl"]
                            .iter()
                            .flat_map(move |dst| {
                                ["60", "90"].into_iter().flat_map(move |fill| {
                                    ["fast", "partial"].map(|t| format!("{src}-{dst}-{fill}-{t}"))
                                })
                            })
                    })
                    .collect();
                c.sim_seconds = 5.0;
                c.sequences = 144;
                c.frames = [60, 150];
                c.test_share = 0.34;
                Ok(c)
            }
            // The data of closed-loop pouring's perception (`liquids pour train-volume` and
            // its tracking network): the six source-target pairs that `liquids pour bench`
            // does not pour (its trials are cup into bowl, bottle into dog dish and mug into
            // fruit bowl, so every bench trial is a pair no network or volume model saw), each
            // at 60 % poured part-way and back (`partial`) and at 90 % poured fast: pours
            // that stop and settle, and full ones. One view, the pour's (`s-level-mid`: a
            // fixed view of E1, E3 and E4, the stream in profile, the liquid hidden inside the
            // target), 24 sequences of 240 frames (0-8 s: from upright, the
            // target empty, as a pour begins, to the pour's end), 3 simulations
            // held out.
            "pour" => {
                let mut c = DatasetConfig::preset("quick")?;
                c.name = "pour".into();
                c.scenes = [
                    "cup-dog-dish-60-partial",
                    "cup-dog-dish-90-fast",
                    "cup-fruit-bowl-60-partial",
                    "cup-fruit-bowl-90-fast",
                    "mug-bowl-60-partial",
                    "mug-bowl-90-fast",
                    "mug-dog-dish-60-partial",
                    "mug-dog-dish-90-fast",
                    "bottle-bowl-60-partial",
                    "bottle-bowl-90-fast",
                    "bottle-fruit-bowl-60-partial",
                    "bottle-fruit-bowl-90-fast",
                ]
                .map(String::from)
                .to_vec();
                c.sim_seconds = 8.0;
                c.sequences = 24;
                c.negative_share = 0.0;
                c.frames = [0, 240];
                c.grid.views = vec!["s-level-mid".into()];
                c.test_share = 0.25;
                Ok(c)
            }
            _ => Err(Error::UnknownName {
                what: "dataset preset",
                given: name.to_string(),
                valid: "quick, standard, pour, paper, or a .toml file".into(),
            }),
        }
    }

    /// Reads a TOML file.
    pub fn from_toml(path: &std::path::Path) -> Result<DatasetConfig> {
        let text = std::fs::read_to_string(path).map_err(crate::io_err(path))?;
        toml::from_str(&text).map_err(|e| Error::Format {
            path: path.to_path_buf(),
            what: e.to_string(),
        })
    }

    /// As TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// As TOML, after a comment block that explains every field.
    pub fn to_toml_documented(&self) -> String {
        format!("{TOML_HELP}{}", self.to_toml())
    }

    /// Resolves names and checks every value.
    pub fn resolve(&self) -> Result<Resolved> {
        let bad = |name: &'static str, value: String, why: &str| Error::BadValue {
            name,
            value,
            why: why.to_string(),
        };
        let scenes = if self.scenes.iter().any(|s| s == "all") {
            SceneConfig::all()
        } else {
            self.scenes
                .iter()
                .map(|s| parse_scene_id(s))
                .collect::<Result<Vec<_>>>()?
        };
        if scenes.is_empty() {
            return Err(bad(
                "scenes",
                "[]".into(),
                "at least one simulation is needed",
            ));
        }
        let mut ids: Vec<String> = scenes.iter().map(|s| s.id()).collect();
        ids.sort();
        ids.dedup();
        if ids.len() != scenes.len() {
            return Err(bad(
                "scenes",
                format!("{:?}", self.scenes),
                "a simulation is listed twice",
            ));
        }
        let preset = Preset::from_str(&self.sim_preset)?;
        if let Some(h) = self.sim_spacing {
            if !(h.is_finite() && (5e-4..=0.05).contains(&h)) {
                return Err(bad(
                    "sim_spacing",
                    h.to_string(),
                    "must be in [0.0005, 0.05] m",
                ));
            }
        }
        if !(self.sim_seconds.is_finite() && self.sim_seconds > 0.0) {
            return Err(bad(
                "sim_seconds",
                self.sim_seconds.to_string(),
                "must be positive",
            ));
        }
        let sim_frames = (self.sim_seconds * 30.0).round() as usize;
        let [a, b] = self.frames;
        if b <= a || b > sim_frames {
            return Err(bad(
                "frames",
                format!("[{a}, {b}]"),
                &format!(
                    "must be a non-empty range within the {sim_frames} frames of {} s",
                    self.sim_seconds
                ),
            ));
        }
        if self.sequences == 0 {
            return Err(bad(
                "sequences",
                "0".into(),
                "at least one sequence is needed",
            ));
        }
        if !(0.0..=1.0).contains(&self.negative_share) {
            return Err(bad(
                "negative_share",
                self.negative_share.to_string(),
                "must be in [0, 1]",
            ));
        }
        self.randomise.validate()?;
        if !(0.0..1.0).contains(&self.test_share) {
            return Err(bad(
                "test_share",
                self.test_share.to_string(),
                "must be in [0, 1)",
            ));
        }
        let g = &self.grid;
        let views = if g.views.iter().any(|v| v == "all") {
            View::all()
        } else {
            g.views
                .iter()
                .map(|v| v.parse::<View>())
                .collect::<liquids_render::Result<Vec<_>>>()?
        };
        let check = |name: &'static str, v: &[usize], n: usize| -> Result<()> {
            if v.is_empty() || v.iter().any(|&k| k >= n) {
                return Err(bad(
                    name,
                    format!("{v:?}"),
                    &format!("must be a non-empty list of 0..{}", n - 1),
                ));
            }
            Ok(())
        };
        let check_builtins = |name: &'static str, v: &[Builtin]| -> Result<()> {
            if v.is_empty() || v.iter().any(|b| !b.is_valid()) {
                let list: Vec<String> = v.iter().map(|b| b.to_string()).collect();
                return Err(bad(
                    name,
                    format!("[{}]", list.join(", ")),
                    &format!(
                        "must be a non-empty list of 0..{} and real panorama names ({})",
                        liquids_render::background::BUILTIN - 1,
                        Photo::names()
                    ),
                ));
            }
            Ok(())
        };
        check_builtins("grid.backgrounds", &g.backgrounds)?;
        if !g.envs.is_empty() {
            check_builtins("grid.envs", &g.envs)?;
        }
        check("grid.cup_textures", &g.cup_textures, CUP_TEXTURES.len())?;
        check("grid.bowl_textures", &g.bowl_textures, BOWL_TEXTURES.len())?;
        if views.is_empty() || g.iors.is_empty() || g.reflectivities.is_empty() {
            return Err(bad(
                "grid",
                "empty set".into(),
                "every variable needs at least one value",
            ));
        }
        let resolved = Resolved {
            scenes,
            preset,
            views,
            grid: g.clone(),
        };
        // Let the renderer check the numeric variables.
        for &ior in &g.iors {
            for &r in &g.reflectivities {
                liquids_render::RenderConfig {
                    ior,
                    reflectivity: r,
                    width: self.width,
                    height: self.height,
                    spp: self.spp,
                    ..Default::default()
                }
                .validate()?;
            }
        }
        Ok(resolved)
    }
}

const TOML_HELP: &str = "\
# liquids dataset configuration (liquids generate --preset FILE.toml --out DATASET)
# name            label of this configuration
# seed            every sequence's variables and every simulation's seed derive from it
# scenes          [\"all\"] for the 81 simulations, or ids SOURCE-TARGET-FILL-TRAJECTORY
# sim_preset      solver preset: quick (4 mm particles), default (2.4 mm), fine (1.7 mm)
# sim_spacing     optional particle spacing in metres, overriding the preset
# sim_seconds     simulated seconds per simulation (30 frames per second)
# sequences       number of sequences; sequence k renders simulation k mod (number of scenes)
# negative_share  share of sequences rendered without liquid
# width, height   image size in pixels
# frames          [first, end) frames of each simulation that every sequence renders
# spp             samples per pixel (fixed stratified pattern)
# test_share      share of simulations held out, whole, for the test sets
# [grid]          the sets each sequence's render variables are drawn from, uniformly:
#   views         names AZIMUTH-ELEVATION-DISTANCE, or [\"all\"] for the 48
#   backgrounds   built-in backgrounds: 0..7 procedural lab-wall videos, and the real panoramas
#                 city courtyard forest interior night studio sunrise sunset as photographic
#                 backgrounds (the panorama as the camera sees it, panning, people passing);
#                 a list may mix them: [0, 3, \"courtyard\"]
#   envs          built-in panoramas: 0..7 procedural rooms and the eight real names; []
#                 pairs each background with the panorama of its number or name; a
#                 photographic background always comes with its own panorama
#   cup_textures, bowl_textures   0..6
#   iors          indices of refraction; reflectivities: 0.2 (normal) and/or 0.0 (none)
# [randomise]     optional: per sequence, drawn uniformly around the grid's values (0: off)
#   camera_offset_m     the eye moved up to this far along each axis (m, at most 0.25)
#   camera_angle_deg    turned up to this in yaw and pitch, half in roll (degrees, at most 30)
#   focal_range         the focal length scaled by 1 +- this (at most 0.5)
#   env_yaw             true: the panorama turned about the vertical at random
#   exposure_range_ev   an HDR panorama's exposure moved up to this many stops (at most 3)
#   tint_share          share of sequences whose liquid is coloured (tea, juice; 0..1)
#   turbidity_max_per_m a tinted liquid also scatters up to this much light per metre (<= 200)

";

/// A configuration with its names resolved.
#[derive(Clone, Debug)]
pub struct Resolved {
    /// The simulations' scenes, in order.
    pub scenes: Vec<SceneConfig>,
    /// Their solver preset.
    pub preset: Preset,
    /// The views.
    pub views: Vec<View>,
    /// The other variables.
    pub grid: GridConfig,
}

impl Resolved {
    /// Number of distinct renders per simulation (with and without liquid).
    pub fn grid_size(&self) -> u64 {
        let g = &self.grid;
        // (background, panorama) pairs: a photographic background brings its own panorama,
        // a video is paired with each of `envs` (or its own number's when empty).
        let envs = if g.envs.is_empty() { 1 } else { g.envs.len() };
        let pairs: usize = g
            .backgrounds
            .iter()
            .map(|b| match b {
                Builtin::Photo(_) => 1,
                Builtin::Procedural(_) => envs,
            })
            .sum();
        (self.views.len()
            * pairs
            * g.cup_textures.len()
            * g.bowl_textures.len()
            * g.iors.len()
            * g.reflectivities.len()
            * 2) as u64
    }
}

/// Parses a simulation id `SOURCE-TARGET-FILL%-TRAJECTORY` (`mug-dog-dish-30-partial`).
pub fn parse_scene_id(id: &str) -> Result<SceneConfig> {
    let bad = || {
        Error::UnknownName {
        what: "simulation id",
        given: id.to_string(),
        valid: "SOURCE-TARGET-FILL-TRAJECTORY, e.g. cup-bowl-60-slow (sources cup|bottle|mug, targets bowl|dog-dish|fruit-bowl, fills 30|60|90, trajectories slow|fast|partial), or all".into(),
    }
    };
    let parts: Vec<&str> = id.split('-').collect();
    if parts.len() < 4 {
        return Err(bad());
    }
    let source: ContainerKind = parts[0].parse().map_err(|_| bad())?;
    let trajectory: Trajectory = parts[parts.len() - 1].parse().map_err(|_| bad())?;
    let fill: u32 = parts[parts.len() - 2].parse().map_err(|_| bad())?;
    let target: ContainerKind = parts[1..parts.len() - 2]
        .join("-")
        .parse()
        .map_err(|_| bad())?;
    let scene = SceneConfig {
        source,
        target,
        fill: fill as f64 / 100.0,
        trajectory,
    };
    scene.validate().map_err(|_| bad())?;
    if scene.id() != id {
        return Err(bad());
    }
    Ok(scene)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_resolve_and_the_original_paper_grid_has_165888_renders() {
        let mut paper = DatasetConfig::preset("paper").unwrap();
        let p = paper.resolve().unwrap();
        assert_eq!(p.scenes.len(), 81);
        // 48 views x (8 videos x 8 real panoramas + 8 photographic backgrounds with their own)
        // x 6 x 6 textures x 3 iors x 2 reflectivities x liquid or not.
        assert_eq!(p.grid_size(), 48 * (8 * 8 + 8) * 6 * 6 * 3 * 2 * 2);
        // The paper's own grid: 8 videos, each with its panorama.
        paper.grid.backgrounds = (0..8).map(Builtin::Procedural).collect();
        paper.grid.envs = vec![];
        assert_eq!(paper.resolve().unwrap().grid_size(), 165_888);
        let mut mixed = paper.clone();
        mixed.grid.backgrounds = vec![Builtin::Procedural(2), Builtin::Photo(Photo::Night)];
        mixed.grid.envs = vec![Builtin::Photo(Photo::Forest), Builtin::Procedural(5)];
        assert_eq!(mixed.resolve().unwrap().grid_size(), 165_888 / 8 * 3);
        let q = DatasetConfig::preset("quick").unwrap().resolve().unwrap();
        assert_eq!(q.scenes.len(), 3);
        let s = DatasetConfig::preset("standard")
            .unwrap()
            .resolve()
            .unwrap();
        assert_eq!(s.scenes.len(), 36);
        assert!(DatasetConfig::preset("huge").is_err());
    }

    #[test]
    fn toml_round_trips_and_bad_values_are_named() {
        let p = DatasetConfig::preset("quick").unwrap();
        let back: DatasetConfig = toml::from_str(&p.to_toml_documented()).unwrap();
        assert_eq!(back, p);
        let mut bad = p.clone();
        bad.grid.cup_textures = vec![9];
        assert!(bad
            .resolve()
            .unwrap_err()
            .to_string()
            .contains("cup_textures"));
        let mut bad = p.clone();
        bad.frames = [100, 400];
        assert!(bad.resolve().unwrap_err().to_string().contains("frames"));
        let mut bad = p.clone();
        bad.grid.views = vec!["up-level-mid".into()];
        assert!(bad
            .resolve()
            .unwrap_err()
            .to_string()
            .contains("up-level-mid"));
    }

    #[test]
    fn scene_ids_parse_back() {
        for s in SceneConfig::all() {
            assert_eq!(parse_scene_id(&s.id()).unwrap(), s);
        }
        assert_eq!(parse_scene_id("cup-bowl-50-slow").unwrap().fill, 0.5);
        assert!(parse_scene_id("cup-bowl-0-slow").is_err());
        assert!(parse_scene_id("cup-cup-60-slow").is_err());
        assert!(parse_scene_id("teapot").is_err());
    }
}
