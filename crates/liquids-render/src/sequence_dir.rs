//! The paths of a sequence directory: one place that spells them.
//!
//! ```text
//! SEQ_DIR/
//!   meta.json            the render configuration and camera (crate::sequence::RenderMeta)
//!   rgb/NNNNNN.png       colour, NNNNNN the simulation's frame number
//!   labels/NNNNNN.png    labels (crate::labels)
//!   depth/NNNNNN.png     16-bit depth (mm)
//!   thermal/NNNNNN.png   with a thermal camera (crate::thermal)
//!   preview.mp4, timing.json
//! ```

use std::path::{Path, PathBuf};

/// The file name of frame `k` in each per-frame folder: six digits, `.png`.
pub fn frame_file(k: usize) -> String {
    format!("{k:06}.png")
}

/// A sequence directory's paths.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SequenceDir {
    root: PathBuf,
}

impl SequenceDir {
    /// The sequence directory at `root`.
    pub fn new(root: impl Into<PathBuf>) -> SequenceDir {
        SequenceDir { root: root.into() }
    }

    /// Its root.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `meta.json`.
    pub fn meta(&self) -> PathBuf {
        self.root.join("meta.json")
    }

    /// Colour frame `k`.
    pub fn rgb(&self, k: usize) -> PathBuf {
        self.root.join("rgb").join(frame_file(k))
    }

    /// Label frame `k`.
    pub fn labels(&self, k: usize) -> PathBuf {
        self.root.join("labels").join(frame_file(k))
    }

    /// Depth frame `k`.
    pub fn depth(&self, k: usize) -> PathBuf {
        self.root.join("depth").join(frame_file(k))
    }

    /// Thermal frame `k`.
    pub fn thermal(&self, k: usize) -> PathBuf {
        self.root.join("thermal").join(frame_file(k))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_six_digit_pngs_in_their_folders() {
        let d = SequenceDir::new("/s");
        assert_eq!(d.rgb(42), Path::new("/s/rgb/000042.png"));
        assert_eq!(d.labels(0), Path::new("/s/labels/000000.png"));
        assert_eq!(d.depth(123456), Path::new("/s/depth/123456.png"));
        assert_eq!(d.thermal(7), Path::new("/s/thermal/000007.png"));
        assert_eq!(d.meta(), Path::new("/s/meta.json"));
    }
}
