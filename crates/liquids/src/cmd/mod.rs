//! One module per subcommand.

pub mod bench;
pub mod compare;
pub mod dataset;
pub mod eval;
pub mod experiment;
pub mod generate;
pub mod models;
pub mod pour;
pub mod predict;
pub mod real;
pub mod render;
pub mod simulate;
pub mod train;
pub mod validate;
