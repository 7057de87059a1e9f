//! Builds the shipped networks into the library: every file under the repository's `models/`
//! (its `index.json` and one trimmed run directory per network, see `src/shipped.rs`) becomes
//! a `(relative path, bytes)` entry of `$OUT_DIR/shipped_files.rs`, so that a binary installed
//! anywhere (`cargo install --path crates/liquids`) holds them. No `models/`: no entries.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn files(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            files(root, &p, out);
        } else if p.is_file()
            && !p
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        {
            out.push(p);
        }
    }
}

fn main() {
    let manifest =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let root = manifest.join("../../models");
    // Cargo scans a directory given here for any change below it.
    println!("cargo:rerun-if-changed={}", root.display());
    let mut list = Vec::new();
    files(&root, &root, &mut list);
    let mut code =
        String::from("/// Every file of `models/`, by its path relative to it (`/`-separated).\n");
    code.push_str("pub(crate) static FILES: &[(&str, &[u8])] = &[\n");
    for p in &list {
        let rel = p
            .strip_prefix(&root)
            .expect("listed under root")
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join("/");
        let abs = p.canonicalize().expect("a listed file exists");
        writeln!(
            code,
            "    ({rel:?}, include_bytes!({:?})),",
            abs.display().to_string()
        )
        .expect("writing to a String");
    }
    code.push_str("];\n");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"))
        .join("shipped_files.rs");
    std::fs::write(&out, code).expect("writing the shipped-file table");
}
