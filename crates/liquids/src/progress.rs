//! Progress bars (indicatif), silent with `--quiet`.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `total` items of `unit`, hidden when `quiet`.
pub fn bar(total: u64, unit: &str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(total);
    let template = format!("{{prefix}} [{{elapsed_precise}}] {{bar:32}} {{pos}}/{{len}} {unit} {{per_sec}} ETA {{eta}} {{msg}}");
    if let Ok(style) = ProgressStyle::with_template(&template) {
        pb.set_style(style);
    }
    pb
}
