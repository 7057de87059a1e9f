//! The `liquids` command line, end to end.

use std::path::Path;
use std::process::{Command, Output};

fn liquids(args: &[&str], threads: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_liquids"));
    c.arg("--quiet").args(args);
    if let Some(t) = threads {
        c.env("RAYON_NUM_THREADS", t);
    }
    c.output().expect("run liquids")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const COARSE: &[&str] = &[
    "simulate",
    "--preset",
    "quick",
    "--spacing",
    "0.007",
    "--seconds",
    "1",
    "--fill",
    "0.9",
];

fn coarse(out: &Path, extra: &[&str], threads: Option<&str>) -> Output {
    let mut args: Vec<&str> = COARSE.to_vec();
    args.extend_from_slice(extra);
    args.push("--out");
    args.push(out.to_str().unwrap());
    liquids(&args, threads)
}

#[test]
fn unknown_names_list_the_valid_ones() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s");
    let o = liquids(
        &[
            "simulate",
            "--cup",
            "teapot",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("teapot") && e.contains("cup, bottle, mug"),
        "{e}"
    );
    let o = liquids(
        &[
            "simulate",
            "--trajectory",
            "medium",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(stderr(&o).contains("slow, fast, partial"), "{}", stderr(&o));
    let o = liquids(
        &["simulate", "--bowl", "cup", "--out", out.to_str().unwrap()],
        None,
    );
    assert!(
        stderr(&o).contains("cannot be the target"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
}

#[test]
fn bad_fill_duration_and_output_give_one_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s");
    for (args, want) in [
        (vec!["--fill", "1.5"], "fill"),
        (vec!["--fill", "0"], "fill"),
        (vec!["--seconds", "-2"], "duration"),
        (vec!["--seconds", "0"], "duration"),
    ] {
        let mut a = vec!["simulate", "--out", out.to_str().unwrap()];
        a.extend(args.iter());
        let o = liquids(&a, None);
        assert!(!o.status.success());
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
    }
    assert!(!out.exists());
    // An output directory inside a regular file cannot be made.
    let file = dir.path().join("file");
    std::fs::write(&file, b"x").unwrap();
    let o = coarse(&file.join("sim"), &[], None);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains(file.to_str().unwrap()),
        "{}",
        stderr(&o)
    );
}

#[test]
fn same_bytes_with_one_or_two_threads_and_rerun_skips() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    let oa = coarse(&a, &["--export", "ply"], Some("1"));
    assert!(oa.status.success(), "{}", stderr(&oa));
    let ob = coarse(&b, &["--export", "ply"], Some("2"));
    assert!(ob.status.success(), "{}", stderr(&ob));
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert!(read(&a, "particles.lqp") == read(&b, "particles.lqp"));
    assert!(read(&a, "ply/000029.ply") == read(&b, "ply/000029.ply"));
    assert_eq!(std::fs::read_dir(a.join("ply")).unwrap().count(), 30);
    let summary = String::from_utf8_lossy(&oa.stdout);
    assert!(
        summary.contains("cup-bowl-90-slow") && summary.contains("leaks 0"),
        "{summary}"
    );
    // Rerunning the same simulation is a no-op; a different one into the same place is refused.
    let again = coarse(&a, &["--export", "ply"], None);
    assert!(again.status.success());
    let other = coarse(&a, &["--seed", "3"], None);
    assert!(!other.status.success());
    assert!(
        stderr(&other).contains("different simulation"),
        "{}",
        stderr(&other)
    );
    // No temporary directories are left.
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains("partial")), "{names:?}");
}

#[test]
fn render_writes_a_sequence_and_names_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    let o = coarse(&sim, &[], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let seq = dir.path().join("seq");
    let render = |extra: &[&str], out: &Path| {
        let mut args = vec!["render", "--sim", sim.to_str().unwrap(), "--spp", "1"];
        if !extra.contains(&"--size") {
            args.extend_from_slice(&["--size", "48x36"]);
        }
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", out.to_str().unwrap()]);
        liquids(&args, None)
    };
    let o = render(
        &[
            "--view",
            "ne-down-far",
            "--background",
            "5",
            "--env",
            "7",
            "--cup-texture",
            "wood",
            "--bowl-texture",
            "6",
            "--ior",
            "1.2",
            "--reflectivity",
            "none",
            "--frames",
            "3..5",
        ],
        &seq,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(seq.join("rgb/000003.png").exists() && seq.join("labels/000004.png").exists());
    assert!(!seq.join("rgb/000005.png").exists());
    let meta = std::fs::read_to_string(seq.join("meta.json")).unwrap();
    assert!(
        meta.contains("\"ne-down-far\"")
            && meta.contains("\"wood\"")
            && meta.contains("terracotta")
    );
    // Bad input: one clear error naming the value or file; nothing finished left behind.
    let cases: &[(&[&str], &str)] = &[
        (&["--view", "s-sideways-mid"], "s-sideways-mid"),
        (&["--size", "0x300"], "width"),
        (&["--size", "9000x300"], "8192"),
        (&["--cup-texture", "paisley"], "paisley"),
        (
            &["--background", "/no/such/video.mp4"],
            "/no/such/video.mp4",
        ),
        (&["--env", "12"], "'12'"),
        (&["--reflectivity", "shiny"], "shiny"),
        (&["--frames", "40..50"], "frames"),
    ];
    for (k, (extra, needle)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("bad{k}"));
        let o = render(extra, &out);
        let e = stderr(&o);
        assert!(!o.status.success() && e.contains(needle), "{extra:?}: {e}");
        assert!(!out.join("meta.json").exists());
    }
    let o = render(&[], &dir.path().join("nosim-out"));
    assert!(o.status.success());
    let missing = dir.path().join("missing-sim");
    let o = liquids(
        &[
            "render",
            "--sim",
            missing.to_str().unwrap(),
            "--out",
            dir.path().join("m").to_str().unwrap(),
        ],
        None,
    );
    assert!(
        !o.status.success() && stderr(&o).contains("missing-sim"),
        "{}",
        stderr(&o)
    );
}
