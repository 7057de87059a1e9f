//! Scoring files: PNG and .npy predictions, reports, and bad input.

use liquids_data::Target;
use liquids_eval::score::{pair_files, score_pairs, write_report};

fn label(path: &std::path::Path, w: u32, h: u32, liquid: &[(u32, u32)], visible: bool) {
    let mut img = image::RgbaImage::new(w, h);
    for &(x, y) in liquid {
        img.put_pixel(
            x,
            y,
            image::Rgba([0, 0, 255, if visible { 255 } else { 0 }]),
        );
    }
    img.save(path).unwrap();
}

#[test]
fn png_and_npy_predictions_score_and_bad_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let (labels, preds, out) = (
        dir.path().join("labels"),
        dir.path().join("preds"),
        dir.path().join("out"),
    );
    std::fs::create_dir_all(&labels).unwrap();
    std::fs::create_dir_all(&preds).unwrap();
    label(&labels.join("000000.png"), 8, 6, &[(2, 2), (3, 2)], true);
    label(&labels.join("000001.png"), 8, 6, &[(5, 4)], false);
    // Frame 0: an 8-bit PNG predicting (2,2) at 200/255; frame 1: npy predicting (5,3) at 0.9.
    let mut p = image::GrayImage::new(8, 6);
    p.put_pixel(2, 2, image::Luma([200]));
    p.save(preds.join("000000.png")).unwrap();
    let mut v = vec![0f32; 48];
    v[3 * 8 + 5] = 0.9;
    liquids_nets::npy::write(&preds.join("000001.npy"), &[6, 8], &v).unwrap();
    let pairs = pair_files(&preds, &labels).unwrap();
    let acc = score_pairs(&pairs, Target::Tracking, &[0.0, 1.0]).unwrap();
    let (s0, s1) = (&acc.counts[0], &acc.counts[1]);
    assert_eq!(acc.frames, 2);
    // t = 0.5: predicted (2,2) and (5,3); truth (2,2), (3,2), (5,4).
    assert_eq!(
        (s0.predicted[50], s0.correct[50], s0.found[50], s0.truth),
        (2, 1, 1, 3)
    );
    assert_eq!((s1.correct[50], s1.found[50]), (2, 3));
    // Detection: frame 1's liquid is hidden (A = 0), so only frame 0's truth counts.
    let det = score_pairs(&pairs, Target::Detection, &[0.0]).unwrap();
    assert_eq!(det.counts[0].truth, 2);
    let s = write_report(&acc, &out).unwrap();
    assert_eq!(s.frames, 2);
    let csv = std::fs::read_to_string(out.join("pr.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 2 * 101);
    assert!(csv.contains("1,0.50,2,2,3,3,1.000000,1.000000"), "{csv}");
    // Undefined precision is an empty cell, not a number.
    assert!(
        csv.lines()
            .any(|l| l.starts_with("0,1.00,0,0,") && l.ends_with(",,0.000000")),
        "{csv}"
    );

    // Bad input: a label outside the convention, a size mismatch, a missing prediction.
    let mut bad = image::RgbaImage::new(8, 6);
    bad.put_pixel(0, 0, image::Rgba([0, 0, 0, 100]));
    bad.save(labels.join("000001.png")).unwrap();
    let e = score_pairs(
        &pair_files(&preds, &labels).unwrap(),
        Target::Tracking,
        &[0.0],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("000001.png") && e.contains("convention"), "{e}");
    label(&labels.join("000001.png"), 9, 6, &[], true);
    let e = score_pairs(
        &pair_files(&preds, &labels).unwrap(),
        Target::Tracking,
        &[0.0],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("000001.npy") && e.contains("8x6"), "{e}");
    label(&labels.join("000002.png"), 8, 6, &[], true);
    let e = pair_files(&preds, &labels).unwrap_err().to_string();
    assert!(e.contains("000002"), "{e}");
}
