//! The eight real panoramas built in: Blender's studio-light worlds by Greg Zaal (HDRI Haven),
//! CC0, 1024x512 OpenEXR (origin, licence and how they were re-encoded:
//! `crates/liquids-render/assets/panoramas/README.md`). They are compiled into the binary, so
//! `--env courtyard` works wherever the program is.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// One of the eight real built-in panoramas.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[allow(missing_docs)]
pub enum Photo {
    City,
    Courtyard,
    Forest,
    Interior,
    Night,
    Studio,
    Sunrise,
    Sunset,
}

impl Photo {
    /// All eight, in name order.
    pub const ALL: [Photo; 8] = [
        Photo::City,
        Photo::Courtyard,
        Photo::Forest,
        Photo::Interior,
        Photo::Night,
        Photo::Studio,
        Photo::Sunrise,
        Photo::Sunset,
    ];

    /// Its name (`courtyard`).
    pub fn name(self) -> &'static str {
        match self {
            Photo::City => "city",
            Photo::Courtyard => "courtyard",
            Photo::Forest => "forest",
            Photo::Interior => "interior",
            Photo::Night => "night",
            Photo::Studio => "studio",
            Photo::Sunrise => "sunrise",
            Photo::Sunset => "sunset",
        }
    }

    /// Its position in [`Photo::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The OpenEXR file's bytes.
    pub fn exr(self) -> &'static [u8] {
        macro_rules! pano {
            ($f:literal) => {
                include_bytes!(concat!("../../assets/panoramas/", $f, ".exr"))
            };
        }
        match self {
            Photo::City => pano!("city"),
            Photo::Courtyard => pano!("courtyard"),
            Photo::Forest => pano!("forest"),
            Photo::Interior => pano!("interior"),
            Photo::Night => pano!("night"),
            Photo::Studio => pano!("studio"),
            Photo::Sunrise => pano!("sunrise"),
            Photo::Sunset => pano!("sunset"),
        }
    }

    /// The names, comma-separated (for help and error messages).
    pub fn names() -> String {
        Photo::ALL.map(Photo::name).join(", ")
    }
}

impl fmt::Display for Photo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Photo {
    type Err = Error;
    fn from_str(s: &str) -> Result<Photo> {
        Photo::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| Error::UnknownName {
                what: "real panorama",
                given: s.to_string(),
                valid: Photo::names(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_every_file_is_an_exr() {
        for (k, p) in Photo::ALL.into_iter().enumerate() {
            assert_eq!(p.index(), k);
            assert_eq!(p.name().parse::<Photo>().unwrap(), p);
            assert_eq!(
                &p.exr()[..4],
                &[0x76, 0x2f, 0x31, 0x01],
                "{p}: OpenEXR magic"
            );
        }
        let e = "beach".parse::<Photo>().unwrap_err().to_string();
        assert!(e.contains("'beach'") && e.contains("courtyard"), "{e}");
    }
}
