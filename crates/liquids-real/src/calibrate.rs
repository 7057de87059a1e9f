//! Registering the thermal camera to the RGB camera: a homography of the table plane from
//! thermal pixels to RGB pixels, from point pairs (clicked, in a CSV) or from the corners of a
//! heated checkerboard found in both images; RANSAC, then least squares on the inliers.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::corners::{find_board, CornerConfig};
use crate::homography::{ransac, Homography, Point};
use crate::media::read_gray;
use crate::{io_err, Error, Result};

/// Format of a calibration file.
pub const FORMAT: &str = "liquids-calibration/1";

/// Settings of a calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// Inner corners of the checkerboard along its two sides (9 x 7 squares: `[8, 6]`).
    pub board: [usize; 2],
    /// RANSAC inlier threshold (RGB pixels).
    pub ransac_px: f64,
    /// Largest RANSAC samples drawn.
    pub iterations: usize,
    /// Refuse the calibration when the RMS reprojection error of its inliers exceeds this
    /// (RGB pixels).
    pub max_error_px: f64,
    /// Fewest inlier pairs accepted.
    pub min_inliers: usize,
    /// Seed of the RANSAC samples.
    pub seed: u64,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            board: [8, 6],
            ransac_px: 3.0,
            iterations: 2000,
            max_error_px: 1.5,
            min_inliers: 6,
            seed: 0,
        }
    }
}

/// A calibration (`CALIB.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// [`FORMAT`].
    pub format: String,
    /// Code that made it.
    pub code_version: String,
    /// Thermal pixel to RGB pixel on the table plane (row-major 3 x 3, continuous pixel
    /// coordinates with the image's top-left corner at (0, 0)).
    pub thermal_to_rgb: Homography,
    /// RGB image size (pixels).
    pub rgb_size: [usize; 2],
    /// Thermal image size (pixels).
    pub thermal_size: [usize; 2],
    /// Where the pairs came from (`checkerboard 8x6` or the CSV file).
    pub source: String,
    /// The RGB and thermal images.
    pub images: [String; 2],
    /// Point pairs.
    pub points: usize,
    /// RANSAC inliers among them.
    pub inliers: usize,
    /// RMS reprojection error of the inliers (RGB pixels).
    pub rms_px: f64,
    /// Largest reprojection error of the inliers (RGB pixels).
    pub max_px: f64,
    /// The settings.
    pub config: CalibrationConfig,
}

/// Reads point pairs `thermal_x,thermal_y,rgb_x,rgb_y` (a header line allowed; `#` comments).
pub fn read_points(path: &Path) -> Result<(Vec<Point>, Vec<Point>)> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let (mut t, mut r) = (Vec::new(), Vec::new());
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<&str> = line.split(',').map(str::trim).collect();
        let nums: Option<Vec<f64>> = v.iter().map(|s| s.parse::<f64>().ok()).collect();
        match nums {
            Some(x) if x.len() == 4 && x.iter().all(|v| v.is_finite()) => {
                t.push([x[0], x[1]]);
                r.push([x[2], x[3]]);
            }
            _ if n == 0 && v.len() == 4 => continue, // header
            _ => {
                return Err(Error::File {
                    path: path.to_path_buf(),
                    what: format!(
                        "line {}: expected thermal_x,thermal_y,rgb_x,rgb_y, found '{line}'",
                        n + 1
                    ),
                })
            }
        }
    }
    Ok((t, r))
}

/// Checks that `h` maps the thermal image to a convex, unflipped quadrilateral of finite,
/// non-negligible area (a degenerate homography folds, flips or collapses the plane).
pub fn check_homography(h: &Homography, thermal: [usize; 2], rgb: [usize; 2]) -> Result<()> {
    let (w, ht) = (thermal[0] as f64, thermal[1] as f64);
    let corners = [[0.0, 0.0], [w, 0.0], [w, ht], [0.0, ht]];
    let q: Option<Vec<Point>> = corners.iter().map(|p| h.apply(*p)).collect();
    let degenerate = |why: String| {
        Err(Error::Calibration(format!(
            "degenerate homography {:?}: {why}",
            h.0
        )))
    };
    let Some(q) = q else {
        return degenerate("it sends a corner of the thermal image to infinity".into());
    };
    let cross = |a: Point, b: Point, c: Point| {
        (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
    };
    let turns: Vec<f64> = (0..4)
        .map(|i| cross(q[i], q[(i + 1) % 4], q[(i + 2) % 4]))
        .collect();
    if !turns.iter().all(|&t| t > 0.0) {
        return degenerate(
            "the thermal image maps to a folded or mirrored quadrilateral (check the pairs' order)"
                .into(),
        );
    }
    let area: f64 = 0.5
        * (0..4)
            .map(|i| q[i][0] * q[(i + 1) % 4][1] - q[(i + 1) % 4][0] * q[i][1])
            .sum::<f64>();
    let rgb_area = (rgb[0] * rgb[1]) as f64;
    if !(area.is_finite() && area > 1e-3 * rgb_area && area < 1e4 * rgb_area) {
        return degenerate(format!(
            "the thermal image maps to {area:.1} square pixels of a {}x{} image",
            rgb[0], rgb[1]
        ));
    }
    Ok(())
}

/// Estimates the calibration from pairs `thermal[i] -> rgb[i]`.
pub fn from_pairs(
    thermal: &[Point],
    rgb: &[Point],
    sizes: ([usize; 2], [usize; 2]),
    source: String,
    images: [String; 2],
    cfg: &CalibrationConfig,
) -> Result<Calibration> {
    if thermal.len() < 4 || thermal.len() != rgb.len() {
        return Err(Error::Calibration(format!(
            "{} point pairs: a homography needs at least 4",
            thermal.len().min(rgb.len())
        )));
    }
    let fit = ransac(thermal, rgb, cfg.ransac_px, cfg.iterations, cfg.seed).ok_or_else(|| {
        Error::Calibration(format!(
            "no 4 of the {} pairs give a homography (points collinear or repeated)",
            thermal.len()
        ))
    })?;
    let inl: Vec<f64> = fit
        .errors
        .iter()
        .zip(&fit.inliers)
        .filter(|(_, &i)| i)
        .map(|(e, _)| *e)
        .collect();
    if inl.len() < cfg.min_inliers.max(4) {
        return Err(Error::Calibration(format!(
            "only {} of {} pairs agree within {} px (at least {} needed)",
            inl.len(),
            thermal.len(),
            cfg.ransac_px,
            cfg.min_inliers.max(4)
        )));
    }
    check_homography(&fit.h, sizes.1, sizes.0)?;
    let rms = (inl.iter().map(|e| e * e).sum::<f64>() / inl.len() as f64).sqrt();
    let max = inl.iter().cloned().fold(0.0, f64::max);
    if rms > cfg.max_error_px {
        return Err(Error::Calibration(format!(
            "RMS reprojection error {rms:.2} px exceeds the limit {} px ({} inliers of {}); \
             recapture the board or click more careful pairs",
            cfg.max_error_px,
            inl.len(),
            thermal.len()
        )));
    }
    Ok(Calibration {
        format: FORMAT.into(),
        code_version: crate::CODE_VERSION.into(),
        thermal_to_rgb: fit.h,
        rgb_size: sizes.0,
        thermal_size: sizes.1,
        source,
        images,
        points: thermal.len(),
        inliers: inl.len(),
        rms_px: rms,
        max_px: max,
        config: cfg.clone(),
    })
}

/// Calibrates from an RGB and a thermal image of the table: from the pairs in `points`, or
/// from the corners of the checkerboard found in both.
pub fn calibrate(
    rgb: &Path,
    thermal: &Path,
    points: Option<&Path>,
    cfg: &CalibrationConfig,
) -> Result<Calibration> {
    let (gr, gt) = (read_gray(rgb)?, read_gray(thermal)?);
    let sizes = ([gr.width, gr.height], [gt.width, gt.height]);
    let images = [rgb.display().to_string(), thermal.display().to_string()];
    if let Some(p) = points {
        let (t, r) = read_points(p)?;
        let outside = |q: &Point, s: [usize; 2]| {
            !(q[0] >= 0.0 && q[1] >= 0.0 && q[0] <= s[0] as f64 && q[1] <= s[1] as f64)
        };
        if let Some(k) = (0..t.len()).find(|&k| outside(&t[k], sizes.1) || outside(&r[k], sizes.0))
        {
            return Err(Error::File {
                path: p.to_path_buf(),
                what: format!(
                    "pair {} ({:?} -> {:?}) lies outside the images ({}x{} thermal, {}x{} RGB)",
                    k + 1,
                    t[k],
                    r[k],
                    sizes.1[0],
                    sizes.1[1],
                    sizes.0[0],
                    sizes.0[1]
                ),
            });
        }
        return from_pairs(&t, &r, sizes, p.display().to_string(), images, cfg);
    }
    let cc = CornerConfig::new(cfg.board);
    let (r, rr) = find_board(&gr, &cc).map_err(|what| Error::File {
        path: rgb.to_path_buf(),
        what,
    })?;
    let (t, rt) = find_board(&gt, &cc).map_err(|what| Error::File {
        path: thermal.to_path_buf(),
        what: format!("{what} (not enough usable points for a calibration)"),
    })?;
    if rr != rt {
        return Err(Error::Calibration(format!(
            "the board's rows run along different sides in the two images ({rr} and {rt} \
             corners per row): hold it less rotated, or click pairs (--points)"
        )));
    }
    from_pairs(
        &t,
        &r,
        sizes,
        format!("checkerboard {}x{}", cfg.board[0], cfg.board[1]),
        images,
        cfg,
    )
}

impl Calibration {
    /// Writes it as JSON, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::File {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
        liquids_data::generate::write_atomic(path, text.as_bytes())?;
        Ok(())
    }

    /// Reads a calibration file.
    pub fn read(path: &Path) -> Result<Calibration> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let c: Calibration = serde_json::from_str(&text).map_err(|e| Error::File {
            path: path.to_path_buf(),
            what: format!("not a calibration file: {e}"),
        })?;
        if c.format != FORMAT {
            return Err(Error::File {
                path: path.to_path_buf(),
                what: format!("format '{}' is not {FORMAT}", c.format),
            });
        }
        check_homography(&c.thermal_to_rgb, c.thermal_size, c.rgb_size).map_err(|e| {
            Error::File {
                path: path.to_path_buf(),
                what: e.to_string(),
            }
        })?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mirrored_or_collapsed_homography_is_degenerate() {
        let mirror = Homography([-1.0, 0.0, 100.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        assert!(check_homography(&mirror, [100, 80], [100, 80]).is_err());
        let tiny = Homography([1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1.0]);
        assert!(check_homography(&tiny, [100, 80], [100, 80]).is_err());
        assert!(check_homography(&Homography::IDENTITY, [100, 80], [100, 80]).is_ok());
    }

    #[test]
    fn too_few_or_inconsistent_pairs_are_refused_with_the_reason() {
        let cfg = CalibrationConfig::default();
        let s = ([100, 80], [100, 80]);
        let e = from_pairs(
            &[[0.0, 0.0]; 3],
            &[[0.0, 0.0]; 3],
            s,
            "x".into(),
            Default::default(),
            &cfg,
        )
        .unwrap_err();
        assert!(e.to_string().contains("at least 4"), "{e}");
        // Scattered pairs with no common homography.
        let t: Vec<Point> = (0..10)
            .map(|i| [(i * 37 % 100) as f64, (i * 53 % 80) as f64])
            .collect();
        let r: Vec<Point> = (0..10)
            .map(|i| [(i * 71 % 100) as f64, (i * 13 % 80) as f64])
            .collect();
        let e = from_pairs(&t, &r, s, "x".into(), Default::default(), &cfg).unwrap_err();
        assert!(e.to_string().contains("agree within"), "{e}");
    }

    #[test]
    fn the_points_csv_takes_a_header_and_names_a_bad_line() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("p.csv");
        std::fs::write(
            &p,
            "thermal_x,thermal_y,rgb_x,rgb_y\n1,2,3,4\n# c\n5,6,7,8\n",
        )
        .unwrap();
        let (t, r) = read_points(&p).unwrap();
        assert_eq!(
            (t, r),
            (vec![[1.0, 2.0], [5.0, 6.0]], vec![[3.0, 4.0], [7.0, 8.0]])
        );
        std::fs::write(&p, "1,2,3,4\n5,6,x,8\n").unwrap();
        assert!(read_points(&p).unwrap_err().to_string().contains("line 2"));
    }
}
