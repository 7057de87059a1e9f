//! Writes the eight real built-in panoramas as display PNGs at an exposure, to look at the
//! tone curve: `cargo run --release -p liquids-render --example panoramas -- OUT_DIR [EV]`.

use std::path::PathBuf;

use liquids_render::background::{Environment, PanoramaOptions, Photo, Source};
use liquids_render::export::write_png;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().ok_or("usage: panoramas OUT_DIR [EV]")?);
    let ev: Option<f32> = args.next().map(|s| s.parse()).transpose()?;
    std::fs::create_dir_all(&out)?;
    for p in Photo::ALL {
        let opts = PanoramaOptions {
            exposure_ev: ev,
            ..PanoramaOptions::default()
        };
        let env = Environment::load(&Source::Photo(p), &opts)?;
        let a = env.ambient;
        println!(
            "{p:>10}: ambient (display) {:.3} {:.3} {:.3}",
            a.x, a.y, a.z
        );
        write_png(&out.join(format!("{p}.png")), env.image())?;
    }
    Ok(())
}
