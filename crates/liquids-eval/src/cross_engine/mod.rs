//! The cross-engine benchmark: held-out pours simulated and rendered by engines nobody here
//! wrote, scored like our own test sets.
//!
//! The scenes are held-out sequences of a dataset (E1 test sequences with liquid, from its
//! test simulations, spread over them). Each is made four ways, a 2x2 of solver x renderer:
//!
//! | cell | solver | renderer |
//! |---|---|---|
//! | `ours-ours` | ours (the dataset's simulation) | ours |
//! | `ours-mitsuba` | ours | Mitsuba 3's path tracer, on the scene we export |
//! | `sph-ours` | SPlisHSPlasH (DFSPH), the containers moved as kinematic boundaries | ours |
//! | `sph-mitsuba` | SPlisHSPlasH | Mitsuba 3 |
//!
//! Labels are always ours, of the geometry the frame shows (the renderer's label pass of
//! that simulation, so they are exact for either renderer). Each cell is a dataset directory
//! that `liquids eval --dataset`, `liquids predict` and the Python readers take like any
//! other:
//!
//! ```text
//! DIR/config.json            the resolved configuration
//! DIR/scenes.json            the sequences chosen, with their simulations
//! DIR/foreign/<sim>/request  what SPlisHSPlasH is asked (liquids_sim::foreign)
//! DIR/foreign/<sim>/solver   what it wrote back (ply/, solver.json)
//! DIR/foreign/<seq>-<cell>/  exported scenes and Mitsuba's frames (kept for resuming)
//! DIR/cells/<cell>/          dataset.json, sequences/<id>/ (rgb/, labels/, depth/, meta.json;
//!                            rgb-engine.json where Mitsuba made the colour), sims/<id>/ (sph)
//! DIR/eval/<cell>/<network>/ each network's evaluation (summary.json, sequences.json, ...;
//!                            network.json: the weights scored, by SHA-256)
//! DIR/results.json           the table: best F1 at slack 2 with 95 % intervals per network
//!                            and cell, ratios to ours-ours, paired differences
//! DIR/grid-<task>.png        per cell, frames with the heatmap of each network of the task
//! DIR/REPORT.md              the same for people
//! ```
//!
//! Every stage is skipped when its output is there, so an interrupted run resumes. The
//! peers run as child processes of the Python given (`bench/peer/cross-engine/setup.sh`
//! installs them); they are never a dependency of the product.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use burn::tensor::Device;
use liquids_data::plan::{read_dataset_json, Splits};
use liquids_data::{DatasetDir, DatasetJson, Experiment, Part, SequenceEntry};
use liquids_nets::run_dir::{InitRecord, RunDir};
use liquids_render::sequence_dir::{frame_file, SequenceDir};
use liquids_sim::foreign::{self, ForeignSettings};

use crate::evaluation::{evaluate_into, read_sequences};
use crate::grid::read_selection;
use crate::metric::Accumulator;
use crate::qualitative::QualitativeOptions;
use crate::visual::VideoEncoder;
use crate::{write_atomic, write_json, Error, Result};

mod config;
mod report;
mod results;

pub use config::{Cell, CrossEngineConfig, Network, Progress, CELLS, NETWORK_FILE, SLACK};
pub use report::report;
use report::write_grids;
use results::tabulate;
pub use results::{CellInfo, CellScore, ForeignPour, Margin, NetworkResult, Results};

/// Checks that `python` has both peers, before anything is written; the error says how to
/// install them.
pub fn check_peers(python: &Path, peers: &Path) -> Result<()> {
    for script in ["splishsplash_pour.py", "mitsuba_sequence.py"] {
        if !peers.join(script).is_file() {
            return Err(Error::File {
                path: peers.join(script),
                what: "missing: --peers must name bench/peer/cross-engine of the repository".into(),
            });
        }
    }
    let out = Command::new(python)
        .args([
            "-c",
            "import mitsuba, importlib.util as u; assert u.find_spec('pysplishsplash'), 'pysplishsplash'",
        ])
        .output();
    let why = match out {
        Ok(o) if o.status.success() => return Ok(()),
        Ok(o) => String::from_utf8_lossy(&o.stderr)
            .lines()
            .last()
            .unwrap_or("")
            .to_string(),
        Err(e) => e.to_string(),
    };
    Err(Error::File {
        path: python.to_path_buf(),
        what: format!(
            "cannot import the peers mitsuba and pysplishsplash ({why}); install them with \
             `bash {}/setup.sh` (a venv with `pip install mitsuba pysplishsplash numpy`) and \
             give its python with --python",
            peers.display()
        ),
    })
}

/// The held-out sequences: E1 test sequences with liquid from the dataset's test
/// simulations, taken round-robin over those simulations in id order (each one's sequences
/// in id order), `n` of them.
pub fn choose(d: &DatasetJson, n: usize) -> Vec<SequenceEntry> {
    let mut sims: Vec<&str> = d.test_sims.iter().map(String::as_str).collect();
    sims.sort();
    let mut per: Vec<Vec<&SequenceEntry>> = sims
        .iter()
        .map(|s| {
            let mut v: Vec<&SequenceEntry> = d
                .sequences
                .iter()
                .filter(|q| q.sim == *s && q.liquid && q.splits.e1 == Some(Part::Test))
                .collect();
            v.sort_by(|a, b| a.id.cmp(&b.id));
            v
        })
        .collect();
    let mut out = Vec::new();
    let mut round = 0;
    while out.len() < n && per.iter().any(|v| round < v.len()) {
        for v in per.iter_mut() {
            if out.len() < n && round < v.len() {
                out.push(v[round].clone());
            }
        }
        round += 1;
    }
    out.sort_by(|a, b| a.id.cmp(&b.id));
    out
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn run_peer(python: &Path, script: &Path, args: &[&Path], extra: &[String]) -> Result<()> {
    let mut cmd = Command::new(python);
    cmd.arg(script).args(args).args(extra);
    let status = cmd.status().map_err(io(python))?;
    if !status.success() {
        return Err(Error::File {
            path: script.to_path_buf(),
            what: format!("the peer failed ({status}): {cmd:?}"),
        });
    }
    Ok(())
}

/// Runs the benchmark into `out`. Returns the results, also written to `out/results.json`.
pub fn run(
    cfg: &CrossEngineConfig,
    out: &Path,
    device: &Device,
    progress: &mut dyn FnMut(Progress),
) -> Result<Results> {
    let started = Instant::now();
    check_peers(&cfg.python, &cfg.peers)?;
    if cfg.networks.is_empty() {
        return Err(Error::File {
            path: out.to_path_buf(),
            what: "no networks to score".into(),
        });
    }
    let mut nets = Vec::new();
    for n in &cfg.networks {
        let task = RunDir::new(&n.run).config()?.task;
        let ckpt = RunDir::new(&n.run).latest_weights()?;
        nets.push((n, task, ckpt));
    }
    let d = read_dataset_json(&cfg.dataset)?;
    let chosen = choose(&d, cfg.sequences);
    if chosen.is_empty() {
        return Err(Error::File {
            path: DatasetDir::new(&cfg.dataset).dataset_json(),
            what: "no E1 test sequence with liquid: the benchmark needs held-out scenes".into(),
        });
    }
    refuse_other_scenes(cfg, out)?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    write_json(&out.join("config.json"), cfg)?;
    write_json(&out.join("scenes.json"), &chosen)?;
    let mut sims: Vec<String> = chosen.iter().map(|s| s.sim.clone()).collect();
    sims.sort();
    sims.dedup();

    // The foreign solver's pours, one per simulation, over the frames the sequences need.
    let end = d.config.frames[1];
    let mut pours = Vec::new();
    for sim in &sims {
        let entry = d
            .sims
            .iter()
            .find(|s| &s.id == sim)
            .ok_or_else(|| Error::File {
                path: DatasetDir::new(&cfg.dataset).dataset_json(),
                what: format!("unknown simulation {sim}"),
            })?;
        let base = out.join("foreign").join(sim);
        let (request, solver) = (base.join("request"), base.join("solver"));
        let imported = DatasetDir::new(out.join("cells").join("sph-ours")).sim(sim);
        if !imported.join("sim.json").is_file() {
            if !solver.join(foreign::SOLVER_FILE).is_file() {
                progress(Progress::Stage(format!(
                    "{sim}: SPlisHSPlasH pour, {end} frames"
                )));
                let settings = cfg
                    .solver
                    .clone()
                    .unwrap_or_else(|| ForeignSettings::water(&entry.config));
                foreign::write_request(&entry.config, end, &settings, &request)
                    .map_err(|e| sim_err(&request, e))?;
                run_peer(
                    &cfg.python,
                    &cfg.peers.join("splishsplash_pour.py"),
                    &[&request, &solver],
                    &["--threads".into(), cfg.solver_threads.to_string()],
                )?;
            }
            progress(Progress::Stage(format!("{sim}: importing the pour")));
            foreign::import(&entry.config, &request, &solver, &imported)
                .map_err(|e| sim_err(&imported, e))?;
        }
        let theirs =
            liquids_sim::sim_dir::read_meta(&imported).map_err(|e| sim_err(&imported, e))?;
        let ours_dir = DatasetDir::new(&cfg.dataset).sim(sim);
        let ours_end =
            liquids_sim::volumes::read_or_measure(&ours_dir).map_err(|e| sim_err(&ours_dir, e))?;
        // Ours over the same frames as theirs: the fractions at their last frame.
        let at = |rows: &[liquids_sim::volumes::FrameVolumes], k: usize| {
            rows.get(k.min(rows.len().saturating_sub(1))).map(|r| {
                let all = r.source_ml + r.target_ml + r.table_ml + r.elsewhere_ml;
                (r.target_ml / all.max(1e-12), r.source_ml / all.max(1e-12))
            })
        };
        let theirs_rows =
            liquids_sim::volumes::read(&imported).map_err(|e| sim_err(&imported, e))?;
        let last = theirs_rows.len().saturating_sub(1);
        let (ot, os) = at(&ours_end, last).unwrap_or((0.0, 0.0));
        let (tt, ts) = at(&theirs_rows, last).unwrap_or((0.0, 0.0));
        pours.push(ForeignPour {
            sim: sim.clone(),
            particles: theirs.quality.particles,
            in_target: [ot, tt],
            in_source: [os, ts],
            leaked_particles: theirs.quality.leaks.particles_ever_inside,
            wall_time_s: theirs.quality.wall_time_s,
        });
    }

    // The four cells.
    for cell in CELLS {
        let root = out.join("cells").join(cell.name);
        for s in &chosen {
            let seq = DatasetDir::new(&root).sequence(&s.id);
            if SequenceDir::new(&seq).meta().is_file() {
                continue;
            }
            let sim = if cell.foreign_solver {
                DatasetDir::new(out.join("cells").join("sph-ours")).sim(&s.sim)
            } else {
                DatasetDir::new(&cfg.dataset).sim(&s.sim)
            };
            let rcfg = s.render_config(&d.config);
            if !cell.foreign_renderer {
                progress(Progress::Stage(format!(
                    "{}: {} (our renderer)",
                    cell.name, s.id
                )));
                liquids_render::render_sequence(&sim, &seq, &rcfg, &mut |_, _| {})?;
                continue;
            }
            // Mitsuba's colour over our labels of the same frames.
            let ours_cell = if cell.foreign_solver {
                "sph-ours"
            } else {
                "ours-ours"
            };
            let labelled = DatasetDir::new(out.join("cells").join(ours_cell)).sequence(&s.id);
            let work = out.join("foreign").join(format!("{}-{}", s.id, cell.name));
            let (scenes, rgb) = (work.join("scenes"), work.join("rgb"));
            if !rgb.join("mitsuba.json").is_file() {
                progress(Progress::Stage(format!(
                    "{}: {} (Mitsuba 3, {} spp)",
                    cell.name, s.id, cfg.spp
                )));
                if !scenes.join("done").is_file() {
                    liquids_render::sequence::export_sequence(&sim, &rcfg, &scenes)?;
                    write_atomic(&scenes.join("done"), b"")?;
                }
                let seed = cfg.seed.wrapping_add(seq_number(&s.id));
                run_peer(
                    &cfg.python,
                    &cfg.peers.join("mitsuba_sequence.py"),
                    &[&scenes, &rgb],
                    &[
                        "--spp".into(),
                        cfg.spp.to_string(),
                        "--seed".into(),
                        seed.to_string(),
                    ],
                )?;
            }
            assemble(&labelled, &rgb, &seq)?;
        }
        write_cell_dataset(&d, &chosen, &sims, cell, &root, out)?;
    }

    // Every network in every cell.
    let mut per: Vec<Vec<Vec<(String, Accumulator)>>> = Vec::new();
    for (n, task, ckpt) in &nets {
        let net = liquids_nets::checkpoint::load(ckpt, None, None, device)?;
        // An evaluation is kept only while the run still holds the weights it scored.
        let weights = InitRecord::of(&n.run)?;
        let mut cells = Vec::new();
        for cell in CELLS {
            let dir = out.join("eval").join(cell.name).join(&n.name);
            let scored = std::fs::read_to_string(dir.join(NETWORK_FILE))
                .ok()
                .and_then(|t| serde_json::from_str::<InitRecord>(&t).ok());
            let seqs = match (read_sequences(&dir), read_selection(&dir)) {
                (Some(s), Some(_))
                    if dir.join(crate::score::SUMMARY).is_file()
                        && scored.as_ref() == Some(&weights) =>
                {
                    s
                }
                _ => {
                    progress(Progress::Stage(format!(
                        "scoring {} on {}",
                        n.name, cell.name
                    )));
                    let title = crate::qualitative::display_name(net.config().kind);
                    let seqs = evaluate_into(
                        &net,
                        &out.join("cells").join(cell.name),
                        Experiment::E1,
                        *task,
                        &crate::metric::DEFAULT_SLACKS,
                        &dir,
                        QualitativeOptions::new(Some(0), title),
                        VideoEncoder::default(),
                        device,
                    )?
                    .per_sequence;
                    write_json(&dir.join(NETWORK_FILE), &weights)?;
                    seqs
                }
            };
            cells.push(seqs);
        }
        per.push(cells);
    }

    let mut results = tabulate(cfg, &chosen, &nets, &per, pours, started)?;
    results.grids = write_grids(out, &nets)?;
    write_json(&out.join("results.json"), &results)?;
    write_atomic(&out.join("REPORT.md"), report(&results).as_bytes())?;
    Ok(results)
}

/// Refuses `out` when it holds a benchmark whose cells were made otherwise (another dataset,
/// number of sequences, Mitsuba spp or seed, or solver settings): its cached cells would be
/// scored as if they were this configuration's. Networks and resamples may change.
fn refuse_other_scenes(cfg: &CrossEngineConfig, out: &Path) -> Result<()> {
    let path = out.join("config.json");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(());
    };
    let old: CrossEngineConfig = serde_json::from_str(&text).map_err(|e| Error::File {
        path: path.clone(),
        what: e.to_string(),
    })?;
    let key = |c: &CrossEngineConfig| {
        (
            c.dataset.clone(),
            c.sequences,
            c.spp,
            c.seed,
            c.solver.clone(),
        )
    };
    if key(&old) != key(cfg) {
        return Err(Error::File {
            path,
            what: "holds a benchmark of other scenes (dataset, sequences, spp, seed or solver \
                   differ); choose another --out"
                .into(),
        });
    }
    Ok(())
}

fn sim_err(path: &Path, e: liquids_sim::Error) -> Error {
    Error::File {
        path: path.to_path_buf(),
        what: e.to_string(),
    }
}

/// A number from a sequence id's digits, to seed its Mitsuba palette and sampler.
fn seq_number(id: &str) -> u64 {
    id.bytes().filter(u8::is_ascii_digit).fold(0u64, |a, b| {
        a.wrapping_mul(10).wrapping_add((b - b'0') as u64)
    })
}

/// Assembles the sequence directory `seq` from `labelled` (our render of the same
/// simulation: its labels, depth and meta.json) and Mitsuba's frames in `rgb`, staged.
fn assemble(labelled: &Path, rgb: &Path, seq: &Path) -> Result<()> {
    let staged = liquids_sim::files::Staged::begin(seq)?;
    let fill = || -> Result<()> {
        let t = staged.path();
        let from = SequenceDir::new(labelled);
        let to = SequenceDir::new(t);
        let meta = liquids_render::sequence::RenderMeta::read(labelled)?;
        let [first, end] = meta.frames;
        for sub in SequenceDir::FRAME_FOLDERS {
            std::fs::create_dir_all(t.join(sub)).map_err(io(&t.join(sub)))?;
        }
        for k in first..end {
            let m = rgb.join(frame_file(k));
            if !m.is_file() {
                return Err(Error::File {
                    path: m,
                    what: "Mitsuba did not render this frame".into(),
                });
            }
            std::fs::copy(&m, to.rgb(k)).map_err(io(&m))?;
            std::fs::copy(from.labels(k), to.labels(k)).map_err(io(&from.labels(k)))?;
            std::fs::copy(from.depth(k), to.depth(k)).map_err(io(&from.depth(k)))?;
        }
        let info = rgb.join("mitsuba.json");
        std::fs::copy(&info, t.join("rgb-engine.json")).map_err(io(&info))?;
        std::fs::copy(from.meta(), to.meta()).map_err(io(&from.meta()))?;
        Ok(())
    };
    let r = fill();
    staged.finish(r, liquids_sim::files::Existing::ReplaceEmpty)
}

/// The cell's `dataset.json`: the dataset's configuration, the chosen sequences (each in the
/// test part of every experiment: the cell is a test set only), their simulations.
fn write_cell_dataset(
    d: &DatasetJson,
    chosen: &[SequenceEntry],
    sims: &[String],
    cell: Cell,
    root: &Path,
    out: &Path,
) -> Result<()> {
    let mut cd = d.clone();
    let mut sim_entries = Vec::new();
    for id in sims {
        let mut e = d
            .sims
            .iter()
            .find(|s| &s.id == id)
            .cloned()
            .ok_or_else(|| Error::File {
                path: root.to_path_buf(),
                what: format!("unknown simulation {id}"),
            })?;
        if cell.foreign_solver {
            let dir = DatasetDir::new(out.join("cells").join("sph-ours")).sim(id);
            e.config = liquids_sim::sim_dir::read_meta(&dir)
                .map_err(|x| sim_err(&dir, x))?
                .config;
        }
        sim_entries.push(e);
    }
    cd.sims = sim_entries;
    cd.sequences = chosen
        .iter()
        .map(|s| SequenceEntry {
            splits: Splits {
                e1: Some(Part::Test),
                e2: Some(Part::Test),
                e3: Some(Part::Test),
                e4: Some(Part::Test),
            },
            ..s.clone()
        })
        .collect();
    cd.test_sims = sims.to_vec();
    cd.splits_note = format!(
        "Cross-engine benchmark cell {}: solver {}, renderer {}; the held-out sequences of {} \
         (labels ours, of the same geometry). A test set only: never train on it.",
        cell.name,
        cell.solver(),
        cell.renderer(),
        d.config.name
    );
    write_json(&DatasetDir::new(root).dataset_json(), &cd)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compare::Verdict;
    use liquids_data::Target;
    use std::path::PathBuf;

    fn entry(id: &str, sim: &str, liquid: bool, e1: Option<Part>) -> SequenceEntry {
        let mut d = liquids_data::DatasetConfig::preset("quick").unwrap();
        d.name = "t".into();
        let plan = liquids_data::plan(&d).unwrap();
        SequenceEntry {
            id: id.into(),
            sim: sim.into(),
            liquid,
            splits: Splits {
                e1,
                ..Splits::default()
            },
            ..plan.sequences[0].clone()
        }
    }

    #[test]
    fn the_scenes_are_held_out_sequences_with_liquid_taken_round_robin_over_test_sims() {
        let mut d =
            liquids_data::plan(&liquids_data::DatasetConfig::preset("quick").unwrap()).unwrap();
        d.test_sims = vec!["b".into(), "a".into()];
        d.sequences = vec![
            entry("s1", "a", true, Some(Part::Test)),
            entry("s2", "a", true, Some(Part::Test)),
            entry("s3", "a", true, Some(Part::Test)),
            entry("s4", "b", true, Some(Part::Test)),
            entry("s5", "b", false, Some(Part::Test)),
            entry("s6", "c", true, Some(Part::Train)),
            entry("s7", "b", true, None),
        ];
        let ids = |v: Vec<SequenceEntry>| v.into_iter().map(|s| s.id).collect::<Vec<_>>();
        assert_eq!(ids(choose(&d, 3)), ["s1", "s2", "s4"]);
        assert_eq!(ids(choose(&d, 10)), ["s1", "s2", "s3", "s4"]);
        assert!(choose(&d, 0).is_empty());
    }

    #[test]
    fn a_python_without_the_peers_is_refused_with_how_to_install_them() {
        let d = tempfile::tempdir().unwrap();
        for s in ["splishsplash_pour.py", "mitsuba_sequence.py"] {
            std::fs::write(d.path().join(s), "").unwrap();
        }
        let e = check_peers(Path::new("/nonexistent/python"), d.path())
            .unwrap_err()
            .to_string();
        assert!(e.contains("setup.sh") && e.contains("--python"), "{e}");
        let e = check_peers(Path::new("python3"), &d.path().join("none"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("splishsplash_pour.py"), "{e}");
    }

    /// Counts of a sequence whose prediction finds `hit` of its 10 liquid pixels.
    fn seq(id: &str, hit: usize) -> (String, Accumulator) {
        let mut a = Accumulator::new(&crate::metric::DEFAULT_SLACKS);
        let truth: Vec<bool> = (0..100).map(|i| i < 10).collect();
        let prob: Vec<f32> = (0..100).map(|i| if i < hit { 0.9 } else { 0.0 }).collect();
        a.add(&prob, &truth, 100, 1);
        (id.into(), a)
    }

    #[test]
    fn the_table_gives_ratios_to_our_cell_and_the_temporal_margin_per_cell() {
        let mut cfg = CrossEngineConfig::new("d".into(), vec![], "py".into(), "peers".into());
        cfg.resamples = 200;
        let cnn = Network {
            name: "e1-cnn".into(),
            run: "r1".into(),
            in_domain: None,
        };
        let lstm = Network {
            name: "e1-lstm".into(),
            ..cnn.clone()
        };
        let nets = [
            (&cnn, Target::Detection, PathBuf::new()),
            (&lstm, Target::Detection, PathBuf::new()),
        ];
        let cells = |hits: [usize; 4]| -> Vec<Vec<(String, Accumulator)>> {
            hits.iter()
                .map(|h| vec![seq("s1", *h), seq("s2", *h), seq("s3", *h)])
                .collect()
        };
        let per = vec![cells([10, 5, 5, 2]), cells([10, 10, 8, 5])];
        let r = tabulate(&cfg, &[], &nets, &per, vec![], Instant::now()).unwrap();
        let c = &r.networks[0].cells;
        assert_eq!(c[0].best_f1, Some(1.0));
        assert_eq!(c[0].ratio_to_ours, Some(1.0));
        assert!(c[0].difference_to_ours_ci95.is_none());
        // 5 of 10 predicted, nothing false; at a slack of 2 px the truth's pixels 5 and 6
        // are found too: recall 0.7, F1 = 1.4 / 1.7.
        let f1 = 1.4 / 1.7;
        assert!((c[1].best_f1.unwrap() - f1).abs() < 1e-9);
        assert!((c[1].ratio_to_ours.unwrap() - f1).abs() < 1e-9);
        let [lo, hi] = c[1].difference_to_ours_ci95.unwrap();
        assert!(lo < 0.0 && hi < 0.0, "{lo} {hi}");
        // The LSTM-CNN against the CNN: tied at home, ahead in every foreign cell.
        let m: Vec<_> = r
            .margins
            .iter()
            .map(|m| (m.cell.as_str(), m.verdict))
            .collect();
        assert_eq!(m[0], ("ours-ours", Some(Verdict::Tied)));
        assert!(m[1..].iter().all(|x| x.1 == Some(Verdict::Held)), "{m:?}");
        let text = report(&r);
        assert!(text.contains("| e1-cnn | detection | - | 1.000"), "{text}");
        assert!(text.contains("0.824") && text.contains("[0.82]"), "{text}");
    }

    #[test]
    fn a_directory_of_other_scenes_is_refused_but_new_networks_are_welcome() {
        let d = tempfile::tempdir().unwrap();
        let cfg = CrossEngineConfig::new("data".into(), vec![], "py".into(), "peers".into());
        refuse_other_scenes(&cfg, d.path()).unwrap();
        write_json(&d.path().join("config.json"), &cfg).unwrap();
        let mut more = cfg.clone();
        more.networks.push(Network {
            name: "e1-cnn".into(),
            run: "r".into(),
            in_domain: None,
        });
        more.resamples = 10;
        refuse_other_scenes(&more, d.path()).unwrap();
        let mut other = cfg.clone();
        other.spp = 64;
        let e = refuse_other_scenes(&other, d.path())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("config.json") && e.contains("another --out"),
            "{e}"
        );
    }

    #[test]
    fn sequence_numbers_seed_from_their_digits() {
        assert_eq!(seq_number("s000042"), 42);
        assert_eq!(seq_number("pour"), 0);
    }
}
