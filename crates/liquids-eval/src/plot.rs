//! Figures as a small display list (polylines, rectangles, text), rendered both to SVG and,
//! by our own rasteriser and embedded font, to an RGB image, so the two agree in size and
//! layout; and the precision-recall figure: one curve per slack level, like the paper's
//! figures 5 and 6.

use std::fmt::Write as _;

use image::RgbImage;

use crate::metric::{Accumulator, THRESHOLDS};
use crate::raster::{self, Anchor, Colour};

/// Colours of the curves, by slack level (matplotlib's "tab10").
pub const COLOURS: [Colour; 8] = [
    [0x1f, 0x77, 0xb4],
    [0xff, 0x7f, 0x0e],
    [0x2c, 0xa0, 0x2c],
    [0xd6, 0x27, 0x28],
    [0x94, 0x67, 0xbd],
    [0x8c, 0x56, 0x4b],
    [0xe3, 0x77, 0xc2],
    [0x7f, 0x7f, 0x7f],
];

/// One drawing operation.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A stroked open polyline (a line when it has two points), round caps and joins.
    Polyline {
        /// Its points, in pixels.
        points: Vec<[f64; 2]>,
        /// Stroke width in pixels.
        width: f64,
        /// Stroke colour.
        colour: Colour,
    },
    /// A rectangle, filled and/or stroked.
    Rect {
        /// Left edge.
        x: f64,
        /// Top edge.
        y: f64,
        /// Width.
        width: f64,
        /// Height.
        height: f64,
        /// Fill colour.
        fill: Option<Colour>,
        /// Stroke colour and width.
        stroke: Option<(Colour, f64)>,
    },
    /// A line of text in the embedded font (13 pixels).
    Text {
        /// Anchor point on the baseline.
        x: f64,
        /// Baseline.
        y: f64,
        /// The text (printable ASCII; other characters draw as `?`).
        text: String,
        /// Where `(x, y)` lies along the text.
        anchor: Anchor,
        /// Turned 90 degrees counter-clockwise about `(x, y)` (reads upwards).
        vertical: bool,
        /// Colour.
        colour: Colour,
    },
}

/// A figure: a size, a background and shapes drawn in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Background colour.
    pub background: Colour,
    /// The shapes, back to front.
    pub shapes: Vec<Shape>,
}

fn hex(c: Colour) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

impl Figure {
    /// An empty figure on `background`.
    pub fn new(width: u32, height: u32, background: Colour) -> Figure {
        Figure {
            width,
            height,
            background,
            shapes: Vec::new(),
        }
    }

    /// Adds a line from `a` to `b`.
    pub fn line(&mut self, a: [f64; 2], b: [f64; 2], width: f64, colour: Colour) {
        self.shapes.push(Shape::Polyline {
            points: vec![a, b],
            width,
            colour,
        });
    }

    /// Adds horizontal text.
    pub fn text(&mut self, x: f64, y: f64, text: &str, anchor: Anchor, colour: Colour) {
        self.shapes.push(Shape::Text {
            x,
            y,
            text: text.to_string(),
            anchor,
            vertical: false,
            colour,
        });
    }

    /// Text read bottom to top, centred on `(x, y)` (an axis label).
    pub fn vertical_text(&mut self, x: f64, y: f64, text: &str, colour: Colour) {
        self.shapes.push(Shape::Text {
            x,
            y,
            text: text.to_string(),
            anchor: Anchor::Middle,
            vertical: true,
            colour,
        });
    }

    /// The 1-pixel frame of a plot area, top-left `(l, t)`, `pw x ph`, on whole pixels.
    pub fn frame(&mut self, l: f64, t: f64, pw: f64, ph: f64, colour: Colour) {
        self.shapes.push(Shape::Rect {
            x: crisp(l),
            y: crisp(t),
            width: pw,
            height: ph,
            fill: None,
            stroke: Some((colour, 1.0)),
        });
    }

    /// The figure as SVG (text in DejaVu Sans 13 px where the viewer has it).
    pub fn to_svg(&self) -> String {
        let (w, h) = (self.width, self.height);
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, Verdana, sans-serif" font-size="13">"#
        );
        let _ = writeln!(
            s,
            r#"<rect width="{w}" height="{h}" fill="{}"/>"#,
            hex(self.background)
        );
        for shape in &self.shapes {
            match shape {
                Shape::Polyline {
                    points,
                    width,
                    colour,
                } => {
                    let pts: Vec<String> = points
                        .iter()
                        .map(|p| format!("{:.2},{:.2}", p[0], p[1]))
                        .collect();
                    let _ = writeln!(
                        s,
                        r#"<polyline fill="none" stroke="{}" stroke-width="{width}" stroke-linecap="round" stroke-linejoin="round" points="{}"/>"#,
                        hex(*colour),
                        pts.join(" ")
                    );
                }
                Shape::Rect {
                    x,
                    y,
                    width,
                    height,
                    fill,
                    stroke,
                } => {
                    let fill = fill.map_or("none".to_string(), hex);
                    let stroke = stroke.map_or(String::new(), |(c, sw)| {
                        format!(r#" stroke="{}" stroke-width="{sw}""#, hex(c))
                    });
                    let _ = writeln!(
                        s,
                        r#"<rect x="{x:.2}" y="{y:.2}" width="{width:.2}" height="{height:.2}" fill="{fill}"{stroke}/>"#
                    );
                }
                Shape::Text {
                    x,
                    y,
                    text,
                    anchor,
                    vertical,
                    colour,
                } => {
                    let anchor = match anchor {
                        Anchor::Start => "start",
                        Anchor::Middle => "middle",
                        Anchor::End => "end",
                    };
                    let turn = if *vertical {
                        format!(r#" transform="rotate(-90 {x:.2} {y:.2})""#)
                    } else {
                        String::new()
                    };
                    let _ = writeln!(
                        s,
                        r#"<text x="{x:.2}" y="{y:.2}" text-anchor="{anchor}" fill="{}"{turn}>{}</text>"#,
                        hex(*colour),
                        escape(text)
                    );
                }
            }
        }
        s.push_str("</svg>\n");
        s
    }

    /// The figure rasterised (anti-aliased, the embedded font).
    pub fn to_image(&self) -> RgbImage {
        let mut img = raster::canvas(self.width, self.height, self.background);
        for shape in &self.shapes {
            match shape {
                Shape::Polyline {
                    points,
                    width,
                    colour,
                } => raster::polyline(&mut img, points, *width, *colour),
                Shape::Rect {
                    x,
                    y,
                    width,
                    height,
                    fill,
                    stroke,
                } => {
                    if let Some(c) = fill {
                        raster::fill_rect(&mut img, *x, *y, *width, *height, *c);
                    }
                    if let Some((c, sw)) = stroke {
                        let (x1, y1) = (x + width, y + height);
                        let ring = [[*x, *y], [x1, *y], [x1, y1], [*x, y1], [*x, *y]];
                        raster::polyline(&mut img, &ring, *sw, *c);
                    }
                }
                Shape::Text {
                    x,
                    y,
                    text,
                    anchor,
                    vertical,
                    colour,
                } => raster::text(&mut img, *x, *y, text, *anchor, *vertical, *colour),
            }
        }
        img
    }
}

/// The centre of the pixel holding `v`, so that one-pixel lines are crisp.
fn crisp(v: f64) -> f64 {
    v.floor() + 0.5
}

/// Precision (y) against recall (x) over the thresholds, one polyline per slack (points where
/// both are defined), with axes, a grid and a legend.
pub fn pr_figure(acc: &Accumulator, title: &str) -> Figure {
    let (w, h, l, r, t, b) = (640.0, 480.0, 70.0, 20.0, 40.0, 60.0);
    let (pw, ph) = (w - l - r, h - t - b);
    let x = |v: f64| l + v * pw;
    let y = |v: f64| t + (1.0 - v) * ph;
    let (black, grey) = ([0; 3], [0xdd; 3]);
    let mut f = Figure::new(w as u32, h as u32, [255; 3]);
    f.text(w / 2.0, 24.0, title, Anchor::Middle, black);
    for k in 0..=10 {
        let v = k as f64 / 10.0;
        let (gx, gy) = (crisp(x(v)), crisp(y(v)));
        f.line([gx, y(0.0)], [gx, y(1.0)], 1.0, grey);
        f.line([x(0.0), gy], [x(1.0), gy], 1.0, grey);
        f.text(
            x(v),
            y(0.0) + 18.0,
            &format!("{v:.1}"),
            Anchor::Middle,
            black,
        );
        f.text(
            x(0.0) - 6.0,
            y(v) + 4.0,
            &format!("{v:.1}"),
            Anchor::End,
            black,
        );
    }
    f.frame(l, t, pw, ph, black);
    f.text(x(0.5), h - 15.0, "recall", Anchor::Middle, black);
    f.vertical_text(22.0, y(0.5), "precision", black);
    for (i, c) in acc.counts.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let pts: Vec<[f64; 2]> = (0..THRESHOLDS)
            .filter_map(|k| Some((c.recall(k)?, c.precision(k)?)))
            .map(|(rc, pr)| [x(rc), y(pr)])
            .collect();
        if !pts.is_empty() {
            f.shapes.push(Shape::Polyline {
                points: pts,
                width: 2.0,
                colour,
            });
        }
        let ly = y(0.3) + 18.0 * i as f64;
        f.line([x(0.04), ly], [x(0.10), ly], 3.0, colour);
        f.text(
            x(0.12),
            ly + 4.0,
            &format!("slack {}", c.slack),
            Anchor::Start,
            black,
        );
    }
    f
}

/// [`pr_figure`] as SVG.
pub fn pr_svg(acc: &Accumulator, title: &str) -> String {
    pr_figure(acc, title).to_svg()
}

/// One panel of [`curves_figure`]: its frame, grid and axis labels; returns the point mapping.
#[allow(clippy::too_many_arguments)]
fn panel(
    f: &mut Figure,
    (l, t, pw, ph): (f64, f64, f64, f64),
    x_max: f64,
    y_max: f64,
    y_label: &str,
    x_label: Option<&str>,
) -> impl Fn(f64, f64) -> [f64; 2] {
    let (black, grey) = ([0; 3], [0xdd; 3]);
    for k in 0..=5 {
        let v = k as f64 / 5.0;
        let gy = crisp(t + (1.0 - v) * ph);
        f.line([l, gy], [l + pw, gy], 1.0, grey);
        f.text(l - 6.0, gy + 4.0, &tick(v * y_max), Anchor::End, black);
        let gx = crisp(l + v * pw);
        f.line([gx, t], [gx, t + ph], 1.0, grey);
        if x_label.is_some() {
            f.text(gx, t + ph + 18.0, &tick(v * x_max), Anchor::Middle, black);
        }
    }
    f.frame(l, t, pw, ph, black);
    f.vertical_text(l - 48.0, t + ph / 2.0, y_label, black);
    if let Some(xl) = x_label {
        f.text(l + pw / 2.0, t + ph + 38.0, xl, Anchor::Middle, black);
    }
    move |x: f64, y: f64| {
        [
            l + (x / x_max).clamp(0.0, 1.0) * pw,
            t + (1.0 - (y / y_max).clamp(0.0, 1.0)) * ph,
        ]
    }
}

/// A scored series: a 2-pixel line through the points (when there are two or more) and a
/// 5-pixel square at each.
fn series(f: &mut Figure, points: Vec<[f64; 2]>, colour: Colour) {
    let squares: Vec<Shape> = points
        .iter()
        .map(|p| Shape::Rect {
            x: p[0] - 2.5,
            y: p[1] - 2.5,
            width: 5.0,
            height: 5.0,
            fill: Some(colour),
            stroke: None,
        })
        .collect();
    if points.len() > 1 {
        f.shapes.push(Shape::Polyline {
            points,
            width: 2.0,
            colour,
        });
    }
    f.shapes.extend(squares);
}

/// A scatter plot of point groups (a legend entry and a colour of [`COLOURS`] each), with a
/// line at y = 0: e.g. errors against the amount requested. Axes span the points (y
/// symmetric about 0).
pub fn scatter_figure(
    title: &str,
    (x_label, y_label): (&str, &str),
    groups: &[(String, Vec<[f64; 2]>)],
) -> Figure {
    let (w, h, l, r, t, b) = (640.0, 420.0, 80.0, 20.0, 44.0, 60.0);
    let (pw, ph) = (w - l - r, h - t - b);
    let (black, grey) = ([0; 3], [0xdd; 3]);
    let mut f = Figure::new(w as u32, h as u32, [255; 3]);
    f.text(w / 2.0, 24.0, title, Anchor::Middle, black);
    let pts = groups.iter().flat_map(|g| g.1.iter());
    let x_data = pts.clone().map(|p| p[0]).fold(0.0f64, f64::max).max(1e-9);
    let y_data = pts.map(|p| p[1].abs()).fold(0.0f64, f64::max).max(1e-9);
    // Round ticks: a step of 1, 2, 2.5 or 5 times a power of ten, the axes whole steps.
    let (x_step, y_step) = (nice_step(x_data / 4.0), nice_step(y_data / 3.0));
    let x_max = x_step * (x_data * 1.05 / x_step).ceil();
    let y_max = y_step * (y_data * 1.1 / y_step).ceil();
    let at = move |x: f64, y: f64| {
        [
            l + (x / x_max).clamp(0.0, 1.0) * pw,
            t + (0.5 - 0.5 * (y / y_max).clamp(-1.0, 1.0)) * ph,
        ]
    };
    let (nx, ny) = (
        (x_max / x_step).round() as i64,
        (y_max / y_step).round() as i64,
    );
    for k in 0..=nx {
        let x = k as f64 * x_step;
        let gx = crisp(at(x, 0.0)[0]);
        f.line([gx, t], [gx, t + ph], 1.0, grey);
        f.text(gx, t + ph + 18.0, &tick(x), Anchor::Middle, black);
    }
    for k in -ny..=ny {
        let y = k as f64 * y_step;
        let gy = crisp(at(0.0, y)[1]);
        f.line([l, gy], [l + pw, gy], 1.0, grey);
        f.text(l - 6.0, gy + 4.0, &tick(y), Anchor::End, black);
    }
    f.line(at(0.0, 0.0), at(x_max, 0.0), 1.0, black);
    f.frame(l, t, pw, ph, black);
    f.vertical_text(l - 52.0, t + ph / 2.0, y_label, black);
    f.text(l + pw / 2.0, t + ph + 40.0, x_label, Anchor::Middle, black);
    for (k, (name, points)) in groups.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        for p in points {
            let [x, y] = at(p[0], p[1]);
            f.shapes.push(Shape::Rect {
                x: x - 3.0 + 2.0 * k as f64,
                y: y - 3.0,
                width: 6.0,
                height: 6.0,
                fill: Some(c),
                stroke: None,
            });
        }
        let y = t + 14.0 + 18.0 * k as f64;
        f.line([l + 12.0, y], [l + 30.0, y], 5.0, c);
        f.text(l + 36.0, y + 4.0, name, Anchor::Start, black);
    }
    f
}

/// The smallest of 1, 2, 2.5 and 5 times a power of ten that is at least `v` (> 0).
fn nice_step(v: f64) -> f64 {
    let p = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|&s| s >= v * (1.0 - 1e-12))
        .unwrap_or(10.0 * p)
}

/// A tick label: up to three significant digits.
fn tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 10.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Learning curves of a run: the training loss (each iteration, and its running mean over
/// a tenth of the run), the held-out loss and the training subset's loss on top; the
/// held-out and training-subset best F1 at slack 2 below; against iterations. The gap between
/// the training subset and the held-out one is what the network fails to generalise.
pub fn curves_figure(metrics: &[liquids_nets::run_dir::Metric], title: &str) -> Figure {
    let (w, h, l, r) = (640.0, 480.0, 80.0, 20.0);
    let pw = w - l - r;
    let black = [0; 3];
    let mut f = Figure::new(w as u32, h as u32, [255; 3]);
    f.text(w / 2.0, 24.0, title, Anchor::Middle, black);
    let x_max = metrics
        .iter()
        .map(|m| m.iteration)
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let losses = metrics
        .iter()
        .flat_map(|m| [Some(m.loss), m.heldout_loss, m.train_subset_loss])
        .flatten()
        .filter(|v| v.is_finite());
    let y_max = (losses.fold(0.0f64, f64::max) * 1.1).max(1e-6);
    let top = panel(&mut f, (l, 40.0, pw, 180.0), x_max, y_max, "loss", None);
    let (light, blue, orange, green) = ([0xc6, 0xdb, 0xef], COLOURS[0], COLOURS[1], COLOURS[2]);
    let raw: Vec<[f64; 2]> = metrics
        .iter()
        .map(|m| top(m.iteration as f64, m.loss))
        .collect();
    if raw.len() > 1 {
        f.shapes.push(Shape::Polyline {
            points: raw,
            width: 1.0,
            colour: light,
        });
    }
    let window = (metrics.len() / 10).max(1);
    let mean: Vec<[f64; 2]> = (0..metrics.len())
        .map(|i| {
            let lo = i.saturating_sub(window - 1);
            let part = &metrics[lo..=i];
            let m = part.iter().map(|m| m.loss).sum::<f64>() / part.len() as f64;
            top(metrics[i].iteration as f64, m)
        })
        .collect();
    if mean.len() > 1 {
        f.shapes.push(Shape::Polyline {
            points: mean,
            width: 2.0,
            colour: blue,
        });
    }
    let held: Vec<[f64; 2]> = metrics
        .iter()
        .filter_map(|m| Some(top(m.iteration as f64, m.heldout_loss?)))
        .collect();
    series(&mut f, held, orange);
    let purple = COLOURS[4];
    let train_subset: Vec<[f64; 2]> = metrics
        .iter()
        .filter_map(|m| Some(top(m.iteration as f64, m.train_subset_loss?)))
        .collect();
    series(&mut f, train_subset, purple);
    for (k, (name, c)) in [
        ("training (running mean)", blue),
        ("held-out", orange),
        ("training subset", purple),
    ]
    .iter()
    .enumerate()
    {
        let y = 58.0 + 18.0 * k as f64;
        f.line([w - r - 190.0, y], [w - r - 170.0, y], 3.0, *c);
        f.text(w - r - 164.0, y + 4.0, name, Anchor::Start, black);
    }
    let bottom = panel(
        &mut f,
        (l, 250.0, pw, 170.0),
        x_max,
        1.0,
        "best F1 (slack 2)",
        Some("iteration"),
    );
    let scored: Vec<&liquids_nets::run_dir::Metric> = metrics
        .iter()
        .filter(|m| m.heldout_loss.is_some())
        .collect();
    let f1: Vec<[f64; 2]> = scored
        .iter()
        .map(|m| bottom(m.iteration as f64, m.heldout_f1.unwrap_or(0.0)))
        .collect();
    series(&mut f, f1, green);
    let train_f1: Vec<[f64; 2]> = scored
        .iter()
        .filter(|m| m.train_subset_loss.is_some())
        .map(|m| bottom(m.iteration as f64, m.train_subset_f1.unwrap_or(0.0)))
        .collect();
    let trained = !train_f1.is_empty();
    series(&mut f, train_f1, purple);
    if !scored.is_empty() {
        let entries: &[(&str, Colour)] = if trained {
            &[("held-out", green), ("training subset", purple)]
        } else {
            &[("held-out", green)]
        };
        for (k, (name, c)) in entries.iter().enumerate() {
            let y = 262.0 + 18.0 * k as f64;
            f.line([l + 10.0, y], [l + 30.0, y], 3.0, *c);
            f.text(l + 36.0, y + 4.0, name, Anchor::Start, black);
        }
    }
    if scored.is_empty() {
        f.text(
            l + pw / 2.0,
            335.0,
            "not scored during training (--eval-every)",
            Anchor::Middle,
            [0x80; 3],
        );
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    fn acc() -> Accumulator {
        let mut a = Accumulator::new(&[0.0, 2.0]);
        let (w, h) = (16, 12);
        let truth: Vec<bool> = (0..w * h).map(|i| i % w < 8 && i / w > 3).collect();
        let prob: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 / w as f32).collect();
        a.add(&prob, &truth, w, h);
        a
    }

    #[test]
    fn curves_draw_training_and_held_out_and_say_when_nothing_was_scored() {
        use liquids_nets::run_dir::Metric;
        let m = |i: usize, held: bool| Metric {
            iteration: i,
            loss: 1.0 / i as f64,
            its_per_s: 1.0,
            seconds: i as f64,
            heldout_loss: held.then_some(0.8 / i as f64),
            heldout_f1: held.then_some(0.1 * i as f64 / 10.0),
            train_subset_loss: held.then_some(0.5 / i as f64),
            train_subset_f1: held.then_some(0.2 * i as f64 / 10.0),
        };
        let with: Vec<Metric> = (1..=40).map(|i| m(i, i % 10 == 0)).collect();
        let svg = curves_figure(&with, "run").to_svg();
        assert!(
            svg.contains("best F1")
                && svg.contains("training subset")
                && !svg.contains("not scored"),
            "{svg}"
        );
        // Width-2 curves: the running mean, the held-out and training-subset losses and F1s.
        assert_eq!(svg.matches(r#"stroke-width="2""#).count(), 5);
        let without: Vec<Metric> = (1..=40).map(|i| m(i, false)).collect();
        let svg = curves_figure(&without, "run").to_svg();
        assert!(svg.contains("not scored"));
        assert_eq!(svg.matches(r#"stroke-width="2""#).count(), 1);
        let img = curves_figure(&without, "run").to_image();
        assert_eq!(img.dimensions(), (640, 480));
    }

    #[test]
    fn the_svg_and_the_png_have_the_same_size_and_shapes() {
        let f = pr_figure(&acc(), "title");
        let svg = f.to_svg();
        assert!(
            svg.starts_with(r#"<svg xmlns="http://www.w3.org/2000/svg" width="640" height="480""#)
        );
        let img = f.to_image();
        assert_eq!(img.dimensions(), (640, 480));
        // One polyline element per shape polyline, one text per text.
        let lines = f
            .shapes
            .iter()
            .filter(|s| matches!(s, Shape::Polyline { .. }))
            .count();
        assert_eq!(svg.matches("<polyline").count(), lines);
        assert!(svg.contains(">precision</text>") && svg.contains("rotate(-90"));
        // The curves' colours are in the raster.
        for c in &COLOURS[..2] {
            assert!(img.pixels().any(|p| p.0 == *c), "{c:?}");
        }
    }

    #[test]
    fn the_svg_escapes_text() {
        let mut f = Figure::new(10, 10, [255; 3]);
        f.text(1.0, 1.0, "a<b & \"c\"", Anchor::Start, [0; 3]);
        assert!(f.to_svg().contains(">a&lt;b &amp; &quot;c&quot;</text>"));
    }

    #[test]
    fn grid_lines_are_crisp_one_pixel_lines() {
        let img = pr_figure(&Accumulator::new(&[0.0]), "").to_image();
        // The left axis at x = 70: a full-black column, white beside it in the plot.
        assert_eq!(img.get_pixel(70, 200).0, [0; 3]);
        assert_eq!(img.get_pixel(71, 200).0, [255; 3]);
        assert_eq!(img.get_pixel(125, 200).0, [0xdd; 3]);
    }
}
