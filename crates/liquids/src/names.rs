//! Clap value parsers for the libraries' named values (the `cli_names!` types), so that
//! `--help` lists the valid values and a wrong one is refused by clap with the list.

use std::str::FromStr;

use clap::builder::{PossibleValuesParser, TypedValueParser};

/// The parser of a type whose values are `all`, each spelled `name(value)`.
pub fn names<T>(all: &'static [T], name: fn(T) -> &'static str) -> impl TypedValueParser<Value = T>
where
    T: FromStr + Copy + Clone + Send + Sync + 'static,
    T::Err: std::error::Error + Send + Sync + 'static,
{
    PossibleValuesParser::new(all.iter().map(|&v| name(v))).try_map(|s| s.parse::<T>())
}

/// The parser of an argument that names a network: a path (a run, a checkpoint directory or a
/// weights file) when it exists, else a shipped network's name (`e1-lstm`, `liquids models`),
/// written out once into the cache and given as its run directory.
pub fn network(s: &str) -> Result<std::path::PathBuf, String> {
    liquids_nets::shipped::locate(std::path::Path::new(s)).map_err(|e| e.to_string())
}
