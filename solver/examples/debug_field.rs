#![allow(missing_docs, clippy::expect_used)]
use solver::bundle::{BundleConfig, ParameterGroups};
use solver::calibrate::{BarObservations, CalibrateConfig, ImageSize, calibrate};
use solver::synth::field::{FieldWandSettings, field_wand};
fn main() {
    let seed: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(4);
    let wand = field_wand(&FieldWandSettings { seed, ..FieldWandSettings::default() });
    let obs = BarObservations {
        cameras: wand.cameras.iter().map(ImageSize::from).collect(),
        frames: wand.frames.clone(),
        tie_points: wand.tie_points.clone(),
        ends_labelled: true,
    };
    let config = CalibrateConfig {
        bar_length_m: 0.2896,
        known_interiors: Some(wand.cameras.iter().map(|c| c.interior).collect()),
        bundle: BundleConfig { free: ParameterGroups::EXTERIOR_ONLY, image_sigma_px: std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(0.5), bar_length_sigma_m: std::env::args().nth(3).and_then(|s| s.parse().ok()).unwrap_or(1e-4), ..BundleConfig::default() },
        ..CalibrateConfig::default()
    };
    let cal = calibrate(&obs, &config, &mut |_| {}).expect("cal");
    if std::env::var("VERBOSE").is_ok() { print!("{}", cal.report_text(0.2896)); }
    let mut diffs = Vec::new();
    for (frame, _) in &cal.bar_ends {
        let views = wand.frames[*frame].clone();
        let clean = wand.clean_frames[*frame].clone();
        let ours = ();
        let len = |cams: &[solver::camera::Camera], v: &Vec<Option<[nalgebra::Point2<f64>;2]>>| {
            let end = |k: usize| {
                let rays: Vec<_> = v.iter().zip(cams).filter_map(|(view, c)| solver::intersect::Ray::from_image(c, &(*view)?[k], 1.0)).collect();
                solver::intersect::intersect(&rays).ok().map(|i| i.point_in_world)
            };
            Some((end(0)? - end(1)?).norm())
        };
        let n = views.iter().flatten().count();
        let dirty = views != clean;
        if std::env::var("VERBOSE").is_ok() { println!("frame {frame:>3}: {n} views{} ours {:.2} mm, truth-cams clean {:.2} mm, truth-cams dirty {:.2} mm", if dirty {" (gross)"} else {""},
            len(&cal.cameras, &views).unwrap_or(f64::NAN)*1e3, len(&wand.cameras, &clean).unwrap_or(f64::NAN)*1e3, len(&wand.cameras, &views).unwrap_or(f64::NAN)*1e3); }
        let _ = ours;
        if let (Some(a), Some(b)) = (len(&cal.cameras, &views), len(&wand.cameras, &clean)) { if n >= 3 { diffs.push(a - b); } }
    }
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    println!("seed {seed}: {} frames with ≥3 views, mean (ours − true) {:.3} mm", diffs.len(), mean * 1e3);
}
