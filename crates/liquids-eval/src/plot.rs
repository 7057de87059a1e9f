//! Precision-recall curves as SVG: one curve per slack level, like the paper's figures.

use std::fmt::Write as _;

use crate::metric::{Accumulator, THRESHOLDS};

/// Colours of the curves, by slack level.
const COLOURS: [&str; 8] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
];

/// An SVG of precision (y) against recall (x) over the thresholds, one polyline per slack
/// (points where both are defined), with axes, a grid and a legend.
pub fn pr_svg(acc: &Accumulator, title: &str) -> String {
    let (w, h, l, r, t, b) = (640.0, 480.0, 70.0, 20.0, 40.0, 60.0);
    let (pw, ph) = (w - l - r, h - t - b);
    let x = |v: f64| l + v * pw;
    let y = |v: f64| t + (1.0 - v) * ph;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="13">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let esc = title.replace('&', "&amp;").replace('<', "&lt;");
    let _ = writeln!(
        s,
        r#"<text x="{}" y="24" text-anchor="middle" font-size="15">{esc}</text>"#,
        w / 2.0
    );
    for k in 0..=10 {
        let v = k as f64 / 10.0;
        let _ = writeln!(
            s,
            r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#ddd"/>"##,
            x(v),
            y(0.0),
            x(v),
            y(1.0)
        );
        let _ = writeln!(
            s,
            r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#ddd"/>"##,
            x(0.0),
            y(v),
            x(1.0),
            y(v)
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{v:.1}</text>"#,
            x(v),
            y(0.0) + 18.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{v:.1}</text>"#,
            x(0.0) - 6.0,
            y(v) + 4.0
        );
    }
    let _ = writeln!(
        s,
        r#"<rect x="{l}" y="{t}" width="{pw}" height="{ph}" fill="none" stroke="black"/>"#
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">recall</text>"#,
        x(0.5),
        h - 15.0
    );
    let _ = writeln!(
        s,
        r#"<text x="18" y="{:.1}" text-anchor="middle" transform="rotate(-90 18 {:.1})">precision</text>"#,
        y(0.5),
        y(0.5)
    );
    for (i, c) in acc.counts.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let pts: Vec<String> = (0..THRESHOLDS)
            .filter_map(|k| Some((c.recall(k)?, c.precision(k)?)))
            .map(|(rc, pr)| format!("{:.1},{:.1}", x(rc), y(pr)))
            .collect();
        if !pts.is_empty() {
            let _ = writeln!(
                s,
                r#"<polyline fill="none" stroke="{colour}" stroke-width="2" points="{}"/>"#,
                pts.join(" ")
            );
        }
        let ly = y(0.3) + 18.0 * i as f64;
        let _ = writeln!(
            s,
            r#"<line x1="{:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{colour}" stroke-width="3"/>"#,
            x(0.04),
            x(0.10)
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}">slack {}</text>"#,
            x(0.12),
            ly + 4.0,
            c.slack
        );
    }
    s.push_str("</svg>\n");
    s
}
