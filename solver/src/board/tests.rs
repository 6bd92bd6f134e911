#[cfg(target_arch = "wasm32")]
use wasm_bindgen_test::wasm_bindgen_test as test;

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::*;
use crate::synth::board::BoardPhoto;

/// A 640 × 480 camera with barrel distortion.
fn interior() -> Interior {
    Interior {
        principal_distance_px: 600.0,
        principal_point_px: Point2::new(322.5, 236.0),
        distortion: Distortion {
            k1: -0.12,
            k2: 0.05,
            ..Distortion::default()
        },
        affinity: 0.0,
        shear: 0.0,
    }
}

/// The camera 0.6 m from the board's centre, looking at it square-on but
/// for a turn of `(about_x, about_y)` radians.
fn camera_at(photo: &BoardPhoto, about_x: f64, about_y: f64) -> Camera {
    camera_near(photo, about_x, about_y, 0.6)
}

/// [`camera_at`] at `distance_m`.
fn camera_near(photo: &BoardPhoto, about_x: f64, about_y: f64, distance_m: f64) -> Camera {
    let centre = Point3::new(
        0.5 * (photo.columns as f64 - 1.0) * photo.square_m,
        0.5 * (photo.rows as f64 - 1.0) * photo.square_m,
        0.0,
    );
    // Square-on: the camera's z along −z of the board.
    let square_on = Rotation3::from_basis_unchecked(&[Vector3::x(), -Vector3::y(), -Vector3::z()]);
    let rotation = Rotation3::from_euler_angles(about_x, about_y, 0.1) * square_on;
    let eye = centre - distance_m * (rotation * Vector3::z());
    Camera {
        name: "synthetic".into(),
        width_px: 640,
        height_px: 480,
        interior: interior(),
        world_from_camera: WorldFromCamera(Isometry3::from_parts(
            Translation3::from(eye.coords),
            UnitQuaternion::from_rotation_matrix(&rotation),
        )),
    }
}

fn small_board() -> (BoardPhoto, BoardConfig) {
    let photo = BoardPhoto {
        square_m: 0.03,
        margin_m: 0.02,
        ..BoardPhoto::default()
    };
    let config = BoardConfig::new(photo.columns, photo.rows, photo.square_m);
    (photo, config)
}

#[test]
fn the_corners_of_a_rendered_board_are_found_within_a_tenth_of_a_pixel() {
    let (photo, config) = small_board();
    let mut squared = Vec::new();
    for (k, (ax, ay)) in [(0.0, 0.0), (0.45, -0.2), (-0.3, 0.5)]
        .into_iter()
        .enumerate()
    {
        let photo = BoardPhoto {
            seed: k as u64 + 3,
            ..photo.clone()
        };
        let camera = camera_at(&photo, ax, ay);
        let (image, truth) = photo.render(&camera);
        let truth = truth.expect("in front");
        let found = detect_board(&image, &config).expect("the board is found");
        // Row by row from one of its four corners: matched by position.
        for p in &truth {
            let nearest = found
                .iter()
                .map(|q| (q - p).norm())
                .fold(f64::INFINITY, f64::min);
            squared.push(nearest * nearest);
        }
    }
    let rms = (squared.iter().sum::<f64>() / squared.len() as f64).sqrt();
    let worst = squared.iter().copied().fold(0.0, f64::max).sqrt();
    assert!(rms < 0.08 && worst < 0.15, "rms {rms} px, worst {worst} px");
}

#[test]
fn a_board_with_a_hidden_corner_or_beside_the_image_gives_no_grid() {
    let (photo, config) = small_board();
    let camera = camera_at(&photo, 0.2, 0.1);
    let (mut image, truth) = photo.render(&camera);
    let hidden = truth.expect("in front")[9];
    let width = image.width();
    for y in (hidden.y as u32).saturating_sub(6)..(hidden.y as u32 + 7) {
        for x in (hidden.x as u32).saturating_sub(6)..(hidden.x as u32 + 7) {
            image.pixels_mut()[(y * width + x) as usize] = 128;
        }
    }
    assert!(detect_board(&image, &config).is_none());
    // The wrong size of board: no grid of that size.
    assert!(detect_board(&photo.render(&camera).0, &BoardConfig::new(4, 6, 0.03)).is_none());
}

#[test]
fn views_of_a_rendered_board_give_back_the_camera() {
    let (photo, config) = small_board();
    let tilts = [
        (0.0, 0.0),
        (0.5, 0.0),
        (-0.5, 0.1),
        (0.1, 0.5),
        (0.0, -0.5),
        (0.35, 0.35),
    ];
    let views: Vec<Vec<Point2<f64>>> = tilts
        .iter()
        .enumerate()
        .map(|(k, &(ax, ay))| {
            let photo = BoardPhoto {
                seed: 10 + k as u64,
                ..photo.clone()
            };
            // Near enough for the board to reach the image's edges, where
            // the distortion shows.
            detect_board(&photo.render(&camera_near(&photo, ax, ay, 0.3)).0, &config)
                .expect("found")
        })
        .collect();
    let calibration = calibrate_intrinsics(&views, (640, 480), "cam", &config).unwrap();
    let (found, truth) = (&calibration.camera.interior, interior());
    let focal_error = (found.principal_distance_px / truth.principal_distance_px - 1.0).abs();
    let centre_error = (found.principal_point_px - truth.principal_point_px).norm();
    assert!(
        focal_error < 0.003,
        "focal off by {:.3} %",
        100.0 * focal_error
    );
    assert!(
        centre_error < 2.0,
        "principal point off by {centre_error} px"
    );
    assert!(
        (found.distortion.k1 - truth.distortion.k1).abs() < 0.02,
        "{found:?}"
    );
    assert!(calibration.rms_px < 0.1, "{} px", calibration.rms_px);
    assert_eq!(calibration.view_rms_px.len(), tilts.len());
    assert_eq!(calibration.termination, Termination::Converged);
    let sigma = |name: &str| {
        calibration
            .interior_sigmas
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, s)| *s)
    };
    // The error is within a few of its own σ.
    assert!(centre_error < 5.0 * sigma("u0").unwrap().hypot(sigma("v0").unwrap()).max(0.05));
}

#[test]
fn bad_boards_and_views_are_refused_by_name() {
    let config = BoardConfig::new(4, 7, 0.06);
    let view = config
        .board_points_m()
        .iter()
        .map(|p| Point2::new(p.x * 1000.0, p.y * 1000.0))
        .collect::<Vec<_>>();
    let short = vec![view[..27].to_vec(), view.clone()];
    assert_eq!(
        calibrate_intrinsics(&short, (640, 480), "c", &config).unwrap_err(),
        BoardError::CornerCount {
            view: 0,
            found: 27,
            expected: 28
        }
    );
    assert_eq!(
        calibrate_intrinsics(std::slice::from_ref(&view), (640, 480), "c", &config).unwrap_err(),
        BoardError::TooFewViews {
            found: 1,
            needed: 2
        }
    );
    let square = BoardConfig::new(5, 5, 0.06);
    assert!(matches!(
        calibrate_intrinsics(&[], (640, 480), "c", &square),
        Err(BoardError::Config(_))
    ));
    let mut unknown = config.clone();
    unknown.free.push("focal".into());
    let error = calibrate_intrinsics(&[], (640, 480), "c", &unknown)
        .unwrap_err()
        .to_string();
    assert!(error.contains("\"focal\""), "{error}");
    let mut nan = view.clone();
    nan[3].x = f64::NAN;
    assert!(matches!(
        calibrate_intrinsics(&[nan, view.clone()], (640, 480), "c", &config),
        Err(BoardError::BadView { view: 0, .. })
    ));
    // Views that are all the same square-on picture determine no camera.
    let same = vec![view.clone(), view];
    assert!(calibrate_intrinsics(&same, (640, 480), "c", &config).is_err());
}
