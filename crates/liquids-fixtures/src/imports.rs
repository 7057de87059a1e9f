//! The architecture's two import rules, checked on the source itself:
//!
//! - **no file imports another that imports it back**: within a crate, the graph "file A names
//!   an item of file B" has no circle (of any length);
//! - **no crate depends on a later stage**: every `liquids-*` entry in a library crate's
//!   `[dependencies]` is an earlier stage of [`STAGES`], and no library crate depends on the
//!   test fixtures.
//!
//! Files are parsed with `syn` (the Rust parser proc-macros use), so a path counts wherever the
//! language puts one: `use` trees, types, expressions, patterns, trait bounds. Tokens inside
//! macro invocations (`format!`, `vec!`) are not paths to `syn` and do not count; a circle made
//! only through a macro's arguments is not found.
//!
//! How a path becomes an edge, for the file that holds it:
//! - `crate::a::b::Item` goes to the deepest file module the path walks through (`a/b.rs`,
//!   else `a.rs` or `a/mod.rs`); `super::` and `self::` are resolved from the module the path is
//!   written in (inline modules included), and a bare first segment that names a child module
//!   of that module (`training::run` in `lib.rs`) goes to that child;
//! - the crate root (`lib.rs`, `main.rs`) is the crate's facade: it declares the modules,
//!   re-exports their items and holds the error type. Its own paths are not edges, so the root
//!   is never part of a circle, while every file may use the root's `Error` and `Result`;
//! - code under `#[cfg(test)]` does not count: a unit test may use another file's helpers
//!   without making the two files one idea.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use syn::visit::Visit;

/// The stages in data-flow order: a library crate may depend only on crates before it.
/// `liquids-fixtures` (tests only) and the CLI come last.
pub const STAGES: [&str; 10] = [
    "liquids-scene",
    "liquids-sim",
    "liquids-render",
    "liquids-data",
    "liquids-nets",
    "liquids-eval",
    "liquids-real",
    "liquids-pour",
    "liquids-fixtures",
    "liquids",
];

/// One file's module path inside its crate (`["training", "config"]` for
/// `src/training/config.rs`; empty for the crate root).
type ModPath = Vec<String>;

/// The import graph of one crate's `src/`: for each file (by its path relative to `src/`),
/// the other files it names.
#[derive(Debug, Default)]
pub struct ImportGraph {
    /// file -> the files it imports, both relative to `src/` (`training/config.rs`).
    pub edges: BTreeMap<String, BTreeSet<String>>,
}

/// Reads every `.rs` file under `src` and builds its import graph.
///
/// # Errors
/// A message naming the file that could not be read or parsed.
pub fn crate_graph(src: &Path) -> Result<ImportGraph, String> {
    let mut files = Vec::new();
    collect_rs(src, &mut files)?;
    files.sort();
    // The module tree: module path -> the file that defines it.
    let mut modules: BTreeMap<ModPath, String> = BTreeMap::new();
    let mut parsed = Vec::new();
    for file in &files {
        let rel = file
            .strip_prefix(src)
            .map_err(|_| format!("{} is outside {}", file.display(), src.display()))?;
        let rel_str = rel.to_string_lossy().replace('\\', "/");
        let Some(path) = module_path(&rel_str) else {
            continue;
        };
        let text =
            fs::read_to_string(file).map_err(|e| format!("reading {}: {e}", file.display()))?;
        let ast = syn::parse_file(&text).map_err(|e| format!("parsing {}: {e}", file.display()))?;
        modules.insert(path.clone(), rel_str.clone());
        inline_modules(&ast.items, &mut path.clone(), &rel_str, &mut modules);
        parsed.push((rel_str, path, ast));
    }
    let mut graph = ImportGraph::default();
    for (rel, path, ast) in &parsed {
        let mut edges = BTreeSet::new();
        if !path.is_empty() {
            let mut visitor = PathVisitor {
                modules: &modules,
                scope: path.clone(),
                found: &mut edges,
            };
            visitor.visit_file(ast);
        }
        edges.remove(rel);
        graph.edges.insert(rel.clone(), edges);
    }
    Ok(graph)
}

impl ImportGraph {
    /// Every elementary circle's files, each circle once, starting at its smallest file name.
    /// Empty when the rule holds.
    pub fn circles(&self) -> Vec<Vec<String>> {
        let mut found = BTreeSet::new();
        let nodes: Vec<&String> = self.edges.keys().collect();
        for start in &nodes {
            // Depth-first search for paths back to `start` through files greater than it, so
            // that each circle is reported once, from its smallest file.
            let mut stack = vec![(*start, vec![(*start).clone()])];
            while let Some((at, trail)) = stack.pop() {
                for next in self.edges.get(at).into_iter().flatten() {
                    if next == *start {
                        found.insert(trail.clone());
                    } else if next > *start && !trail.contains(next) && trail.len() < 12 {
                        let mut longer = trail.clone();
                        longer.push(next.clone());
                        stack.push((next, longer));
                    }
                }
            }
        }
        found.into_iter().collect()
    }
}

/// The module path of a file under `src/`, or `None` for files that are not modules of the
/// crate (binaries under `src/bin/` are crates of their own).
fn module_path(rel: &str) -> Option<ModPath> {
    if rel.starts_with("bin/") {
        return None;
    }
    let stem = rel.strip_suffix(".rs")?;
    let mut parts: Vec<String> = stem.split('/').map(str::to_owned).collect();
    if matches!(parts.last().map(String::as_str), Some("mod")) {
        parts.pop();
    }
    if parts.len() == 1 && matches!(parts[0].as_str(), "lib" | "main") {
        parts.clear();
    }
    Some(parts)
}

/// Records the inline modules (`mod x { .. }`, not under `#[cfg(test)]`) of a file as modules
/// held by that file.
fn inline_modules(
    items: &[syn::Item],
    at: &mut ModPath,
    file: &str,
    modules: &mut BTreeMap<ModPath, String>,
) {
    for item in items {
        if let syn::Item::Mod(m) = item {
            if let (Some((_, inner)), false) = (&m.content, is_cfg_test(&m.attrs)) {
                at.push(m.ident.to_string());
                modules.insert(at.clone(), file.to_owned());
                inline_modules(inner, at, file, modules);
                at.pop();
            }
        }
    }
}

fn collect_rs(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), String> {
    let entries = fs::read_dir(dir).map_err(|e| format!("listing {}: {e}", dir.display()))?;
    for entry in entries {
        let entry = entry.map_err(|e| format!("listing {}: {e}", dir.display()))?;
        let path = entry.path();
        if path.is_dir() {
            collect_rs(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
    Ok(())
}

/// Walks one file, resolving every path to the file module it names.
struct PathVisitor<'a> {
    modules: &'a BTreeMap<ModPath, String>,
    /// The module the visitor is in: the file's module, then any inline module inside it.
    scope: ModPath,
    found: &'a mut BTreeSet<String>,
}

impl PathVisitor<'_> {
    /// Resolves a path given as its leading segments and records the file it reaches.
    fn resolve(&mut self, segments: &[String]) {
        let Some(first) = segments.first() else {
            return;
        };
        let mut at: ModPath = match first.as_str() {
            "crate" => Vec::new(),
            "self" => self.scope.clone(),
            "super" => self.scope.clone(),
            _ => {
                let mut child = self.scope.clone();
                child.push(first.clone());
                if !self.is_module(&child) {
                    return;
                }
                self.scope.clone()
            }
        };
        let mut rest = match first.as_str() {
            "crate" | "self" => &segments[1..],
            _ => segments,
        };
        while let Some(seg) = rest.first() {
            if seg == "super" {
                at.pop();
                rest = &rest[1..];
            } else {
                break;
            }
        }
        let mut target = self.file_of(&at);
        for seg in rest {
            at.push(seg.clone());
            if !self.is_module(&at) {
                break;
            }
            if let Some(file) = self.modules.get(&at) {
                target = Some(file.clone());
            }
        }
        if let Some(file) = target {
            self.found.insert(file);
        }
    }

    /// Whether `path` names a module: a file or an inline module in one.
    fn is_module(&self, path: &ModPath) -> bool {
        self.modules.contains_key(path)
    }

    /// The file that holds module `path`: the deepest file module that is a prefix of it.
    fn file_of(&self, path: &ModPath) -> Option<String> {
        (0..=path.len())
            .rev()
            .find_map(|n| self.modules.get(&path[..n].to_vec()).cloned())
    }

    fn use_tree(&mut self, prefix: &mut Vec<String>, tree: &syn::UseTree) {
        match tree {
            syn::UseTree::Path(p) => {
                prefix.push(p.ident.to_string());
                self.use_tree(prefix, &p.tree);
                prefix.pop();
            }
            syn::UseTree::Name(n) => {
                prefix.push(n.ident.to_string());
                self.resolve(prefix);
                prefix.pop();
            }
            syn::UseTree::Rename(r) => {
                prefix.push(r.ident.to_string());
                self.resolve(prefix);
                prefix.pop();
            }
            syn::UseTree::Glob(_) => self.resolve(prefix),
            syn::UseTree::Group(g) => {
                for item in &g.items {
                    self.use_tree(prefix, item);
                }
            }
        }
    }
}

fn is_cfg_test(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("cfg")
            && a.parse_args::<syn::Meta>()
                .is_ok_and(|m| m.path().is_ident("test"))
    })
}

impl<'ast> Visit<'ast> for PathVisitor<'_> {
    fn visit_item(&mut self, item: &'ast syn::Item) {
        let attrs = match item {
            syn::Item::Mod(m) => &m.attrs,
            syn::Item::Fn(f) => &f.attrs,
            syn::Item::Use(u) => &u.attrs,
            syn::Item::Impl(i) => &i.attrs,
            syn::Item::Struct(s) => &s.attrs,
            syn::Item::Enum(e) => &e.attrs,
            syn::Item::Const(c) => &c.attrs,
            syn::Item::Static(s) => &s.attrs,
            _ => return syn::visit::visit_item(self, item),
        };
        if is_cfg_test(attrs) {
            return;
        }
        syn::visit::visit_item(self, item);
    }

    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        if m.content.is_some() {
            self.scope.push(m.ident.to_string());
            syn::visit::visit_item_mod(self, m);
            self.scope.pop();
        }
    }

    fn visit_item_use(&mut self, u: &'ast syn::ItemUse) {
        self.use_tree(&mut Vec::new(), &u.tree);
    }

    fn visit_path(&mut self, path: &'ast syn::Path) {
        if path.leading_colon.is_none() && path.segments.len() > 1 {
            let segments: Vec<String> = path.segments.iter().map(|s| s.ident.to_string()).collect();
            self.resolve(&segments);
        }
        syn::visit::visit_path(self, path);
    }
}

/// A violation of the stage order: `krate` depends on `dependency`, which is not earlier.
#[derive(Debug, PartialEq, Eq)]
pub struct LaterStage {
    pub krate: String,
    pub dependency: String,
}

/// Every crate under `crates/`: its package name, and the names in its `[dependencies]`.
///
/// # Errors
/// A message naming a manifest that could not be read or parsed.
fn manifests(crates: &Path) -> Result<BTreeMap<String, BTreeSet<String>>, String> {
    let mut out = BTreeMap::new();
    let entries = fs::read_dir(crates).map_err(|e| format!("listing {}: {e}", crates.display()))?;
    for entry in entries.flatten() {
        let manifest = entry.path().join("Cargo.toml");
        if !manifest.is_file() {
            continue;
        }
        let text = fs::read_to_string(&manifest)
            .map_err(|e| format!("reading {}: {e}", manifest.display()))?;
        let doc: toml::Table =
            toml::from_str(&text).map_err(|e| format!("parsing {}: {e}", manifest.display()))?;
        let name = doc
            .get("package")
            .and_then(|p| p.get("name"))
            .and_then(|n| n.as_str())
            .ok_or_else(|| format!("{} has no package.name", manifest.display()))?;
        let deps = doc.get("dependencies").and_then(|d| d.as_table());
        let names = deps.into_iter().flat_map(|t| t.keys()).cloned().collect();
        out.insert(name.to_owned(), names);
    }
    Ok(out)
}

/// Checks every crate under `crates/` against [`STAGES`]: each `liquids-*` entry of a crate's
/// `[dependencies]` must be an earlier stage, and no crate but the CLI may be missing from
/// the list.
///
/// # Errors
/// A message naming a manifest that could not be read or parsed, or a crate not in [`STAGES`].
pub fn later_stage_dependencies(crates: &Path) -> Result<Vec<LaterStage>, String> {
    let mut found = Vec::new();
    for (name, deps) in manifests(crates)? {
        let stage = STAGES
            .iter()
            .position(|s| *s == name)
            .ok_or_else(|| format!("{name} (under {}) is not in STAGES", crates.display()))?;
        for dep in deps {
            if let Some(dep_stage) = STAGES.iter().position(|s| *s == dep) {
                if dep_stage >= stage || dep == "liquids-fixtures" {
                    found.push(LaterStage {
                        krate: name.clone(),
                        dependency: dep,
                    });
                }
            }
        }
    }
    Ok(found)
}

/// Each crate's `[dependencies]` by its package name (serde, serde_json and thiserror aside),
/// read from the manifests under `crates`.
///
/// # Errors
/// A message naming a manifest that could not be read or parsed.
pub fn manifest_dependencies(crates: &Path) -> Result<BTreeMap<String, BTreeSet<String>>, String> {
    let mut all = manifests(crates)?;
    for deps in all.values_mut() {
        deps.retain(|k| !matches!(k.as_str(), "serde" | "serde_json" | "thiserror"));
    }
    Ok(all)
}

/// The crate table of ARCHITECTURE.md: each row's crate and the names its last column lists
/// (before any `;`, which starts a note such as the dev-dependencies).
pub fn architecture_table(text: &str) -> BTreeMap<String, BTreeSet<String>> {
    let mut out = BTreeMap::new();
    for line in text.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // "| `name` | concern | deps |" splits into ["", name, concern, deps, ""].
        if cells.len() != 5 || !cells[1].starts_with("`liquids") {
            continue;
        }
        let name = cells[1].trim_matches('`').to_owned();
        let listed = cells[3].split(';').next().unwrap_or_default();
        let deps = listed
            .split(',')
            .map(str::trim)
            .filter(|d| !d.is_empty() && !d.starts_with('('))
            .map(str::to_owned)
            .collect();
        out.insert(name, deps);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crates_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    fn write(dir: &Path, rel: &str, text: &str) {
        let path = dir.join(rel);
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        fs::write(path, text).unwrap();
    }

    fn temp_src(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("liquids-imports-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn no_file_of_any_crate_imports_one_that_imports_it_back() {
        let mut report = Vec::new();
        for stage in STAGES {
            let src = crates_dir().join(stage).join("src");
            let graph = crate_graph(&src).unwrap_or_else(|e| panic!("{e}"));
            for circle in graph.circles() {
                report.push(format!("{stage}: {} -> {}", circle.join(" -> "), circle[0]));
            }
        }
        assert!(
            report.is_empty(),
            "import circles between files:\n{}",
            report.join("\n")
        );
    }

    #[test]
    fn no_crate_depends_on_a_later_stage() {
        let found = later_stage_dependencies(&crates_dir()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            found,
            vec![],
            "crates depending on a later stage (or on the fixtures)"
        );
    }

    #[test]
    fn the_architecture_crate_table_lists_each_manifests_dependencies() {
        let text = fs::read_to_string(crates_dir().join("../ARCHITECTURE.md")).unwrap();
        let table = architecture_table(&text);
        let manifests = manifest_dependencies(&crates_dir()).unwrap();
        assert_eq!(
            table.keys().collect::<Vec<_>>(),
            manifests.keys().collect::<Vec<_>>(),
            "the table's crates"
        );
        for (name, deps) in &manifests {
            assert_eq!(&table[name], deps, "ARCHITECTURE.md's row of {name}");
        }
    }

    #[test]
    fn a_table_row_gives_the_names_of_its_last_column_before_its_note() {
        let table = architecture_table(
            "| crate | concern | depends on |\n|---|---|---|\n| `liquids-sim` | the solver | liquids-scene, glam; dev: x |\n",
        );
        assert_eq!(
            table["liquids-sim"],
            ["liquids-scene", "glam"]
                .map(String::from)
                .into_iter()
                .collect()
        );
    }

    #[test]
    fn a_planted_circle_of_three_files_is_found_once() {
        let src = temp_src("planted");
        write(
            &src,
            "lib.rs",
            "pub mod a;\npub mod b;\npub mod c;\npub use a::A;\npub struct Error;\n",
        );
        write(
            &src,
            "a.rs",
            "use crate::Error;\npub struct A(crate::b::B, Error);\n",
        );
        write(&src, "b.rs", "pub struct B(pub super::c::C);\n");
        write(
            &src,
            "c.rs",
            "pub fn f() -> usize { crate::a::size() }\npub struct C;\n",
        );
        let graph = crate_graph(&src).unwrap();
        assert_eq!(
            graph.circles(),
            vec![vec!["a.rs".to_owned(), "b.rs".into(), "c.rs".into()]]
        );
        fs::remove_dir_all(&src).unwrap();
    }

    #[test]
    fn a_circle_through_a_use_group_and_a_child_module_is_found() {
        let src = temp_src("group");
        write(&src, "lib.rs", "pub mod training;\n");
        write(
            &src,
            "training/mod.rs",
            "mod batch;\nuse batch::stack;\npub fn lock() {}\n",
        );
        write(
            &src,
            "training/batch.rs",
            "use crate::{training::{lock}};\npub fn stack() {}\n",
        );
        let graph = crate_graph(&src).unwrap();
        assert_eq!(
            graph.circles(),
            vec![vec![
                "training/batch.rs".to_owned(),
                "training/mod.rs".into()
            ]]
        );
        fs::remove_dir_all(&src).unwrap();
    }

    #[test]
    fn the_crate_root_and_test_code_make_no_circle() {
        let src = temp_src("root");
        // Every file uses the root's Error and the root re-exports them: the facade. A unit
        // test of `a` uses `b` while `b` uses `a`: test code does not count.
        write(
            &src,
            "lib.rs",
            "pub mod a;\npub mod b;\npub use a::f;\npub use b::g;\npub struct Error;\n",
        );
        write(&src, "a.rs", "use crate::Error;\npub fn f() -> Error { Error }\n#[cfg(test)]\nmod tests {\n    use crate::b::g;\n}\n");
        write(
            &src,
            "b.rs",
            "pub fn g() -> crate::Error { crate::a::f() }\n",
        );
        let graph = crate_graph(&src).unwrap();
        assert_eq!(graph.circles(), Vec::<Vec<String>>::new());
        assert!(graph.edges["b.rs"].contains("a.rs"), "{:?}", graph.edges);
        fs::remove_dir_all(&src).unwrap();
    }

    #[test]
    fn a_planted_later_stage_dependency_is_found() {
        let dir = temp_src("stages");
        write(&dir, "scene/Cargo.toml", "[package]\nname = \"liquids-scene\"\n[dependencies]\nliquids-sim = { path = \"../sim\" }\nglam = \"0.30\"\n");
        write(&dir, "sim/Cargo.toml", "[package]\nname = \"liquids-sim\"\n[dependencies]\nliquids-scene = { path = \"../scene\" }\n[dev-dependencies]\nliquids-fixtures = { path = \"../fixtures\" }\n");
        let found = later_stage_dependencies(&dir).unwrap();
        assert_eq!(
            found,
            vec![LaterStage {
                krate: "liquids-scene".into(),
                dependency: "liquids-sim".into()
            }]
        );
        fs::remove_dir_all(&dir).unwrap();
    }
}
