//! Generating a dataset: simulations first, then renders; sharded across processes or
//! machines; resumable.
//!
//! Shard `K/N` (0-based `K`) takes simulations `j` and sequences `k` with `j % N == K` and
//! `k % N == K`. Every output is a pure function of the dataset configuration, so shards,
//! reruns and machines make the same bytes, and the merged shards equal one unsharded run.
//! Simulations and sequences are assembled under temporary names and renamed when complete,
//! so a killed run leaves only partial directories, which a rerun redoes; complete ones are
//! skipped.

use std::path::Path;

use liquids_sim::scripted;
use serde::{Deserialize, Serialize};

use crate::config::DatasetConfig;
use crate::dataset_dir::DatasetDir;
use crate::plan::{plan, DatasetJson};
use crate::{io_err, Error, Result};

/// A slice of the work: shard `index` of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based index, `< count`.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// The whole dataset.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `K/N` with `0 <= K < N`.
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = |why: &str| Error::BadValue {
            name: "shard",
            value: s.to_string(),
            why: why.to_string(),
        };
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| bad("expected K/N, e.g. 0/4 (K counts from 0)"))?;
        let index: usize = k
            .trim()
            .parse()
            .map_err(|_| bad("expected K/N with whole numbers"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| bad("expected K/N with whole numbers"))?;
        if count == 0 || index >= count {
            return Err(bad("K must be in 0..N-1 and N at least 1"));
        }
        Ok(Shard { index, count })
    }

    /// The shard from the environment of a cluster job: Slurm arrays
    /// (`SLURM_ARRAY_TASK_ID` minus `SLURM_ARRAY_TASK_MIN`, of `SLURM_ARRAY_TASK_COUNT`) or a
    /// Kubernetes Indexed Job (`JOB_COMPLETION_INDEX` of `LIQUIDS_SHARDS`, the job's
    /// completions, which Kubernetes does not export).
    pub fn from_env(get: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>> {
        let num = |name: &str| -> Result<Option<usize>> {
            match get(name) {
                None => Ok(None),
                Some(v) => v.trim().parse().map(Some).map_err(|_| Error::BadValue {
                    name: "shard",
                    value: format!("{name}={v}"),
                    why: "not a whole number".into(),
                }),
            }
        };
        if let (Some(id), Some(count)) =
            (num("SLURM_ARRAY_TASK_ID")?, num("SLURM_ARRAY_TASK_COUNT")?)
        {
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            return Shard::parse(&format!("{}/{count}", id.saturating_sub(min))).map(Some);
        }
        if let Some(id) = num("JOB_COMPLETION_INDEX")? {
            let Some(count) = num("LIQUIDS_SHARDS")? else {
                return Err(Error::BadValue {
                    name: "shard",
                    value: format!("JOB_COMPLETION_INDEX={id}"),
                    why: "set LIQUIDS_SHARDS to the Indexed Job's completions".into(),
                });
            };
            return Shard::parse(&format!("{id}/{count}")).map(Some);
        }
        Ok(None)
    }

    fn owns(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Simulations only.
    Sims,
    /// Renders only (their simulations must be complete).
    Renders,
    /// Both, simulations first.
    All,
}

impl Phase {
    /// All three.
    pub const ALL: [Phase; 3] = [Phase::Sims, Phase::Renders, Phase::All];
}

liquids_scene::cli_names!(Phase, "phase", { Sims => "sims", Renders => "renders", All => "all" });

/// Progress events.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// The amount of work of this run, in frames (simulated plus rendered).
    Total(u64),
    /// Work started on an item.
    Item(String),
    /// Frames done since the last event.
    Frames(u64),
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Simulations run.
    pub sims_done: usize,
    /// Simulations already complete.
    pub sims_skipped: usize,
    /// Sequences rendered.
    pub sequences_done: usize,
    /// Sequences already complete.
    pub sequences_skipped: usize,
    /// Sequences of this shard whose simulation is not complete (another shard's, in
    /// `--phase all`); rerun with `--phase renders` once all simulations are done.
    pub sequences_waiting: Vec<String>,
    /// Frames rendered.
    pub frames_rendered: u64,
    /// Wall time (s).
    pub seconds: f64,
}

/// Writes `dataset.json` (atomically; the same bytes from every shard), refusing a directory
/// that holds a different dataset.
pub fn write_dataset_json(root: &Path, d: &DatasetJson) -> Result<()> {
    let path = DatasetDir::new(root).dataset_json();
    let text = serde_json::to_string_pretty(d).map_err(|e| Error::Format {
        path: path.clone(),
        what: e.to_string(),
    })?;
    if let Ok(old) = std::fs::read_to_string(&path) {
        if old == text {
            return Ok(());
        }
        if serde_json::from_str::<DatasetJson>(&old).is_ok_and(|o| o.config != d.config) {
            return Err(Error::OutputExists(root.to_path_buf()));
        }
    }
    write_atomic(&path, text.as_bytes())
}

/// Writes `bytes` to `path` under a temporary name unique to this process (shards may write
/// at the same moment), then renames it; creates the parent directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(liquids_sim::files::write_atomic(path, bytes)?)
}

/// Generates this shard's part of the dataset of `cfg` into `root`.
pub fn generate(
    cfg: &DatasetConfig,
    root: &Path,
    shard: Shard,
    phase: Phase,
    progress: &mut dyn FnMut(Event),
) -> Result<Summary> {
    let start = std::time::Instant::now();
    let d = plan(cfg)?;
    write_dataset_json(root, &d)?;
    for sub in [DatasetDir::SIMS, DatasetDir::SEQUENCES] {
        let p = root.join(sub);
        std::fs::create_dir_all(&p).map_err(io_err(&p))?;
    }
    let sims: Vec<_> = d
        .sims
        .iter()
        .enumerate()
        .filter(|(j, _)| shard.owns(*j))
        .map(|(_, s)| s)
        .collect();
    let seqs: Vec<_> = d
        .sequences
        .iter()
        .enumerate()
        .filter(|(k, _)| shard.owns(*k))
        .map(|(_, s)| s)
        .collect();
    let seq_frames = (cfg.frames[1] - cfg.frames[0]) as u64;
    let mut total = 0u64;
    if phase != Phase::Renders {
        total += sims.iter().map(|s| s.config.frames() as u64).sum::<u64>();
    }
    if phase != Phase::Sims {
        total += seqs.len() as u64 * seq_frames;
    }
    progress(Event::Total(total));
    let mut summary = Summary::default();
    if phase != Phase::Renders {
        for s in &sims {
            let dir = DatasetDir::new(root).sim(&s.id);
            let frames = s.config.frames() as u64;
            if liquids_sim::sim_dir::is_done(&dir, &s.config).map_err(|source| Error::Sim {
                path: dir.clone(),
                source,
            })? {
                summary.sims_skipped += 1;
                progress(Event::Frames(frames));
                continue;
            }
            progress(Event::Item(format!("simulating {}", s.id)));
            let mut last = 0u64;
            scripted::simulate(&s.config, &dir, &mut |p| {
                if let scripted::Progress::Frame { done, .. } = p {
                    progress(Event::Frames(done as u64 - last));
                    last = done as u64;
                }
            })
            .map_err(|source| Error::Sim {
                path: dir.clone(),
                source,
            })?;
            progress(Event::Frames(frames.saturating_sub(last)));
            summary.sims_done += 1;
        }
    }
    if phase != Phase::Sims {
        for s in &seqs {
            let sim = d
                .sims
                .iter()
                .find(|m| m.id == s.sim)
                .ok_or_else(|| Error::Format {
                    path: DatasetDir::new(root).dataset_json(),
                    what: format!("sequence {} refers to unknown simulation {}", s.id, s.sim),
                })?;
            let sdir = DatasetDir::new(root).sim(&sim.id);
            let ready = liquids_sim::sim_dir::is_done(&sdir, &sim.config).unwrap_or(false);
            if !ready {
                summary.sequences_waiting.push(s.id.clone());
                progress(Event::Frames(seq_frames));
                continue;
            }
            progress(Event::Item(format!("rendering {} ({})", s.id, s.sim)));
            let out = DatasetDir::new(root).sequence(&s.id);
            let mut last = 0u64;
            let rep = liquids_render::render_sequence(
                &sdir,
                &out,
                &s.render_config(cfg),
                &mut |done, _| {
                    progress(Event::Frames(done as u64 - last));
                    last = done as u64;
                },
            )?;
            progress(Event::Frames(seq_frames.saturating_sub(last)));
            if rep.skipped {
                summary.sequences_skipped += 1;
            } else {
                summary.sequences_done += 1;
                summary.frames_rendered += seq_frames;
            }
        }
    }
    summary.seconds = start.elapsed().as_secs_f64();
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_bad_ones_are_named() {
        assert_eq!(Shard::parse("2/4").unwrap(), Shard { index: 2, count: 4 });
        for bad in ["3/2", "4/4", "1/0", "x/2", "2"] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn shards_come_from_slurm_or_kubernetes() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(
            Shard::from_env(env(&[
                ("SLURM_ARRAY_TASK_ID", "5"),
                ("SLURM_ARRAY_TASK_COUNT", "8"),
                ("SLURM_ARRAY_TASK_MIN", "1")
            ]))
            .unwrap(),
            Some(Shard { index: 4, count: 8 })
        );
        assert_eq!(
            Shard::from_env(env(&[
                ("JOB_COMPLETION_INDEX", "3"),
                ("LIQUIDS_SHARDS", "10")
            ]))
            .unwrap(),
            Some(Shard {
                index: 3,
                count: 10
            })
        );
        assert!(Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "3")])).is_err());
        assert_eq!(Shard::from_env(env(&[])).unwrap(), None);
    }

    #[test]
    fn every_item_belongs_to_exactly_one_shard() {
        for n in 1..6 {
            for i in 0..40 {
                assert_eq!(
                    (0..n)
                        .filter(|&k| Shard { index: k, count: n }.owns(i))
                        .count(),
                    1
                );
            }
        }
    }
}
