//! The plan of a dataset: its simulations and sequences with every variable, derived from the
//! configuration alone, and the experiment splits. This is what `dataset.json` holds.

use liquids_render::background::Builtin;
use liquids_render::camera::{Azimuth, Distance, Elevation, View};
use liquids_render::RenderConfig;
use liquids_sim::SimConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{DatasetConfig, Resolved};
use crate::{Error, Result};

/// Format of `dataset.json`.
pub const FORMAT: &str = "liquids-dataset/1";

/// `dataset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetJson {
    /// Format version.
    pub format: String,
    /// Code that planned it.
    pub code_version: String,
    /// The configuration (preset name, seed, sizes, the variable grid).
    pub config: DatasetConfig,
    /// Distinct renders per simulation in the grid.
    pub grid_size: u64,
    /// Frame rate (frames/s).
    pub fps: f64,
    /// Simulations, in `sims/<id>/`.
    pub sims: Vec<SimEntry>,
    /// Sequences, in `sequences/<id>/`.
    pub sequences: Vec<SequenceEntry>,
    /// The simulations whose sequences form the test sets.
    pub test_sims: Vec<String>,
    /// How the splits are made.
    pub splits_note: String,
}

/// One simulation of the dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimEntry {
    /// Simulation id (`cup-bowl-60-slow`), also its directory name under `sims/`.
    pub id: String,
    /// Its full configuration (seed included).
    pub config: SimConfig,
}

/// Which part of an experiment a sequence belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Part {
    /// Training set.
    Train,
    /// Test set.
    Test,
}

impl Part {
    /// Both.
    pub const ALL: [Part; 2] = [Part::Train, Part::Test];
}

liquids_scene::cli_names!(Part, "part", { Train => "train", Test => "test" });

/// The experiments of the paper (spec section 6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Experiment {
    /// Fixed-view detection.
    E1,
    /// Multi-view detection.
    E2,
    /// Fixed-view tracking.
    E3,
    /// Detection and tracking from raw input.
    E4,
}

impl Experiment {
    /// All four.
    pub const ALL: [Experiment; 4] = [
        Experiment::E1,
        Experiment::E2,
        Experiment::E3,
        Experiment::E4,
    ];
}

liquids_scene::cli_names!(Experiment, "experiment", { E1 => "e1", E2 => "e2", E3 => "e3", E4 => "e4" });

/// A sequence's part in each experiment (absent: not used).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Splits {
    /// E1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub e1: Option<Part>,
    /// E2.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub e2: Option<Part>,
    /// E3.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub e3: Option<Part>,
    /// E4.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub e4: Option<Part>,
}

impl Splits {
    /// The part in experiment `e`.
    pub fn get(&self, e: Experiment) -> Option<Part> {
        match e {
            Experiment::E1 => self.e1,
            Experiment::E2 => self.e2,
            Experiment::E3 => self.e3,
            Experiment::E4 => self.e4,
        }
    }
}

/// One sequence: a simulation rendered with one choice of every variable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceEntry {
    /// Sequence id (`s000042`), also its directory name under `sequences/`.
    pub id: String,
    /// Simulation id.
    pub sim: String,
    /// Camera view.
    pub view: View,
    /// Built-in background (a number: procedural video; a name: photographic).
    pub background: Builtin,
    /// Built-in panorama (a number: procedural room; a name: real panorama).
    pub env: Builtin,
    /// Cup texture.
    pub cup_texture: usize,
    /// Bowl texture.
    pub bowl_texture: usize,
    /// Index of refraction.
    pub ior: f32,
    /// Reflectivity.
    pub reflectivity: f32,
    /// Liquid rendered (false: a negative sequence).
    pub liquid: bool,
    /// The camera moved off the view's pose ([`crate::randomise`]; absent: not moved).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_jitter: Option<liquids_render::camera::CameraJitter>,
    /// The panorama's turn about the vertical (radians; absent: not turned).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_yaw_rad: Option<f32>,
    /// The panorama's exposure (stops; absent: the default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_exposure_ev: Option<f32>,
    /// The liquid's tint (absent: clear water).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub liquid_tint: Option<liquids_render::trace::Tint>,
    /// Its part in each experiment.
    pub splits: Splits,
}

impl SequenceEntry {
    /// The render configuration of this sequence in a dataset of `cfg`.
    pub fn render_config(&self, cfg: &DatasetConfig) -> RenderConfig {
        RenderConfig {
            view: self.view,
            background: self.background.into(),
            env: self.env.into(),
            cup_texture: self.cup_texture,
            bowl_texture: self.bowl_texture,
            ior: self.ior,
            reflectivity: self.reflectivity,
            liquid: self.liquid,
            width: cfg.width,
            height: cfg.height,
            frames: Some(cfg.frames),
            spp: cfg.spp,
            camera_jitter: self.camera_jitter,
            env_yaw_rad: self.env_yaw_rad,
            env_exposure_ev: self.env_exposure_ev,
            liquid_tint: self.liquid_tint,
            ..RenderConfig::default()
        }
    }

    /// Whether the id is a plain directory name (no separators, no `..`).
    pub fn id_is_safe(&self) -> bool {
        is_safe_name(&self.id) && is_safe_name(&self.sim)
    }
}

/// A name usable as one path component inside the dataset.
pub fn is_safe_name(s: &str) -> bool {
    !s.is_empty()
        && s != "."
        && s != ".."
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
}

pub use crate::seed::derive_seed;

fn pick<T: Copy>(rng: &mut ChaCha8Rng, v: &[T]) -> T {
    v[rng.random_range(0..v.len() as u32) as usize]
}

fn is_fixed_view(v: &View) -> bool {
    v.elevation == Elevation::Level && matches!(v.azimuth, Azimuth::N | Azimuth::S)
}

/// Plans the dataset of `cfg`: the same configuration always gives the same plan.
pub fn plan(cfg: &DatasetConfig) -> Result<DatasetJson> {
    let r: Resolved = cfg.resolve()?;
    let sims: Vec<SimEntry> = r
        .scenes
        .iter()
        .enumerate()
        .map(|(j, &scene)| {
            let mut c = SimConfig::new(scene, r.preset);
            c.seconds = cfg.sim_seconds;
            if let Some(h) = cfg.sim_spacing {
                c.solver.spacing = h;
            }
            c.seed = derive_seed(cfg.seed, 1_000_000 + j as u64) % (1 << 32);
            SimEntry {
                id: scene.id(),
                config: c,
            }
        })
        .collect();
    // Whole simulations are held out: the ones with the smallest hash of (seed, id).
    let n_test = if sims.len() < 2 {
        0
    } else {
        ((cfg.test_share * sims.len() as f64).round() as usize)
            .clamp(usize::from(cfg.test_share > 0.0), sims.len() - 1)
    };
    let mut order: Vec<(u64, &str)> = sims
        .iter()
        .map(|s| (derive_seed(cfg.seed, fnv(&s.id)), s.id.as_str()))
        .collect();
    order.sort();
    let mut test_sims: Vec<String> = order[..n_test]
        .iter()
        .map(|(_, id)| id.to_string())
        .collect();
    test_sims.sort();
    let g = &r.grid;
    let sequences = (0..cfg.sequences)
        .map(|k| {
            let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(cfg.seed, k as u64));
            let sim = &sims[k % sims.len()];
            let view = pick(&mut rng, &r.views);
            let background = pick(&mut rng, &g.backgrounds);
            let env = if g.envs.is_empty() {
                background
            } else {
                pick(&mut rng, &g.envs)
            };
            // A photographic background comes with its own panorama (backdrop and
            // reflections agree).
            let env = match background {
                Builtin::Photo(_) => background,
                Builtin::Procedural(_) => env,
            };
            let cup_texture = pick(&mut rng, &g.cup_textures);
            let bowl_texture = pick(&mut rng, &g.bowl_textures);
            let ior = pick(&mut rng, &g.iors);
            let reflectivity = pick(&mut rng, &g.reflectivities);
            let liquid = rng.random::<f64>() >= cfg.negative_share;
            let test = test_sims.contains(&sim.id);
            let part = if test { Part::Test } else { Part::Train };
            let fixed = is_fixed_view(&view).then_some(part);
            let drawn = cfg.randomise.draw(cfg.seed, k as u64);
            let e2 = match (test, view.distance) {
                (true, Distance::Mid) => Some(Part::Test),
                (false, Distance::Near | Distance::Far) => Some(Part::Train),
                _ => None,
            };
            SequenceEntry {
                id: format!("s{k:06}"),
                sim: sim.id.clone(),
                view,
                background,
                env,
                cup_texture,
                bowl_texture,
                ior,
                reflectivity,
                liquid,
                camera_jitter: drawn.camera,
                env_yaw_rad: drawn.env_yaw_rad,
                env_exposure_ev: drawn.env_exposure_ev,
                liquid_tint: drawn.liquid_tint,
                splits: Splits {
                    e1: fixed,
                    e2,
                    e3: fixed,
                    e4: fixed,
                },
            }
        })
        .collect();
    Ok(DatasetJson {
        format: FORMAT.into(),
        code_version: crate::CODE_VERSION.into(),
        config: cfg.clone(),
        grid_size: r.grid_size(),
        fps: 30.0,
        sims,
        sequences,
        test_sims,
        splits_note: "Test sets hold out whole simulations (listed in test_sims): no simulation \
                      has sequences in both the training and the test part of any experiment. \
                      E1, E3, E4: fixed view (elevation level, azimuth n or s). E2: all views, \
                      distances near and far for training, mid for testing."
            .into(),
    })
}

fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Reads and checks `DATASET/dataset.json`.
pub fn read_dataset_json(root: &std::path::Path) -> Result<DatasetJson> {
    let path = crate::dataset_dir::DatasetDir::new(root).dataset_json();
    let text = std::fs::read_to_string(&path).map_err(crate::io_err(&path))?;
    let d: DatasetJson = serde_json::from_str(&text).map_err(|e| Error::Format {
        path: path.clone(),
        what: e.to_string(),
    })?;
    if d.format != FORMAT {
        return Err(Error::Format {
            path,
            what: format!("format '{}' is not {FORMAT}", d.format),
        });
    }
    for s in &d.sequences {
        if !s.id_is_safe() {
            return Err(Error::Format {
                path,
                what: format!(
                    "sequence '{}' (simulation '{}') is not a plain name inside the dataset",
                    s.id, s.sim
                ),
            });
        }
        if !d.sims.iter().any(|m| m.id == s.sim) {
            return Err(Error::Format {
                path,
                what: format!(
                    "sequence {} refers to simulation '{}', which is not listed",
                    s.id, s.sim
                ),
            });
        }
    }
    for m in &d.sims {
        if !is_safe_name(&m.id) {
            return Err(Error::Format {
                path,
                what: format!(
                    "simulation '{}' is not a plain name inside the dataset",
                    m.id
                ),
            });
        }
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_is_a_function_of_the_configuration() {
        let cfg = DatasetConfig::preset("paper").unwrap();
        let a = plan(&cfg).unwrap();
        let b = plan(&cfg).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.sequences.len(), 10_122);
        let mut other = cfg.clone();
        other.seed = 1;
        assert_ne!(plan(&other).unwrap().sequences[0], a.sequences[0]);
        // Negatives are about the configured share.
        let neg = a.sequences.iter().filter(|s| !s.liquid).count() as f64 / 10_122.0;
        assert!((neg - 0.1).abs() < 0.02, "{neg}");
        // Photographic backgrounds bring their own panorama; videos draw a real one; all 16
        // backgrounds and 8 panoramas occur.
        let mut backgrounds = std::collections::BTreeSet::new();
        let mut envs = std::collections::BTreeSet::new();
        for s in &a.sequences {
            match s.background {
                Builtin::Photo(_) => assert_eq!(s.env, s.background, "{}", s.id),
                Builtin::Procedural(_) => {
                    assert!(matches!(s.env, Builtin::Photo(_)), "{}", s.id)
                }
            }
            backgrounds.insert(s.background);
            envs.insert(s.env);
        }
        assert_eq!((backgrounds.len(), envs.len()), (16, 8));
        // Older plans, with numbers, still read.
        let old = r#"{"id":"s000001","sim":"x","view":"s-level-mid","background":3,"env":5,
            "cup_texture":0,"bowl_texture":0,"ior":1.33,"reflectivity":0.2,"liquid":true,
            "splits":{}}"#;
        let e: SequenceEntry = serde_json::from_str(old).unwrap();
        assert_eq!(
            (e.background, e.env),
            (Builtin::Procedural(3), Builtin::Procedural(5))
        );
    }

    #[test]
    fn test_sets_hold_out_whole_simulations() {
        let d = plan(&DatasetConfig::preset("paper").unwrap()).unwrap();
        assert_eq!(d.test_sims.len(), 16);
        for e in Experiment::ALL {
            let train: std::collections::HashSet<&str> = d
                .sequences
                .iter()
                .filter(|s| s.splits.get(e) == Some(Part::Train))
                .map(|s| s.sim.as_str())
                .collect();
            let test: std::collections::HashSet<&str> = d
                .sequences
                .iter()
                .filter(|s| s.splits.get(e) == Some(Part::Test))
                .map(|s| s.sim.as_str())
                .collect();
            assert!(!train.is_empty() && !test.is_empty(), "{e}");
            assert!(train.is_disjoint(&test), "{e}");
        }
        for s in &d.sequences {
            if s.splits.e1.is_some() {
                assert!(is_fixed_view(&s.view));
            }
            match s.splits.e2 {
                Some(Part::Test) => assert_eq!(s.view.distance, Distance::Mid),
                Some(Part::Train) => assert_ne!(s.view.distance, Distance::Mid),
                None => {}
            }
        }
    }

    #[test]
    fn randomisation_adds_its_draws_and_leaves_every_grid_draw_and_the_plain_bytes_alone() {
        let plain = DatasetConfig::preset("standard").unwrap();
        let a = plan(&plain).unwrap();
        let text = serde_json::to_string(&a).unwrap();
        for key in [
            "randomise",
            "camera_jitter",
            "env_yaw_rad",
            "env_exposure_ev",
            "liquid_tint",
        ] {
            assert!(
                !text.contains(key),
                "a plan without randomisation writes {key}"
            );
        }
        let mut cfg = plain.clone();
        cfg.randomise = crate::randomise::Randomise {
            camera_offset_m: 0.03,
            camera_angle_deg: 5.0,
            focal_range: 0.1,
            env_yaw: true,
            exposure_range_ev: 0.0,
            tint_share: 0.0,
            turbidity_max_per_m: 0.0,
        };
        let b = plan(&cfg).unwrap();
        for (k, (x, y)) in a.sequences.iter().zip(&b.sequences).enumerate() {
            let drawn = cfg.randomise.draw(cfg.seed, k as u64);
            assert_eq!(
                (y.camera_jitter, y.env_yaw_rad, y.env_exposure_ev),
                (drawn.camera, drawn.env_yaw_rad, None)
            );
            assert_eq!(
                &SequenceEntry {
                    camera_jitter: None,
                    env_yaw_rad: None,
                    ..y.clone()
                },
                x
            );
            let r = y.render_config(&cfg);
            assert_eq!(
                (r.camera_jitter, r.env_yaw_rad),
                (y.camera_jitter, y.env_yaw_rad)
            );
        }
        let back: DatasetJson = serde_json::from_str(&serde_json::to_string(&b).unwrap()).unwrap();
        assert_eq!(back, b);
    }

    #[test]
    fn unsafe_names_are_recognised() {
        for bad in ["", "..", "../x", "a/b", "a\\b"] {
            assert!(!is_safe_name(bad), "{bad}");
        }
        assert!(is_safe_name("s000001") && is_safe_name("cup-bowl-60-slow"));
    }
}
