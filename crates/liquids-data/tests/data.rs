//! Integration tests of datasets at a tiny size: generation, sharding, verification, repair
//! and the training readers.

use std::path::Path;

use liquids_data::reader::{Dataset, FrameDataset, Input, RunDataset};
use liquids_data::verify::{remove_broken, stats, verify};
use liquids_data::Target;
use liquids_data::{generate, DatasetConfig, Experiment, Part, Phase, Shard};

/// The shared tiny dataset (`liquids_fixtures::dataset`).
fn tiny() -> DatasetConfig {
    liquids_fixtures::dataset()
}

fn tree(root: &Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    liquids_data::verify::reproducible_files(root).unwrap()
}

#[test]
fn shards_merge_to_the_whole_and_verify_repairs_only_what_is_broken() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny();
    let whole = dir.path().join("whole");
    let s = generate(&cfg, &whole, Shard::ALL, Phase::All, &mut |_| {}).unwrap();
    assert_eq!((s.sims_done, s.sequences_done), (2, 6));
    assert!(s.sequences_waiting.is_empty());
    let (_, problems) = verify(&whole).unwrap();
    assert!(problems.is_empty(), "{problems:?}");

    // Three shards, two phases, in this process (the CLI test runs them as processes).
    let sharded = dir.path().join("sharded");
    for phase in [Phase::Sims, Phase::Renders] {
        for k in 0..3 {
            generate(
                &cfg,
                &sharded,
                Shard { index: k, count: 3 },
                phase,
                &mut |_| {},
            )
            .unwrap();
        }
    }
    assert_eq!(tree(&whole), tree(&sharded));
    // A rerun does nothing.
    let again = generate(&cfg, &whole, Shard::ALL, Phase::All, &mut |_| {}).unwrap();
    assert_eq!(
        (
            again.sims_skipped,
            again.sequences_skipped,
            again.sequences_done
        ),
        (2, 6, 0)
    );
    // In --phase all, a shard's sequences whose simulation belongs to another shard wait.
    let lone = dir.path().join("lone");
    let s = generate(
        &cfg,
        &lone,
        Shard { index: 1, count: 3 },
        Phase::All,
        &mut |_| {},
    )
    .unwrap();
    assert!(!s.sequences_waiting.is_empty());

    // Break things: a truncated PNG, a missing frame, a corrupt meta.json.
    let good = tree(&whole);
    let seq = whole.join("sequences");
    let rgb = seq.join("s000001/rgb/000005.png");
    let bytes = std::fs::read(&rgb).unwrap();
    std::fs::write(&rgb, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::remove_file(seq.join("s000003/labels/000004.png")).unwrap();
    std::fs::write(seq.join("s000004/meta.json"), b"{not json").unwrap();
    // A label value outside the convention.
    let lp = seq.join("s000000/labels/000006.png");
    let mut l = image::open(&lp).unwrap().to_rgba8();
    l.put_pixel(3, 3, image::Rgba([0, 0, 0, 100]));
    l.save(&lp).unwrap();
    let (_, problems) = verify(&whole).unwrap();
    let text: Vec<String> = problems
        .iter()
        .map(|p| format!("{}: {}", p.path.display(), p.what))
        .collect();
    let has =
        |needle: &str, what: &str| text.iter().any(|t| t.contains(needle) && t.contains(what));
    assert!(has("s000001/rgb/000005.png", "decode"), "{text:?}");
    assert!(has("s000003/labels/000004.png", "missing"), "{text:?}");
    assert!(has("s000004/meta.json", "meta.json"), "{text:?}");
    assert!(has("s000000/labels/000006.png", "not allowed"), "{text:?}");
    assert_eq!(problems.len(), 4, "{text:?}");
    // Repair: only the four sequences are redone, and the bytes come back.
    let removed = remove_broken(&whole, &problems).unwrap();
    assert_eq!(removed.len(), 4);
    let s = generate(&cfg, &whole, Shard::ALL, Phase::All, &mut |_| {}).unwrap();
    assert_eq!(
        (s.sequences_done, s.sequences_skipped, s.sims_done),
        (4, 2, 0)
    );
    assert_eq!(tree(&whole), good);

    // Statistics.
    let st = stats(&whole).unwrap();
    assert_eq!((st.sequences, st.sequences_present, st.frames), (6, 6, 18));
    assert_eq!(st.per_variable["sim"].values().sum::<usize>(), 6);
    assert!(st.all_liquid_fraction >= st.visible_liquid_fraction);
    assert!(st.bytes > 10_000);
}

#[test]
fn malformed_datasets_and_bad_paths_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny();
    let root = dir.path().join("d");
    generate(&cfg, &root, Shard::ALL, Phase::Sims, &mut |_| {}).unwrap();
    let path = root.join("dataset.json");
    let good = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, &good[..good.len() / 2]).unwrap();
    let e = verify(&root).unwrap_err().to_string();
    assert!(e.contains("dataset.json"), "{e}");
    // A sequence pointing outside the dataset.
    std::fs::write(
        &path,
        good.replacen("\"id\": \"s000002\"", "\"id\": \"../../etc\"", 1),
    )
    .unwrap();
    let e = Dataset::open(&root).unwrap_err().to_string();
    assert!(e.contains("../../etc") && e.contains("dataset.json"), "{e}");
    // A different configuration into the same directory is refused.
    std::fs::write(&path, &good).unwrap();
    let mut other = cfg.clone();
    other.seed = 9;
    let e = generate(&other, &root, Shard::ALL, Phase::All, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("different dataset"), "{e}");
}

#[test]
fn readers_give_frames_crops_windows_sequences_and_segmented_input() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny();
    let root = dir.path().join("d");
    generate(&cfg, &root, Shard::ALL, Phase::All, &mut |_| {}).unwrap();
    let ds = Dataset::open(&root).unwrap();
    let all: Vec<_> = ds.sequences().iter().collect();
    let train = ds.split(Experiment::E1, Part::Train);
    let test = ds.split(Experiment::E1, Part::Test);
    // E1 holds exactly the fixed-view sequences (level, from n or s), a sequence's part being
    // whether its simulation is held out; the reader's splits are the plan's.
    let plan = liquids_data::plan::plan(&cfg).unwrap();
    let ids = |v: &[&liquids_data::reader::Seq]| v.iter().map(|s| s.id.clone()).collect::<Vec<_>>();
    let (mut want_train, mut want_test) = (Vec::new(), Vec::new());
    for e in &plan.sequences {
        let v = e.view.to_string();
        if v == "s-level-mid" || v == "n-level-near" {
            if plan.test_sims.contains(&e.sim) {
                want_test.push(e.id.clone());
            } else {
                want_train.push(e.id.clone());
            }
        }
    }
    assert_eq!(ids(&train), want_train);
    assert_eq!(ids(&test), want_test);
    assert_eq!(plan.test_sims.len(), 1);
    assert!(
        !want_train.is_empty() && !want_test.is_empty(),
        "{want_train:?} {want_test:?}"
    );

    let frames = FrameDataset::new(&ds, &all, Input::Rgb, Target::Tracking, None, 0);
    assert_eq!(frames.len(), 18);
    let f = frames.get(0).unwrap();
    assert_eq!(
        (f.width, f.height, f.channels, f.input.len(), f.target.len()),
        (48, 36, 3, 3 * 48 * 36, 48 * 36)
    );
    assert!(f.input.iter().all(|v| (0.0..=1.0).contains(v)));
    // Detection targets are a subset of tracking targets.
    let det = FrameDataset::new(&ds, &all, Input::Rgb, Target::Detection, None, 0);
    for i in 0..det.len() {
        let (d, t) = (det.get(i).unwrap(), frames.get(i).unwrap());
        assert!(d.target.iter().zip(&t.target).all(|(a, b)| a <= b));
    }
    let crops = FrameDataset::new(&ds, &all, Input::Rgb, Target::Tracking, Some(24), 5);
    let c = crops.get(2).unwrap();
    assert_eq!((c.width, c.height), (24, 24));
    assert_eq!(
        crops.get(2).unwrap(),
        c,
        "crops depend on (seed, index) only"
    );

    let seg = FrameDataset::new(
        &ds,
        &all,
        Input::Segmented {
            width: 13,
            height: 10,
        },
        Target::Tracking,
        None,
        0,
    );
    let s = seg.get(1).unwrap();
    assert_eq!((s.channels, s.input.len()), (4, 4 * 130));
    for p in 0..130 {
        let hot: f32 = (0..4).map(|c| s.input[c * 130 + p]).sum();
        assert_eq!(hot, 1.0);
    }

    let windows = RunDataset::windows(&ds, &all, 2, Input::Rgb, Target::Detection);
    assert_eq!(windows.len(), 6 * 2);
    let w = windows.get(0).unwrap();
    assert_eq!(w.len(), 2);
    assert_eq!(w[1], det.get(1).unwrap(), "a window ends at its frame");
    let runs = RunDataset::sequences(&ds, &all, 3, 1, Input::Rgb, Target::Tracking);
    assert_eq!((runs.len(), runs.get(5).unwrap().len()), (6, 3));

    // A truncated frame: the reader's error names the file.
    let victim = root.join("sequences/s000000/rgb/000004.png");
    std::fs::write(&victim, b"\x89PNG\r\n").unwrap();
    let e = frames.get(0).unwrap_err().to_string();
    assert!(e.contains("s000000/rgb/000004.png"), "{e}");
}

/// For every dataset preset (and the tests' tiny one), no simulation gives both training and
/// test sequences in any experiment: test sets hold out whole simulations, so no test frame,
/// sequence or simulation is ever seen in training.
#[test]
fn every_preset_holds_out_whole_simulations_in_every_experiment() {
    let mut configs: Vec<DatasetConfig> = ["quick", "standard", "paper"]
        .iter()
        .map(|p| DatasetConfig::preset(p).unwrap())
        .collect();
    configs.push(tiny());
    for cfg in &configs {
        let plan = liquids_data::plan::plan(cfg).unwrap();
        assert!(
            !plan.test_sims.is_empty(),
            "{}: no test simulation",
            cfg.name
        );
        for e in Experiment::ALL {
            let mut train = std::collections::BTreeSet::new();
            let mut test = std::collections::BTreeSet::new();
            for s in &plan.sequences {
                match s.splits.get(e) {
                    Some(Part::Train) => train.insert(s.sim.clone()),
                    Some(Part::Test) => test.insert(s.sim.clone()),
                    None => false,
                };
            }
            let both: Vec<_> = train.intersection(&test).collect();
            assert!(both.is_empty(), "{} {e}: {both:?} in both parts", cfg.name);
            assert!(
                test.iter().all(|s| plan.test_sims.contains(s)),
                "{} {e}: a test sequence from a training simulation",
                cfg.name
            );
            // The real presets train and test on something in every experiment (the tiny
            // one, 6 sequences, may leave a part empty).
            if cfg.name != "tiny" {
                assert!(
                    !train.is_empty() && !test.is_empty(),
                    "{} {e}: an empty part",
                    cfg.name
                );
            }
        }
    }
}
