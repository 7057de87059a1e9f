//! The cross-engine benchmark for people: `REPORT.md` and the picture grids.

use std::path::{Path, PathBuf};

use liquids_data::Target;

use super::config::{Network, CELLS};
use super::results::Results;
use crate::grid::{compose_grid, read_selection};
use crate::{write_png, Error, Result};

/// The grids: for each task among the networks, `grid-<task>.png`: per cell, the first
/// network of that task's first selected frames (its sequences' frames with the most
/// liquid) with the heatmap of every network of the task, the cells stacked and titled.
/// Returns the file names.
pub(crate) fn write_grids(out: &Path, nets: &[(&Network, Target, PathBuf)]) -> Result<Vec<String>> {
    let mut tasks: Vec<Target> = Vec::new();
    for (_, t, _) in nets {
        if !tasks.contains(t) {
            tasks.push(*t);
        }
    }
    let mut names = Vec::new();
    for task in tasks {
        let group: Vec<&Network> = nets.iter().filter(|n| n.1 == task).map(|n| n.0).collect();
        let name = format!("grid-{}.png", task.name());
        write_grid(out, task, &group, &out.join(&name))?;
        names.push(name);
    }
    Ok(names)
}

fn write_grid(out: &Path, task: Target, nets: &[&Network], path: &Path) -> Result<()> {
    let mut blocks = Vec::new();
    for cell in CELLS {
        let first = out.join("eval").join(cell.name).join(&nets[0].name);
        let rows = read_selection(&first).ok_or_else(|| Error::File {
            path: first.join("selected"),
            what: "no selected frames".into(),
        })?;
        let rows: Vec<_> = rows.into_iter().filter(|r| r.liquid).take(2).collect();
        let columns: Vec<(String, PathBuf)> = nets
            .iter()
            .map(|n| {
                (
                    n.name.clone(),
                    out.join("eval")
                        .join(cell.name)
                        .join(&n.name)
                        .join("selected"),
                )
            })
            .collect();
        let img = compose_grid(
            &out.join("cells").join(cell.name),
            task.truth(),
            &rows,
            &columns,
        )?;
        blocks.push((cell, img));
    }
    let head = 18u32;
    let width = blocks.iter().map(|b| b.1.width()).max().unwrap_or(1);
    let height: u32 = blocks.iter().map(|b| b.1.height() + head).sum();
    let mut img = crate::raster::canvas(width, height, [255; 3]);
    let mut y = 0u32;
    for (cell, b) in &blocks {
        let title = format!(
            "{}: solver {}, renderer {}",
            cell.name,
            cell.solver(),
            cell.renderer()
        );
        crate::raster::text(
            &mut img,
            6.0,
            (y + 14) as f64,
            &title,
            crate::raster::Anchor::Start,
            false,
            [0; 3],
        );
        image::imageops::replace(&mut img, b, 0, (y + head) as i64);
        y += b.height() + head;
    }
    write_png(&image::DynamicImage::ImageRgb8(img), path)
}

fn f3(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.3}"))
}

fn ci(v: Option<[f64; 2]>) -> String {
    v.map_or(String::new(), |[a, b]| format!(" ({a:.3} .. {b:.3})"))
}

/// `REPORT.md`.
pub fn report(r: &Results) -> String {
    let mut s = String::from("# Cross-engine benchmark\n\n");
    s.push_str(&format!(
        "Best F1 at slack {} px with 95 % intervals over the {} held-out sequences ({}); in \
         brackets the ratio to the ours-ours cell. Labels are ours, of the geometry each frame \
         shows.\n\n",
        r.slack,
        r.sequences.len(),
        r.sequences.join(", ")
    ));
    s.push_str("| network | task | in-domain (its test split) |");
    for c in &r.cells {
        s.push_str(&format!(" {} |", c.cell));
    }
    s.push_str("\n|---|---|---|");
    s.push_str(&"---|".repeat(r.cells.len()));
    s.push('\n');
    for n in &r.networks {
        s.push_str(&format!(
            "| {} | {} | {} |",
            n.network,
            n.task,
            f3(n.in_domain_best_f1)
        ));
        for c in &n.cells {
            let ratio = c
                .ratio_to_ours
                .filter(|_| c.cell != "ours-ours")
                .map_or(String::new(), |x| format!(" [{x:.2}]"));
            s.push_str(&format!(
                " {}{}{} |",
                f3(c.best_f1),
                ci(c.best_f1_ci95),
                ratio
            ));
        }
        s.push('\n');
    }
    s.push_str("\nCells:\n\n");
    for c in &r.cells {
        s.push_str(&format!(
            "- `{}`: solver {}, renderer {}\n",
            c.cell, c.solver, c.renderer
        ));
    }
    if !r.margins.is_empty() {
        s.push_str(
            "\nTemporal networks against their CNN (paired intervals of the difference):\n\n",
        );
        s.push_str("| cell | network | CNN | difference | 95 % interval | verdict |\n|---|---|---|---|---|---|\n");
        for m in &r.margins {
            s.push_str(&format!(
                "| {} | {} | {} | {} |{} | {} |\n",
                m.cell,
                m.network,
                m.cnn,
                m.difference.map_or("-".into(), |x| format!("{x:+.3}")),
                ci(m.ci95),
                m.verdict.map_or("-", |v| v.words())
            ));
        }
    }
    s.push_str("\nThe foreign solver's pours (fraction of the liquid at the last frame, ours / SPlisHSPlasH's):\n\n| simulation | particles | in target | in source | leaked particles | SPlisHSPlasH s |\n|---|---|---|---|---|---|\n");
    for p in &r.foreign_pours {
        s.push_str(&format!(
            "| {} | {} | {:.2} / {:.2} | {:.2} / {:.2} | {} | {:.0} |\n",
            p.sim,
            p.particles,
            p.in_target[0],
            p.in_target[1],
            p.in_source[0],
            p.in_source[1],
            p.leaked_particles,
            p.wall_time_s
        ));
    }
    for g in &r.grids {
        s.push_str(&format!("\n![{g}]({g})\n"));
    }
    s
}
