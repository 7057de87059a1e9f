//! Writing files and directories so that an interrupted run never leaves a half-written one:
//! one rule for the whole project (every crate's `write_atomic` is [`write_atomic`], and every
//! directory assembled before it appears is a [`Staged`] one).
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

/// Tags an I/O error with `path`.
fn at(path: &Path) -> impl FnOnce(std::io::Error) -> PathError + '_ {
    move |source| PathError {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` atomically (see the module doc), creating its folder if needed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PathError> {
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(at(parent))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent.join(format!(".{name}.{}.partial", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(at(&tmp))?;
    std::fs::rename(&tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        at(path)(source)
    })
}

/// What [`Staged::commit`] does with a directory already at the final path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Existing {
    /// Replace it only if it is empty (callers refuse non-empty outputs beforehand).
    ReplaceEmpty,
    /// Replace it whatever it holds (a checkpoint rewritten at the same iteration).
    Replace,
}

/// A directory assembled as `.NAME.partial/` beside its final path `NAME` and renamed into
/// place when complete, so a directory with the final name is always a finished one. A stale
/// `.NAME.partial/` of an interrupted run is removed when the next run begins it.
#[derive(Debug)]
pub struct Staged {
    out: PathBuf,
    tmp: PathBuf,
}

impl Staged {
    /// Begins `out`: creates its parent and an empty `.NAME.partial/` beside it.
    pub fn begin(out: &Path) -> Result<Staged, PathError> {
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "output".into());
        let parent = out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(at(parent))?;
        let tmp = parent.join(format!(".{name}.partial"));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(at(&tmp))?;
        }
        std::fs::create_dir(&tmp).map_err(at(&tmp))?;
        Ok(Staged {
            out: out.to_path_buf(),
            tmp,
        })
    }

    /// Where to write its contents.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Renames it to its final path, first removing what is there as `existing` allows.
    pub fn commit(self, existing: Existing) -> Result<(), PathError> {
        if self.out.exists() {
            match existing {
                Existing::ReplaceEmpty => std::fs::remove_dir(&self.out),
                Existing::Replace => std::fs::remove_dir_all(&self.out),
            }
            .map_err(at(&self.out))?;
        }
        std::fs::rename(&self.tmp, &self.out).map_err(at(&self.out))
    }

    /// Removes it (after a failure); errors are ignored, as the next run removes it anyway.
    pub fn abandon(self) {
        let _ = std::fs::remove_dir_all(&self.tmp);
    }

    /// Commits it when `result` (what filling it gave) is a success, else abandons it;
    /// returns `result`, or the commit's error.
    pub fn finish<T, E: From<PathError>>(
        self,
        result: Result<T, E>,
        existing: Existing,
    ) -> Result<T, E> {
        match result {
            Ok(v) => {
                self.commit(existing)?;
                Ok(v)
            }
            Err(e) => {
                self.abandon();
                Err(e)
            }
        }
    }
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
