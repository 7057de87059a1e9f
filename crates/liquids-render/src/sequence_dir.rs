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
    /// The render configuration and camera (`crate::sequence::RenderMeta`).
    pub const META: &'static str = "meta.json";
    /// The folder of colour frames.
    pub const RGB: &'static str = "rgb";
    /// The folder of label frames.
    pub const LABELS: &'static str = "labels";
    /// The folder of depth frames.
    pub const DEPTH: &'static str = "depth";
    /// The folder of thermal frames.
    pub const THERMAL: &'static str = "thermal";
    /// The thermal rig's document (`crate::sequence::ThermalMeta`).
    pub const THERMAL_META: &'static str = "thermal.json";
    /// The thermal rig's calibration frames (`rgb.png`, `thermal.png`).
    pub const CALIBRATION: &'static str = "calibration";
    /// The colour frames as a video.
    pub const PREVIEW: &'static str = "preview.mp4";
    /// The per-frame folders every rendered sequence has.
    pub const FRAME_FOLDERS: [&'static str; 3] = [Self::RGB, Self::LABELS, Self::DEPTH];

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
        self.root.join(Self::META)
    }

    /// `thermal.json`.
    pub fn thermal_meta(&self) -> PathBuf {
        self.root.join(Self::THERMAL_META)
    }

    /// `calibration/`.
    pub fn calibration(&self) -> PathBuf {
        self.root.join(Self::CALIBRATION)
    }

    /// `preview.mp4`.
    pub fn preview(&self) -> PathBuf {
        self.root.join(Self::PREVIEW)
    }

    /// A per-frame folder by name ([`Self::RGB`], [`Self::LABELS`], ...).
    pub fn folder(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// `rgb/`.
    pub fn rgb_dir(&self) -> PathBuf {
        self.folder(Self::RGB)
    }

    /// `labels/`.
    pub fn labels_dir(&self) -> PathBuf {
        self.folder(Self::LABELS)
    }

    /// `depth/`.
    pub fn depth_dir(&self) -> PathBuf {
        self.folder(Self::DEPTH)
    }

    /// `thermal/`.
    pub fn thermal_dir(&self) -> PathBuf {
        self.folder(Self::THERMAL)
    }

    /// Colour frame `k`.
    pub fn rgb(&self, k: usize) -> PathBuf {
        self.rgb_dir().join(frame_file(k))
    }

    /// Label frame `k`.
    pub fn labels(&self, k: usize) -> PathBuf {
        self.labels_dir().join(frame_file(k))
    }

    /// Depth frame `k`.
    pub fn depth(&self, k: usize) -> PathBuf {
        self.depth_dir().join(frame_file(k))
    }

    /// Thermal frame `k`.
    pub fn thermal(&self, k: usize) -> PathBuf {
        self.thermal_dir().join(frame_file(k))
    }

    /// The frame numbers in the per-frame folder `name`, ascending: every `NNNNNN.png`
    /// ([`frame_file`]) in it; other files are not frames. Empty when the folder is absent.
    pub fn frames(&self, name: &str) -> std::io::Result<Vec<usize>> {
        let dir = self.folder(name);
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(e),
        };
        let mut out = Vec::new();
        for entry in entries {
            let name = entry?.file_name();
            let name = name.to_string_lossy();
            if let Some(k) = name
                .strip_suffix(".png")
                .filter(|s| s.len() == 6 && s.bytes().all(|b| b.is_ascii_digit()))
                .and_then(|s| s.parse().ok())
            {
                out.push(k);
            }
        }
        out.sort_unstable();
        Ok(out)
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
        assert_eq!(d.thermal_meta(), Path::new("/s/thermal.json"));
    }

    #[test]
    fn the_frames_of_a_folder_are_its_six_digit_pngs_in_order() {
        let root = std::env::temp_dir().join(format!("liquids-seqdir-{}", std::process::id()));
        let d = SequenceDir::new(&root);
        assert_eq!(d.frames(SequenceDir::RGB).unwrap(), Vec::<usize>::new());
        std::fs::create_dir_all(d.rgb_dir()).unwrap();
        for name in [
            "000012.png",
            "000003.png",
            "notes.txt",
            "12.png",
            "000004.jpg",
        ] {
            std::fs::write(d.rgb_dir().join(name), b"").unwrap();
        }
        assert_eq!(d.frames(SequenceDir::RGB).unwrap(), vec![3, 12]);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
