//! Where a panorama or a background comes from, and the names of the built-in ones.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::photo::Photo;
use super::procedural::BUILTIN;
use crate::{Error, Result};

/// Where a panorama or video comes from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// Procedural built-in number 0..7 (a room panorama, or a lab-wall video).
    Builtin(usize),
    /// A real built-in panorama (as a background: the panorama as the camera sees it, slowly
    /// panning, with people passing; see [`crate::background::backdrop`]).
    Photo(Photo),
    /// A user file (panorama: an image; video: a folder of images or a video file).
    Path(PathBuf),
}

impl Source {
    /// `"0"`..`"7"` is procedural, a real panorama's name (`courtyard`) is that photograph;
    /// anything else is a path, which must exist (write `./courtyard` for a file of that name).
    pub fn parse(what: &'static str, s: &str) -> Result<Source> {
        if let Ok(b) = s.parse::<Builtin>() {
            return Ok(b.into());
        }
        if s.parse::<usize>().is_ok() {
            return Err(Error::UnknownName {
                what,
                given: s.to_string(),
                valid: valid_names(),
            });
        }
        let p = PathBuf::from(s);
        if !p.exists() {
            return Err(Error::Io {
                path: p,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!("{what} not found (built in: {})", valid_names()),
                ),
            });
        }
        Ok(Source::Path(p))
    }

    /// The built-in it names, if any.
    pub fn builtin(&self) -> Option<Builtin> {
        match self {
            Source::Builtin(k) => Some(Builtin::Procedural(*k)),
            Source::Photo(p) => Some(Builtin::Photo(*p)),
            Source::Path(_) => None,
        }
    }
}

fn valid_names() -> String {
    format!(
        "0..{} (procedural), {} (real photographs), or a path",
        BUILTIN - 1,
        Photo::names()
    )
}

/// A built-in panorama or background as datasets and presets name it: a procedural one by
/// number (`3`), a real one by name (`"courtyard"`). In JSON and TOML it is that number or
/// that string, so old datasets, which held numbers, still read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Builtin {
    /// Procedural number 0..7.
    Procedural(usize),
    /// A real photograph.
    Photo(Photo),
}

impl Builtin {
    /// The eight procedural ones, then the eight real ones.
    pub fn all() -> Vec<Builtin> {
        (0..BUILTIN)
            .map(Builtin::Procedural)
            .chain(Photo::ALL.map(Builtin::Photo))
            .collect()
    }

    /// The eight real ones.
    pub fn photos() -> Vec<Builtin> {
        Photo::ALL.map(Builtin::Photo).to_vec()
    }

    /// Whether it exists (procedural numbers are 0..7).
    pub fn is_valid(self) -> bool {
        match self {
            Builtin::Procedural(k) => k < BUILTIN,
            Builtin::Photo(_) => true,
        }
    }
}

impl From<Builtin> for Source {
    fn from(b: Builtin) -> Source {
        match b {
            Builtin::Procedural(k) => Source::Builtin(k),
            Builtin::Photo(p) => Source::Photo(p),
        }
    }
}

impl fmt::Display for Builtin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Builtin::Procedural(k) => write!(f, "{k}"),
            Builtin::Photo(p) => f.write_str(p.name()),
        }
    }
}

impl FromStr for Builtin {
    type Err = Error;
    fn from_str(s: &str) -> Result<Builtin> {
        let b = match s.parse::<usize>() {
            Ok(k) => Some(Builtin::Procedural(k)).filter(|b| b.is_valid()),
            Err(_) => s.parse::<Photo>().ok().map(Builtin::Photo),
        };
        b.ok_or_else(|| Error::UnknownName {
            what: "built-in panorama or background",
            given: s.to_string(),
            valid: format!("0..{}, {}", BUILTIN - 1, Photo::names()),
        })
    }
}

impl Serialize for Builtin {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            Builtin::Procedural(k) => s.serialize_u64(*k as u64),
            Builtin::Photo(p) => s.serialize_str(p.name()),
        }
    }
}

impl<'de> Deserialize<'de> for Builtin {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Builtin, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Builtin;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(
                    f,
                    "a procedural number 0..{} or one of {}",
                    BUILTIN - 1,
                    Photo::names()
                )
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> std::result::Result<Builtin, E> {
                Ok(Builtin::Procedural(v as usize))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> std::result::Result<Builtin, E> {
                usize::try_from(v)
                    .map(Builtin::Procedural)
                    .map_err(|_| E::custom(format!("{v} is negative")))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> std::result::Result<Builtin, E> {
                v.parse::<Builtin>().map_err(E::custom)
            }
        }
        d.deserialize_any(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_read_as_numbers_and_names() {
        let v: Vec<Builtin> = serde_json::from_str(r#"[3, "courtyard", "7"]"#).unwrap();
        assert_eq!(
            v,
            [
                Builtin::Procedural(3),
                Builtin::Photo(Photo::Courtyard),
                Builtin::Procedural(7)
            ]
        );
        assert_eq!(serde_json::to_string(&v).unwrap(), r#"[3,"courtyard",7]"#);
        assert!(serde_json::from_str::<Builtin>(r#""beach""#).is_err());
        assert_eq!(Builtin::all().len(), 16);
        assert!(!Builtin::Procedural(8).is_valid());
    }

    #[test]
    fn sources_parse_numbers_names_and_paths() {
        assert_eq!(Source::parse("env", "3").unwrap(), Source::Builtin(3));
        assert_eq!(
            Source::parse("env", "forest").unwrap(),
            Source::Photo(Photo::Forest)
        );
        let e = Source::parse("env", "9").unwrap_err().to_string();
        assert!(e.contains("'9'") && e.contains("sunset"), "{e}");
        let e = Source::parse("env", "/no/such.exr")
            .unwrap_err()
            .to_string();
        assert!(e.contains("/no/such.exr"), "{e}");
    }
}
