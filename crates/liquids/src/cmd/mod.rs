//! One module per subcommand.

pub mod render;
pub mod simulate;
pub mod validate;
