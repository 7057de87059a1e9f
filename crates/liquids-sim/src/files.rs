//! Writing files so that an interrupted run never leaves a half-written one: one rule for the
//! whole project (every crate's `write_atomic` is this one).
//!
//! The bytes go to `.NAME.PID.partial` in the same folder (the process id keeps concurrent
//! shard processes apart), which is then renamed over `NAME`: a reader sees the old file, no
//! file, or the whole new one. The temporary file is removed if the rename fails.

use std::path::{Path, PathBuf};

/// An I/O failure and the path it happened on.
#[derive(Debug)]
pub struct PathError {
    /// The file or folder.
    pub path: PathBuf,
    /// What went wrong.
    pub source: std::io::Error,
}

/// Writes `bytes` to `path` atomically (see the module doc), creating its folder if needed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PathError> {
    let err = |p: &Path| {
        let p = p.to_path_buf();
        move |source| PathError { path: p, source }
    };
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(err(parent))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent.join(format!(".{name}.{}.partial", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        PathError {
            path: path.to_path_buf(),
            source,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_replaces_the_whole_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/a.json");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(dir.path().join("sub"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["a.json"]);
        // A folder in the way: the error names the file, and no temporary is left.
        let blocked = dir.path().join("sub/dir");
        std::fs::create_dir_all(blocked.join("x")).unwrap();
        let e = write_atomic(&blocked, b"x").unwrap_err();
        assert_eq!(e.path, blocked);
        assert_eq!(
            std::fs::read_dir(dir.path().join("sub")).unwrap().count(),
            2
        );
    }
}
