//! The volume model's fit ([`fit`]): controlled pours made for it, every frame of them and of
//! a dataset's sequences run through the tracking network, the inflow features summed, and
//! the ridge regression and the baseline fitted and scored (the model: [`crate::volume`]).
//!
//! It is fitted on controlled pours ([`FitConfig::pours`]: oracle trials on the
//! scenes of a dataset's training simulations, rendered as their sequences are; the thin,
//! regulated stream a closed-loop pour makes, which a fast trajectory's thick one does not
//! read like) against the liquid added to the target since each pour's first frame (the
//! particle count in the target's cavity times the particle volume, `volumes.csv`,
//! [`liquids_sim::volumes`]), and scored on the pours of the held-out simulations' scenes,
//! on the dataset's sequences (the `pour` dataset's start upright with the target empty, as
//! a pour does), and on every pour with its container pair left out of the fit.
//!
//!
//! A volume model's directory:
//!
//! ```text
//! VOLRUN/volume.json     the model (VolumeModel): the network it reads, the render settings
//!                        and view of its data, the regression, the fit's figures
//! VOLRUN/frames.csv      every frame it was fitted and scored on: part, kind (sequence or
//!                        pour), sequence, frame, truth_ml, estimate_ml, baseline_ml
//! VOLRUN/pours/NNN/      the controlled pours: trial directories (liquids_pour::trial), each
//!                        rendered into seq/ (a sequence directory)
//! VOLRUN/heldout/SEQ.png each held-out sequence and pour at a quarter, half, three quarters
//!                        and the end of its frames: the network's heatmap over the colour
//!                        frame, the region outlined, the truth and the estimate
//! ```

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use liquids_data::reader::{Dataset, Input};
use liquids_data::{Experiment, Part};
use liquids_nets::inference::Streamer;
use liquids_render::{RenderConfig, RenderMeta, View};
use liquids_scene::Scene;

use crate::network::NetworkInfo;
use crate::volume::{
    feature_names, features, fit_ridge, liquid_pixels, source_mask, target_region, FitFigures,
    FitOn, KindFigures, Region, VolumeModel, FORMAT, SOURCE_GROW_PX,
};
use crate::{perception, trial, Error, Result};

/// What `liquids pour train-volume` fits on.
#[derive(Clone, Debug, PartialEq)]
pub struct FitConfig {
    /// The dataset (with `volumes.csv` in its simulations).
    pub dataset: PathBuf,
    /// The network's split of it (E3 or E4), as it was trained; `None`: the network's own.
    pub split: Option<Experiment>,
    /// Only sequences of this view (`None`: the view of most training sequences).
    pub view: Option<View>,
    /// Ridge penalty per frame.
    pub ridge: f64,
    /// Controlled pours (the oracle controller, [`crate::trial`]) made for the fit and its
    /// scoring, on the scenes of the dataset's simulations in turn: the pours a perception
    /// trial makes (a thin, regulated stream), which the dataset's fixed trajectories do not
    /// show.
    pub pours: usize,
    /// Longest controlled pour (s).
    pub pour_max_seconds: f64,
    /// What the regression is fitted on (both are scored).
    pub fit_on: FitOn,
    /// How far the source's silhouette is grown (pixels of the network's map,
    /// [`SOURCE_GROW_PX`]).
    pub source_grow_px: usize,
}

impl FitConfig {
    /// The defaults on `dataset`: 12 controlled pours of at most 20 s, fitted on them.
    pub fn new(dataset: PathBuf) -> FitConfig {
        FitConfig {
            dataset,
            split: None,
            view: None,
            ridge: 1e-3,
            pours: 12,
            pour_max_seconds: 20.0,
            fit_on: FitOn::Pours,
            source_grow_px: SOURCE_GROW_PX,
        }
    }
}

/// Whether a regression fitted on `on` takes frames of `kind`.
fn takes(on: FitOn, kind: Kind) -> bool {
    match on {
        FitOn::Pours => kind == Kind::Pour,
        FitOn::Sequences => kind == Kind::Sequence,
        FitOn::Both => true,
    }
}

/// A fitted frame's estimate of the liquid in the target: the liquid added, plus what the
/// target held at its sequence's first frame (nothing in a `pour` dataset).
fn estimate(model: &VolumeModel, r: &Row) -> f64 {
    model.predict(&r.sums) + (r.truth_ml - r.added_ml)
}

/// A fitted frame, scored.
fn scored<'r>(model: &VolumeModel, r: &'r Row) -> Scored<'r> {
    Scored {
        sequence: &r.sequence,
        estimate_ml: estimate(model, r),
        baseline_ml: model.baseline(r.pixels),
        truth_ml: r.truth_ml,
    }
}

/// The figures of the frames `rows` (their sequences in order, frames in order).
fn model_figures(model: &VolumeModel, rows: &[&Row]) -> FitFigures {
    figures(&rows.iter().map(|r| scored(model, r)).collect::<Vec<_>>())
}

/// One frame's estimate, the baseline's and the truth (ml).
struct Scored<'r> {
    sequence: &'r str,
    estimate_ml: f64,
    baseline_ml: f64,
    truth_ml: f64,
}

/// The figures of the frames `scored` (their sequences in order, frames in order).
fn figures(scored: &[Scored]) -> FitFigures {
    let n = scored.len().max(1) as f64;
    let mut fig = FitFigures {
        frames: scored.len(),
        ..Default::default()
    };
    for (i, s) in scored.iter().enumerate() {
        fig.mean_abs_error_ml += (s.estimate_ml - s.truth_ml).abs() / n;
        fig.baseline_mean_abs_error_ml += (s.baseline_ml - s.truth_ml).abs() / n;
        fig.mean_truth_ml += s.truth_ml / n;
        if scored
            .get(i + 1)
            .is_none_or(|next| next.sequence != s.sequence)
        {
            fig.sequences += 1;
            fig.end_abs_error_ml += (s.estimate_ml - s.truth_ml).abs();
        }
    }
    fig.end_abs_error_ml /= fig.sequences.max(1) as f64;
    fig
}

/// The requests of the controlled pours of a fit, in turn (ml).
pub const POUR_REQUESTS_ML: [f64; 3] = [50.0, 100.0, 150.0];

/// One controlled pour of a fit.
struct PlannedPour {
    /// The part of its simulation's scene in the split.
    part: Part,
    /// The trial (oracle mode).
    trial: trial::TrialConfig,
    /// How it is rendered: as its scene's first sequence of the view, every frame.
    render: RenderConfig,
}

/// The controlled pours of a fit: pour `i` is from the scene (source, target, fill) of the
/// `i mod S`-th of the `S` simulations of the sequences (training ones first), in that
/// simulation's part, requesting `POUR_REQUESTS_ML[(i + i / S) mod 3]` (at most 80 % of the
/// source's content, in whole ml), seed `1000 + i`.
fn pour_plan(
    cfg: &FitConfig,
    train: &[(String, PathBuf, RenderMeta)],
    test: &[(String, PathBuf, RenderMeta)],
) -> Result<Vec<PlannedPour>> {
    let mut sims: Vec<(Part, &RenderMeta)> = Vec::new();
    for (part, seqs) in [(Part::Train, train), (Part::Test, test)] {
        for (_, _, m) in seqs {
            if !sims.iter().any(|(_, s)| s.sim_id == m.sim_id) {
                sims.push((part, m));
            }
        }
    }
    let n = sims.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    (0..cfg.pours)
        .map(|i| {
            let (part, meta) = sims[i % n];
            let request = POUR_REQUESTS_ML[(i + i / n) % POUR_REQUESTS_ML.len()];
            let mut trial = trial::TrialConfig::new(
                meta.sim_config.scene,
                meta.sim_config.preset,
                request,
                trial::Mode::Oracle,
            );
            // Whole millilitres: a request read back from `pour.json` is then the same.
            trial.target_ml = request.min((0.8 * trial.content_ml()?).floor());
            trial.seed = 1000 + i as u64;
            trial.max_seconds = cfg.pour_max_seconds;
            trial.validate()?;
            let mut render = meta.config.clone();
            render.frames = None;
            Ok(PlannedPour {
                part,
                trial,
                render,
            })
        })
        .collect()
}

/// Where a fitted sequence comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A dataset's sequence (a fixed trajectory).
    Sequence,
    /// A controlled pour ([`FitConfig::pours`]).
    Pour,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Sequence => "sequence",
            Kind::Pour => "pour",
        }
    }
}

/// A sequence to fit or score on.
struct Item {
    part: Part,
    kind: Kind,
    id: String,
    seq_dir: PathBuf,
    sim_dir: PathBuf,
    meta: RenderMeta,
}

/// One frame's measures.
struct Row {
    part: Part,
    kind: Kind,
    /// The container pair, `source>target`.
    pair: String,
    sequence: String,
    frame: usize,
    /// The features' running sums times the frame time.
    sums: Vec<f64>,
    pixels: f64,
    /// Liquid in the target now (ml).
    truth_ml: f64,
    /// Liquid added since the sequence's first frame (ml): what the model estimates.
    added_ml: f64,
}

/// The image at `path`.
fn decode(path: &Path) -> Result<image::DynamicImage> {
    image::open(path).map_err(|e| Error::Format {
        path: path.to_path_buf(),
        what: e.to_string(),
    })
}

/// Fits a volume model on `cfg.dataset` with the network `net` (described by `info`), writes
/// `out/volume.json` and `out/frames.csv`, and returns it. `progress(done, total)` after each
/// sequence.
pub fn fit(
    cfg: &FitConfig,
    net: &liquids_nets::Net,
    info: &NetworkInfo,
    device: &Device,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<VolumeModel> {
    let ds = Dataset::open(&cfg.dataset)?;
    let split = cfg.split.unwrap_or(info.split);
    let input = info.input;
    let metas = |part: Part| -> Result<Vec<(String, PathBuf, RenderMeta)>> {
        ds.split(split, part)
            .into_iter()
            .filter(|s| s.liquid)
            .map(|s| {
                let dir = ds.dir(s);
                let meta = RenderMeta::read(&dir)?;
                Ok((s.id.clone(), dir, meta))
            })
            .collect()
    };
    let (train_seqs, test_seqs) = (metas(Part::Train)?, metas(Part::Test)?);
    let view = match cfg.view {
        Some(v) => v,
        None => {
            let mut counts: Vec<(View, usize)> = Vec::new();
            for (_, _, m) in &train_seqs {
                match counts.iter_mut().find(|(v, _)| *v == m.config.view) {
                    Some((_, n)) => *n += 1,
                    None => counts.push((m.config.view, 1)),
                }
            }
            counts
                .iter()
                .max_by_key(|(_, n)| *n)
                .map(|(v, _)| *v)
                .ok_or_else(|| {
                    Error::Request(format!(
                        "{}: no training sequences with liquid in split {split}",
                        cfg.dataset.display()
                    ))
                })?
        }
    };
    let of_view = |v: Vec<(String, PathBuf, RenderMeta)>| -> Vec<_> {
        v.into_iter()
            .filter(|(_, _, m)| m.config.view == view)
            .collect()
    };
    let (train_seqs, test_seqs) = (of_view(train_seqs), of_view(test_seqs));
    if train_seqs.is_empty() || test_seqs.is_empty() {
        return Err(Error::Request(format!(
            "{}: split {split} has {} training and {} held-out sequences from {view}; a volume \
             model needs both",
            cfg.dataset.display(),
            train_seqs.len(),
            test_seqs.len()
        )));
    }
    let render = {
        let mut r = train_seqs[0].2.config.clone();
        r.frames = None;
        r
    };
    // What is fitted and scored: the dataset's sequences, then the controlled pours.
    let mut items: Vec<Item> = Vec::new();
    for (part, seqs) in [(Part::Train, &train_seqs), (Part::Test, &test_seqs)] {
        for (id, dir, meta) in seqs.iter() {
            items.push(Item {
                part,
                kind: Kind::Sequence,
                id: id.clone(),
                seq_dir: dir.clone(),
                sim_dir: liquids_data::DatasetDir::new(&cfg.dataset).sim(&meta.sim_id),
                meta: meta.clone(),
            });
        }
    }
    let plan = pour_plan(cfg, &train_seqs, &test_seqs)?;
    // Each pour: its simulation, its render, its stream.
    let total = items.len() + 3 * plan.len();
    let mut done = 0;
    for (i, p) in plan.iter().enumerate() {
        let dir = out.join("pours").join(format!("{i:03}"));
        trial::run(&p.trial, &dir, &mut trial::Oracle)?;
        done += 1;
        progress(done, total);
        let seq_dir = dir.join("seq");
        liquids_render::render_sequence(&dir.join("sim"), &seq_dir, &p.render, &mut |_, _| {})?;
        done += 1;
        progress(done, total);
        items.push(Item {
            part: p.part,
            kind: Kind::Pour,
            id: format!("pour-{i:03}"),
            meta: RenderMeta::read(&seq_dir)?,
            seq_dir,
            sim_dir: dir.join("sim"),
        });
    }
    let mut rows: Vec<Row> = Vec::new();
    let mut shows: Vec<Shown> = Vec::new();
    for item in &items {
        let (item_rows, shown) = measure(item, net, input, device, cfg.source_grow_px)?;
        rows.extend(item_rows);
        shows.extend(shown);
        done += 1;
        progress(done, total);
    }
    let fitted = |r: &&Row| takes(cfg.fit_on, r.kind);
    let train_rows: Vec<&Row> = rows
        .iter()
        .filter(|r| r.part == Part::Train)
        .filter(fitted)
        .collect();
    if train_rows.is_empty() {
        return Err(Error::Request(format!(
            "nothing to fit on: --fit-on {} with {} controlled pours",
            cfg.fit_on.name(),
            plan.len()
        )));
    }
    let fit = |rs: &[&Row]| {
        let x: Vec<Vec<f64>> = rs.iter().map(|r| r.sums.clone()).collect();
        let y: Vec<f64> = rs.iter().map(|r| r.added_ml).collect();
        fit_ridge(&x, &y, cfg.ridge)
            .ok_or_else(|| Error::Request("the regression is singular".into()))
    };
    let (scale, weights) = fit(&train_rows)?;
    let baseline = |rs: &[&Row]| {
        let pp: f64 = rs.iter().map(|r| r.pixels * r.pixels).sum();
        if pp > 0.0 {
            rs.iter().map(|r| r.pixels * r.truth_ml).sum::<f64>() / pp
        } else {
            0.0
        }
    };
    let baseline_ml_per_pixel = baseline(&train_rows);
    let mut sims: Vec<String> = train_seqs
        .iter()
        .map(|(_, _, m)| m.sim_id.clone())
        .collect();
    sims.sort();
    sims.dedup();
    let mut model = VolumeModel {
        format: FORMAT.into(),
        network: info.clone(),
        render,
        dataset: cfg.dataset.clone(),
        train_sims: sims,
        features: feature_names(),
        scale,
        weights,
        ridge: cfg.ridge,
        fit_on: cfg.fit_on,
        source_grow_px: cfg.source_grow_px,
        baseline_ml_per_pixel,
        train: FitFigures::default(),
        heldout: FitFigures::default(),
        sequences: KindFigures::default(),
        pours: None,
    };
    let csv = frames_csv(&model, &rows);
    let of = |part: Part, kind: Option<Kind>| -> Vec<&Row> {
        rows.iter()
            .filter(|r| r.part == part && kind.is_none_or(|k| r.kind == k))
            .collect()
    };
    model.train = model_figures(&model, &of(Part::Train, None));
    model.heldout = model_figures(&model, &of(Part::Test, None));
    model.sequences = KindFigures {
        train: model_figures(&model, &of(Part::Train, Some(Kind::Sequence))),
        heldout: model_figures(&model, &of(Part::Test, Some(Kind::Sequence))),
        cross_pair: None,
    };
    if !plan.is_empty() {
        // Each container pair's pours scored by a model fitted without that pair.
        let mut pairs: Vec<&str> = rows
            .iter()
            .filter(|r| r.kind == Kind::Pour)
            .map(|r| r.pair.as_str())
            .collect();
        pairs.sort();
        pairs.dedup();
        let mut cross: Vec<Scored> = Vec::new();
        for pair in pairs {
            let others: Vec<&Row> = rows
                .iter()
                .filter(fitted)
                .filter(|r| r.pair != pair)
                .collect();
            if others.is_empty() {
                continue;
            }
            let mut m = model.clone();
            (m.scale, m.weights) = fit(&others)?;
            m.baseline_ml_per_pixel = baseline(&others);
            cross.extend(
                rows.iter()
                    .filter(|r| r.kind == Kind::Pour && r.pair == pair)
                    .map(|r| scored(&m, r)),
            );
        }
        model.pours = Some(KindFigures {
            train: model_figures(&model, &of(Part::Train, Some(Kind::Pour))),
            heldout: model_figures(&model, &of(Part::Test, Some(Kind::Pour))),
            cross_pair: Some(figures(&cross)),
        });
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    crate::write_atomic(&out.join("frames.csv"), csv.as_bytes())?;
    write_heldout_panels(&out.join("heldout"), &shows, &rows, &model)?;
    model.write(out)?;
    Ok(model)
}

/// A held-out sequence's frames shown in `heldout/SEQ.png`: its id, directory, the target's
/// region, and per shown frame its number, the network's map and the map's size.
struct Shown {
    id: String,
    dir: PathBuf,
    region: Region,
    panels: Vec<(usize, Vec<f32>, (usize, usize))>,
}

/// Streams the network `net` (seeing `input`) over the frames of `item`: each frame's
/// measures (the inflow features' running sums, the liquid pixels, the truth), and the frames
/// of a held-out item to show.
fn measure(
    item: &Item,
    net: &liquids_nets::Net,
    input: Input,
    device: &Device,
    source_grow_px: usize,
) -> Result<(Vec<Row>, Option<Shown>)> {
    let Item {
        part,
        kind,
        id,
        seq_dir: dir,
        sim_dir,
        meta,
    } = item;
    let part = *part;
    let volumes = liquids_sim::volumes::read_or_measure(sim_dir)?;
    let scene = Scene::new(meta.sim_config.scene)?;
    let region = target_region(&scene, &meta.camera);
    let mut stream = Streamer::new(net);
    let mut sums = [0.0f64; 2];
    let dt = 1.0 / meta.fps;
    let n = meta.frames[1] - meta.frames[0];
    let shown: Vec<usize> = (1..=4)
        .map(|q| meta.frames[0] + (q * n / 4).min(n - 1))
        .collect();
    let mut panels = Vec::new();
    let mut rows = Vec::new();
    let ml = |k: usize| {
        volumes
            .get(k)
            .map(|v| v.target_ml)
            .ok_or_else(|| Error::Format {
                path: sim_dir.join("volumes.csv"),
                what: format!("no frame {k}, sequence {id} renders it"),
            })
    };
    let first_ml = ml(meta.frames[0])?;
    let pair = format!(
        "{}>{}",
        meta.sim_config.scene.source, meta.sim_config.scene.target
    );
    let seq = liquids_render::SequenceDir::new(dir);
    for k in meta.frames[0]..meta.frames[1] {
        let labels = decode(&seq.labels(k))?.to_rgba8();
        let rgb = match input {
            Input::Rgb => Some(decode(&seq.rgb(k))?.to_rgb8()),
            Input::Segmented { .. } => None,
        };
        let (x, (w, h)) = perception::network_input(input, rgb.as_ref(), &labels, device)?;
        let (_, prob) = stream.push(x)?;
        if part == Part::Test && shown.contains(&k) {
            panels.push((k, prob.clone(), (w, h)));
        }
        let source = source_mask(&labels, w, h, source_grow_px);
        for (s, v) in sums.iter_mut().zip(features(&prob, w, h, &region, &source)) {
            *s += v * dt;
        }
        let truth_ml = ml(k)?;
        rows.push(Row {
            part,
            kind: *kind,
            pair: pair.clone(),
            sequence: id.clone(),
            frame: k,
            sums: sums.to_vec(),
            pixels: liquid_pixels(&prob, w, h, &region),
            truth_ml,
            added_ml: truth_ml - first_ml,
        });
    }
    let shown = (!panels.is_empty()).then(|| Shown {
        id: id.clone(),
        dir: dir.clone(),
        region,
        panels,
    });
    Ok((rows, shown))
}

/// `frames.csv`: every frame fitted and scored, with the model's and the baseline's estimate.
fn frames_csv(model: &VolumeModel, rows: &[Row]) -> String {
    let mut csv = String::from("part,kind,sequence,frame,truth_ml,estimate_ml,baseline_ml\n");
    for r in rows {
        let (e, b) = (estimate(model, r), model.baseline(r.pixels));
        csv.push_str(&format!(
            "{},{},{},{},{:.3},{:.3},{:.3}\n",
            if r.part == Part::Train {
                "train"
            } else {
                "test"
            },
            r.kind.name(),
            r.sequence,
            r.frame,
            r.truth_ml,
            e,
            b
        ));
    }
    csv
}

/// `heldout/SEQ.png` of each shown sequence: its shown frames' heatmaps over the colour frame,
/// the region outlined, the truth and the estimate.
fn write_heldout_panels(
    figs: &Path,
    shows: &[Shown],
    rows: &[Row],
    model: &VolumeModel,
) -> Result<()> {
    std::fs::create_dir_all(figs).map_err(|e| Error::io(figs, e))?;
    for Shown {
        id,
        dir,
        region,
        panels,
    } in shows
    {
        let mut row = Vec::new();
        for (k, prob, size) in panels {
            let p = liquids_render::SequenceDir::new(dir).rgb(*k);
            let rgb = decode(&p)?.to_rgb8();
            let mut panel = perception::heat_panel(&rgb, prob, *size, region);
            let r = rows
                .iter()
                .find(|r| &r.sequence == id && r.frame == *k && r.part == Part::Test);
            if let Some(r) = r {
                liquids_eval::raster::text(
                    &mut panel,
                    3.0,
                    12.0,
                    &format!("{:.0} ml, est. {:.0}", r.truth_ml, estimate(model, r)),
                    liquids_eval::raster::Anchor::Start,
                    false,
                    [255, 255, 255],
                );
            }
            row.push(panel);
        }
        liquids_eval::visual::save_png(
            &liquids_eval::visual::side_by_side(&row),
            &figs.join(format!("{id}.png")),
        )?;
    }
    Ok(())
}
