//! 2-D keypoints of a pose detector as observations of the fit: a landmark
//! fixed on the body ([`BodyPoint`], placed by
//! [`crate::formats::keypoints::LANDMARKS_ON_BODY`]) seen by a calibrated
//! camera at a pixel.
//!
//! ## Residual
//!
//! Per keypoint two residuals, the reprojection error in `u` and in `v`:
//!
//! ```text
//! r = (uv_obs − π_c(x(S))) / σ,     x(S) = T_joint(S) · local
//! ```
//!
//! `π_c` the projection of camera `c` ([`crate::camera`], with its
//! distortion), `x(S)` the landmark's world position. A landmark behind the
//! camera (or on its principal plane) gives no residual.
//!
//! ## Jacobian
//!
//! `∂r/∂s = −(∂π/∂x) (∂x/∂s) / σ`: `∂π/∂x` (2×3, px/m) is
//! [`crate::camera::Projection::d_point`] and `∂x/∂s` the carried point's
//! columns ([`crate::body::Kinematics::point_columns`]: a rotation about
//! world axis `a` through `p` gives `a × (x − p)`, a root translation its
//! axis, a shape value in an offset the offset's world direction). The
//! gradient written is the model's, `(∂π/∂x) (∂x/∂s) / σ`, as
//! [`Residual`] holds; it is tested against central differences.
//!
//! ## σ from the detector's confidence
//!
//! `σ = σ₀ / min(c, 1)` for a keypoint of confidence `c`; keypoints with
//! `c < c_min` are left out ([`KeypointConfig`]). Weighting each
//! reprojection row by the confidence is Pose2Sim's weighted triangulation
//! (its DLT rows are multiplied by the likelihood, which is a σ inversely
//! proportional to it), and `c_min` its likelihood threshold's default.
//!
//! ## Outliers
//!
//! The fit down-weights every residual beyond
//! [`super::FitConfig::huber_threshold`] σ by Huber's loss, but Huber's cost
//! still grows linearly and its pull stays constant: a left wrist detected
//! on the right wrist (a swap, the commonest gross error of these
//! detectors) would drag the arm across the body. So, as the attractors do,
//! a keypoint whose reprojection error exceeds
//! [`KeypointObservations::cutoff_sigma`] σ saturates: both residuals keep
//! their direction at that length and lose their gradient, a bounded cost
//! (`cutoff²` before Huber) that pulls nothing. The cutoff must exceed the
//! start's error: a start far off (not the few degrees of a tracked
//! sequence) wants a wide cutoff first, then a narrower one, as
//! [`super::attractors::fit_annealed`] does.
//!
//! ## What keypoints determine
//!
//! The hips' keypoints lie on the pelvis's tilt axis, and nothing marks the
//! spine between the hips and the neck: the pelvis's tilt and the spine's
//! flexion trade against each other, and with them the hips' and
//! shoulders' flexions measured from them, so the fit's report names those
//! undetermined (held by the prior). So are a limb's twist where the joint
//! below it is straight, and the hands' angles without hand keypoints
//! (MediaPipe has them).

use nalgebra::{Point2, Vector2};
use thiserror::Error;

use super::{BodyState, ObservationType, Posed, Residual};
use crate::body::{BodyModel, PoseLengthError};
use crate::camera::Camera;
pub use crate::formats::keypoints::BodyPoint;
use crate::formats::keypoints::Keypoints2d;

/// How keypoints become observations. Units in the names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeypointConfig {
    /// `σ₀`: the σ of a keypoint of confidence 1, pixels. The default, 3 px,
    /// is a typical error of current detectors (OpenPose, RTMPose) at a
    /// person a few hundred pixels tall, not a measurement: set it from
    /// the detector and the resolution at hand.
    pub sigma_px: f64,
    /// `c_min`: keypoints of lower confidence are left out. The default,
    /// 0.3, is Pose2Sim's `likelihood_threshold_triangulation`.
    pub min_confidence: f64,
    /// Reprojection errors beyond this many σ saturate (see the module
    /// documentation). The default, 20 (60 px at the default σ₀), is far
    /// beyond the noise (Huber's threshold is 3 σ) and beyond a start a few
    /// degrees off, and below a swap of the wrists or the feet: a body's
    /// width, 0.3–0.5 m, is 100–200 px at a person 700 px tall.
    pub cutoff_sigma: f64,
}

impl Default for KeypointConfig {
    fn default() -> Self {
        Self {
            sigma_px: 3.0,
            min_confidence: 0.3,
            cutoff_sigma: 20.0,
        }
    }
}

impl KeypointConfig {
    /// The σ of a keypoint of `confidence`, pixels: `σ₀ / min(c, 1)`, or
    /// `None` below [`Self::min_confidence`].
    #[must_use]
    pub fn sigma_of(&self, confidence: f64) -> Option<f64> {
        (confidence >= self.min_confidence && confidence > 0.0)
            .then(|| self.sigma_px / confidence.min(1.0))
    }
}

/// One keypoint seen by one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeypointObservation {
    /// The camera (an index into [`KeypointObservations::cameras`]).
    pub camera: usize,
    /// The landmark on the body.
    pub point: BodyPoint,
    /// Where the camera saw it, image pixels.
    pub observed_px: Point2<f64>,
    /// Its σ per coordinate, pixels.
    pub sigma_px: f64,
}

/// Keypoints of one person in one frame, seen by calibrated cameras.
#[derive(Clone, Debug)]
pub struct KeypointObservations<'a> {
    /// The cameras.
    pub cameras: &'a [Camera],
    /// The keypoints.
    pub observations: Vec<KeypointObservation>,
    /// Reprojection errors beyond this many σ saturate.
    pub cutoff_sigma: f64,
}

/// One camera's detections of the person to fit.
#[derive(Clone, Copy, Debug)]
pub struct KeypointView<'a> {
    /// The camera (an index into the cameras).
    pub camera: usize,
    /// Its detections in the frame.
    pub keypoints: &'a Keypoints2d,
    /// Which of [`Keypoints2d::people`] is the person.
    pub person: usize,
}

/// Why detections could not become observations.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum KeypointObservationError {
    /// A view of a camera the rig does not have.
    #[error("view {view}: camera {camera}, but the rig has {cameras}")]
    Camera {
        /// The view's index.
        view: usize,
        /// Its camera.
        camera: usize,
        /// The rig's cameras.
        cameras: usize,
    },
    /// A view of a person its frame does not have.
    #[error("view {view}: person {person}, but the frame has {people}")]
    Person {
        /// The view's index.
        view: usize,
        /// The person asked for.
        person: usize,
        /// The people detected.
        people: usize,
    },
    /// A person with another count of keypoints than the layout.
    #[error("view {view}: {found} keypoints where the layout has {expected}")]
    Layout {
        /// The view's index.
        view: usize,
        /// The person's keypoints.
        found: usize,
        /// The layout's landmarks.
        expected: usize,
    },
    /// A setting out of its range.
    #[error("keypoint config: {0}")]
    Config(&'static str),
}

impl<'a> KeypointObservations<'a> {
    /// The observations of `views`: every keypoint whose landmark the
    /// layout places on `model` ([`crate::formats::keypoints::KeypointLayout::body_points`])
    /// and whose confidence reaches [`KeypointConfig::min_confidence`],
    /// with its σ by [`KeypointConfig::sigma_of`].
    ///
    /// # Errors
    /// A view of a camera or person that is not there, a person whose
    /// keypoints do not match the layout, a config whose σ is not positive,
    /// whose `min_confidence` is not in `(0, 1]` or whose cutoff is not
    /// positive.
    pub fn from_views(
        model: &BodyModel,
        cameras: &'a [Camera],
        views: &[KeypointView<'_>],
        config: &KeypointConfig,
    ) -> Result<Self, KeypointObservationError> {
        if !(config.sigma_px > 0.0 && config.sigma_px.is_finite()) {
            return Err(KeypointObservationError::Config(
                "sigma_px must be a positive number",
            ));
        }
        if !(config.min_confidence > 0.0 && config.min_confidence <= 1.0) {
            return Err(KeypointObservationError::Config(
                "min_confidence must be in (0, 1]",
            ));
        }
        if config.cutoff_sigma.is_nan() || config.cutoff_sigma <= 0.0 {
            return Err(KeypointObservationError::Config(
                "cutoff_sigma must be positive",
            ));
        }
        let mut observations = Vec::new();
        for (view_index, view) in views.iter().enumerate() {
            if view.camera >= cameras.len() {
                return Err(KeypointObservationError::Camera {
                    view: view_index,
                    camera: view.camera,
                    cameras: cameras.len(),
                });
            }
            let person =
                view.keypoints
                    .people
                    .get(view.person)
                    .ok_or(KeypointObservationError::Person {
                        view: view_index,
                        person: view.person,
                        people: view.keypoints.people.len(),
                    })?;
            let points = view.keypoints.layout.body_points(model);
            if person.len() != points.len() {
                return Err(KeypointObservationError::Layout {
                    view: view_index,
                    found: person.len(),
                    expected: points.len(),
                });
            }
            for (keypoint, point) in person.iter().zip(points) {
                let (Some(keypoint), Some(point)) = (keypoint, point) else {
                    continue;
                };
                let finite = keypoint.position_px.coords.iter().all(|v| v.is_finite());
                if let Some(sigma_px) = config.sigma_of(keypoint.confidence)
                    && finite
                {
                    observations.push(KeypointObservation {
                        camera: view.camera,
                        point,
                        observed_px: keypoint.position_px,
                        sigma_px,
                    });
                }
            }
        }
        Ok(Self {
            cameras,
            observations,
            cutoff_sigma: config.cutoff_sigma,
        })
    }

    /// Per observation, its reprojection error on the body in `state`,
    /// pixels (`None` where the landmark is behind its camera, or the
    /// observation names a camera or joint that is not there).
    ///
    /// # Errors
    /// A state of another length than the model's.
    pub fn reprojection_errors_px(
        &self,
        model: &BodyModel,
        state: &BodyState,
    ) -> Result<Vec<Option<f64>>, PoseLengthError> {
        let kinematics = model.forward(&state.shape, &state.pose)?;
        Ok(self
            .observations
            .iter()
            .map(|observation| {
                let frame = kinematics.world_from_joint.get(observation.point.joint)?;
                let camera = self.cameras.get(observation.camera)?;
                let projected = camera.project(&(frame * observation.point.local_m))?;
                Some((observation.observed_px - projected).norm())
            })
            .collect())
    }
}

impl ObservationType for KeypointObservations<'_> {
    fn name(&self) -> &'static str {
        "keypoints"
    }

    fn residuals(&self, posed: &Posed<'_>, out: &mut Vec<Residual>) {
        let (model, kinematics) = (posed.model, posed.kinematics);
        let projectors: Vec<_> = self.cameras.iter().map(Camera::projector).collect();
        for observation in &self.observations {
            let joint = observation.point.joint;
            let (Some(projector), Some(frame)) = (
                projectors.get(observation.camera),
                kinematics.world_from_joint.get(joint),
            ) else {
                continue;
            };
            if joint >= model.joints.len() {
                continue;
            }
            let point_world = frame * observation.point.local_m;
            let Some(projection) = projector.project_with_jacobians(&point_world) else {
                continue;
            };
            let sigma = observation.sigma_px;
            let residual: Vector2<f64> = (observation.observed_px - projection.uv_px) / sigma;
            let length = residual.norm();
            if length > self.cutoff_sigma {
                let saturated = residual * (self.cutoff_sigma / length);
                for value in [saturated.x, saturated.y] {
                    out.push(Residual {
                        value,
                        gradient: Vec::new(),
                    });
                }
                continue;
            }
            let d_uv = projection.d_point / sigma;
            let (mut gradient_u, mut gradient_v) = (Vec::with_capacity(32), Vec::with_capacity(32));
            kinematics.point_columns(model, joint, &point_world, |index, d_point| {
                let d = d_uv * d_point;
                gradient_u.push((index, d.x));
                gradient_v.push((index, d.y));
            });
            out.push(Residual {
                value: residual.x,
                gradient: gradient_u,
            });
            out.push(Residual {
                value: residual.y,
                gradient: gradient_v,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    use super::super::{FitConfig, FitSolution, determined_angle_rms, fit};
    use super::*;
    use crate::body::DofKind;
    use crate::camera::Distortion;
    use crate::formats::keypoints::{Keypoint, KeypointLayout, landmark_on_body};
    // The same generator on every target (rand's SceneRng is another on
    // 32-bit wasm), so that the figures below are the ones measured.
    use crate::synth::{SceneRng, SynthConfig, SyntheticScene};

    /// Four HD cameras (1920 × 1080 px, principal distance 1500 px: a
    /// person 3.8 m away is 700 px tall) on a 140° arc around the volume's
    /// centre, at 1.4 and 0.4 m alternately, with barrel distortion.
    fn cameras() -> Vec<Camera> {
        SyntheticScene::new(SynthConfig {
            camera_count: 4,
            width_px: 1920,
            height_px: 1080,
            principal_distance_px: 1500.0,
            distortion: Distortion {
                k1: -0.12,
                k2: 0.03,
                k3: 0.0,
                p1: 4e-4,
                p2: -3e-4,
            },
            ..SynthConfig::default()
        })
        .cameras()
        .to_vec()
    }

    /// The standard body standing on the ground, every rotation within
    /// ±`spread_rad` of rest (inside its limits, knees bent forward), turned
    /// and moved a little.
    fn posed(model: &BodyModel, spread_rad: f64, rng: &mut SceneRng) -> BodyState {
        let mut state = BodyState::standard(model);
        for (k, dof) in model.dofs.iter().enumerate() {
            let (low, high) = dof.limits;
            let low = if dof.name.ends_with("Leg.flex") {
                0.0
            } else {
                low
            };
            state.pose[k] = match dof.kind {
                DofKind::Translation(_) => rng.random_range(-0.2..0.2),
                DofKind::Rotation(_) if dof.name == "Hips.heading" => rng.random_range(-0.8..0.8),
                DofKind::Rotation(_) => {
                    rng.random_range(low.max(-spread_rad)..high.min(spread_rad))
                }
            };
        }
        state.pose[model.dof_index("Hips.z").unwrap()] += 0.95;
        state
    }

    /// The HALPE-26 keypoints of `state` as `camera` sees them: exact, every
    /// confidence 0.9, `None` outside the image or behind the camera.
    fn seen(model: &BodyModel, state: &BodyState, camera: &Camera) -> Vec<Option<Keypoint>> {
        let kinematics = model.forward(&state.shape, &state.pose).unwrap();
        KeypointLayout::Halpe26
            .body_points(model)
            .iter()
            .map(|point| {
                let point = point.expect("HALPE-26 is placed");
                let uv =
                    camera.project(&(kinematics.world_from_joint[point.joint] * point.local_m))?;
                let inside = (-0.5..f64::from(camera.width_px) - 0.5).contains(&uv.x)
                    && (-0.5..f64::from(camera.height_px) - 0.5).contains(&uv.y);
                inside.then_some(Keypoint {
                    position_px: uv,
                    confidence: 0.9,
                })
            })
            .collect()
    }

    #[test]
    fn the_reprojection_gradient_matches_central_differences() {
        use nalgebra::{DMatrix, DVector};

        use crate::lsq::check::{central_differences, compare};
        let model = BodyModel::standard();
        let mut rng = SceneRng::seed_from_u64(7);
        let mut state = posed(&model, 0.4, &mut rng);
        state.pose[model.dof_index("LeftLeg.flex").unwrap()] = 0.9;
        for value in &mut state.shape {
            *value *= rng.random_range(0.95..1.05);
        }
        let cameras = cameras();
        // The big toe below a bent knee (a point off its joint's origin,
        // five joints down the chain), a wrist and the nose, in every
        // camera, seen a few pixels off.
        let observations: Vec<KeypointObservation> = ["LBigToe", "RWrist", "nose"]
            .iter()
            .flat_map(|name| {
                let point = landmark_on_body(&model, name).unwrap();
                (0..cameras.len()).map(move |camera| (point, camera))
            })
            .map(|(point, camera)| {
                let kinematics = model.forward(&state.shape, &state.pose).unwrap();
                let uv = cameras[camera]
                    .project(&(kinematics.world_from_joint[point.joint] * point.local_m))
                    .unwrap();
                KeypointObservation {
                    camera,
                    point,
                    observed_px: uv + Vector2::new(3.0, -2.0),
                    sigma_px: 1.5,
                }
            })
            .collect();
        let observations = KeypointObservations {
            cameras: &cameras,
            observations,
            cutoff_sigma: f64::INFINITY,
        };
        super::super::assert_gradient_matches(&model, &state, &observations);
        // Every residual, u and v, in every camera.
        let n_pose = model.dofs.len();
        let unknowns = n_pose + model.standard_shape.len();
        let residuals_at = |x: &DVector<f64>| -> Vec<Residual> {
            let state = BodyState {
                pose: x.rows(0, n_pose).iter().copied().collect(),
                shape: x.rows(n_pose, unknowns - n_pose).iter().copied().collect(),
            };
            let kinematics = model.forward(&state.shape, &state.pose).unwrap();
            let mut out = Vec::new();
            observations.residuals(
                &Posed {
                    model: &model,
                    state: &state,
                    kinematics: &kinematics,
                },
                &mut out,
            );
            out
        };
        let x = DVector::from_iterator(unknowns, state.pose.iter().chain(&state.shape).copied());
        let residuals = residuals_at(&x);
        assert_eq!(residuals.len(), 2 * 3 * cameras.len());
        let mut analytic = DMatrix::zeros(residuals.len(), unknowns);
        for (i, r) in residuals.iter().enumerate() {
            for &(j, g) in &r.gradient {
                analytic[(i, j)] -= g;
            }
        }
        let numerical = central_differences(
            &mut |x| {
                DVector::from_iterator(residuals.len(), residuals_at(x).iter().map(|r| r.value))
            },
            &x,
        );
        let worst = compare(&analytic, &numerical).unwrap_or_else(|| panic!("shapes"));
        assert!(worst.relative < 1e-6, "{worst:?}");
    }

    #[test]
    fn behind_a_camera_no_residual_and_a_far_detection_saturates() {
        let model = BodyModel::standard();
        let state = posed(&model, 0.2, &mut SceneRng::seed_from_u64(3));
        let kinematics = model.forward(&state.shape, &state.pose).unwrap();
        let posed = Posed {
            model: &model,
            state: &state,
            kinematics: &kinematics,
        };
        let mut cameras = cameras();
        // A camera turned away from the body.
        let eye = cameras[0].world_from_camera.centre_in_world();
        cameras.push(Camera {
            world_from_camera: crate::camera::WorldFromCamera::look_at(
                eye,
                eye + (eye - nalgebra::Point3::new(0.0, 0.0, 1.0)),
            )
            .unwrap(),
            ..cameras[0].clone()
        });
        let point = landmark_on_body(&model, "LWrist").unwrap();
        let world = kinematics.world_from_joint[point.joint] * point.local_m;
        let at = |camera: usize, offset_px: Vector2<f64>| KeypointObservation {
            camera,
            point,
            observed_px: cameras[camera]
                .project(&world)
                .unwrap_or(Point2::new(400.0, 300.0))
                + offset_px,
            sigma_px: 2.0,
        };
        let observations = KeypointObservations {
            cameras: &cameras,
            observations: vec![
                at(4, Vector2::zeros()),
                at(1, Vector2::new(120.0, -90.0)),
                at(2, Vector2::new(6.0, 8.0)),
                // A camera the rig does not have: skipped, no panic.
                KeypointObservation {
                    camera: 9,
                    ..at(2, Vector2::zeros())
                },
            ],
            cutoff_sigma: 10.0,
        };
        let mut out = Vec::new();
        observations.residuals(&posed, &mut out);
        // Camera 4 sees nothing (behind it); camera 1's detection 150 px
        // off is 75 σ: held at 10 σ in its direction, no pull; camera 2's
        // 10 px (5 σ) is an ordinary residual.
        assert_eq!(out.len(), 4);
        let saturated = Vector2::new(out[0].value, out[1].value);
        assert!((saturated.norm() - 10.0).abs() < 1e-12);
        assert!((saturated.x / saturated.y + 120.0 / 90.0).abs() < 1e-9);
        assert!(out[0].gradient.is_empty() && out[1].gradient.is_empty());
        assert!((out[2].value - 3.0).abs() < 1e-9 && (out[3].value - 4.0).abs() < 1e-9);
        assert!(!out[2].gradient.is_empty());
        let errors = observations.reprojection_errors_px(&model, &state).unwrap();
        assert_eq!(errors[0], None);
        assert!((errors[1].unwrap() - 150.0).abs() < 1e-9);
        assert_eq!(errors[3], None);
    }

    #[test]
    #[allow(
        clippy::too_many_lines,
        reason = "the confidences, the σ, then each refusal"
    )]
    fn views_become_observations_by_their_confidence() {
        let model = BodyModel::standard();
        let state = posed(&model, 0.2, &mut SceneRng::seed_from_u64(5));
        let cameras = cameras();
        let mut person = seen(&model, &state, &cameras[1]);
        person[0] = person[0].map(|k| Keypoint {
            confidence: 0.2,
            ..k
        });
        person[5] = person[5].map(|k| Keypoint {
            confidence: 0.5,
            ..k
        });
        person[6] = person[6].map(|k| Keypoint {
            confidence: 1.7,
            ..k
        });
        person[7] = None;
        let frame = Keypoints2d {
            layout: KeypointLayout::Halpe26,
            people: vec![vec![None; 26], person],
            frame_label: None,
        };
        let config = KeypointConfig::default();
        let view = KeypointView {
            camera: 1,
            keypoints: &frame,
            person: 1,
        };
        let observations =
            KeypointObservations::from_views(&model, &cameras, &[view], &config).unwrap();
        // 26, less one below 0.3 and one not detected.
        assert_eq!(observations.observations.len(), 24);
        let sigma_of = |name: &str| {
            let point = landmark_on_body(&model, name).unwrap();
            observations
                .observations
                .iter()
                .find(|o| o.point == point)
                .map(|o| o.sigma_px)
        };
        assert_eq!(sigma_of("nose"), None);
        assert_eq!(sigma_of("left_shoulder"), Some(6.0));
        assert_eq!(
            sigma_of("right_shoulder"),
            Some(3.0),
            "confidence above 1 counts as 1"
        );
        assert!((sigma_of("left_knee").unwrap() - 3.0 / 0.9).abs() < 1e-12);
        assert!(observations.observations.iter().all(|o| o.camera == 1));
        // On the truth every reprojection error is 0.
        let errors = observations.reprojection_errors_px(&model, &state).unwrap();
        assert!(errors.iter().all(|e| e.unwrap() < 1e-9));
        // Views that are not there, and settings out of range.
        let refused = |view: KeypointView<'_>, config: &KeypointConfig| {
            KeypointObservations::from_views(&model, &cameras, &[view], config).unwrap_err()
        };
        assert_eq!(
            refused(KeypointView { camera: 4, ..view }, &config),
            KeypointObservationError::Camera {
                view: 0,
                camera: 4,
                cameras: 4
            }
        );
        assert_eq!(
            refused(KeypointView { person: 2, ..view }, &config),
            KeypointObservationError::Person {
                view: 0,
                person: 2,
                people: 2
            }
        );
        let short = Keypoints2d {
            layout: KeypointLayout::Coco17,
            ..frame.clone()
        };
        assert!(matches!(
            refused(
                KeypointView {
                    keypoints: &short,
                    ..view
                },
                &config
            ),
            KeypointObservationError::Layout {
                found: 26,
                expected: 17,
                ..
            }
        ));
        for bad in [
            KeypointConfig {
                sigma_px: 0.0,
                ..config
            },
            KeypointConfig {
                min_confidence: 0.0,
                ..config
            },
            KeypointConfig {
                cutoff_sigma: f64::NAN,
                ..config
            },
        ] {
            assert!(matches!(
                refused(view, &bad),
                KeypointObservationError::Config(_)
            ));
        }
    }

    /// Keypoints of a posed body in four cameras, as a detector gives them
    /// (1.5 px noise, confidences 0.5–1, a tenth of them missing, the
    /// wrists swapped in one camera): the fit from a start 5° off (σ per
    /// angle) recovers the angles they determine, the reprojection error
    /// left is the noise, and the swapped wrists are left where they are
    /// — where Huber's loss alone lets them pull the arms.
    #[test]
    #[allow(
        clippy::too_many_lines,
        reason = "one scenario: the detections, the fits and their figures"
    )]
    fn keypoints_from_four_cameras_recover_the_pose() {
        let model = BodyModel::standard();
        let cameras = cameras();
        let noise = Normal::new(0.0, 1.5).unwrap();
        let start_noise = Normal::new(0.0, 5_f64.to_radians()).unwrap();
        let mut rng = SceneRng::seed_from_u64(26);
        let names = KeypointLayout::Halpe26.names();
        let wrists = [
            names.iter().position(|&n| n == "left_wrist").unwrap(),
            names.iter().position(|&n| n == "right_wrist").unwrap(),
        ];
        let swapped: Vec<BodyPoint> = wrists
            .iter()
            .filter_map(|&k| KeypointLayout::Halpe26.body_points(&model)[k])
            .collect();
        // Squared angle errors summed over the determined DOFs: the fit's,
        // the start's, and Huber's alone (no cutoff) over the same DOFs.
        let (mut fitted_sq, mut start_sq, mut huber_sq, mut angles) = (0.0, 0.0, 0.0, 0);
        let (mut squared_px, mut coordinates) = (0.0, 0_usize);
        let config = KeypointConfig {
            sigma_px: 1.5,
            ..KeypointConfig::default()
        };
        for trial in 0..5 {
            let truth = posed(&model, 0.35, &mut rng);
            // How far apart the swapped wrists truly are in camera 2.
            let exact = seen(&model, &truth, &cameras[2]);
            let swap_px = match (exact[wrists[0]], exact[wrists[1]]) {
                (Some(a), Some(b)) => (a.position_px - b.position_px).norm(),
                _ => 0.0,
            };
            let frames: Vec<Keypoints2d> = cameras
                .iter()
                .enumerate()
                .map(|(c, camera)| {
                    let mut person: Vec<Option<Keypoint>> = seen(&model, &truth, camera)
                        .into_iter()
                        .map(|k| {
                            let k = k.filter(|_| rng.random_range(0.0..1.0) > 0.1)?;
                            Some(Keypoint {
                                position_px: k.position_px
                                    + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)),
                                confidence: rng.random_range(0.5..1.0),
                            })
                        })
                        .collect();
                    if c == 2 {
                        person.swap(wrists[0], wrists[1]);
                    }
                    Keypoints2d {
                        layout: KeypointLayout::Halpe26,
                        people: vec![person],
                        frame_label: None,
                    }
                })
                .collect();
            let views: Vec<KeypointView<'_>> = frames
                .iter()
                .enumerate()
                .map(|(camera, keypoints)| KeypointView {
                    camera,
                    keypoints,
                    person: 0,
                })
                .collect();
            let observations =
                KeypointObservations::from_views(&model, &cameras, &views, &config).unwrap();
            let mut start = truth.clone();
            for (value, dof) in start.pose.iter_mut().zip(&model.dofs) {
                *value += match dof.kind {
                    DofKind::Rotation(_) => start_noise.sample(&mut rng),
                    DofKind::Translation(_) => 0.03,
                };
            }
            let solution = fit(&model, &start, &[&observations], &FitConfig::default()).unwrap();
            let (rms, count) = determined_angle_rms(&model, &truth.pose, &solution);
            // The same DOFs at the start, and fitted with Huber's loss only.
            let on_the_same_dofs = |state: BodyState| {
                let report = solution.report.clone();
                determined_angle_rms(&model, &truth.pose, &FitSolution { state, report }).0
            };
            let start_rms = on_the_same_dofs(start.clone());
            let huber_only = KeypointObservations {
                cutoff_sigma: f64::INFINITY,
                ..observations.clone()
            };
            let huber_rms = on_the_same_dofs(
                fit(&model, &start, &[&huber_only], &FitConfig::default())
                    .unwrap()
                    .state,
            );
            println!(
                "trial {trial}: {:?} after {} iterations, {} keypoints; angle RMS {rms:.2}° over {count} determined DOFs (start {start_rms:.2}°, Huber alone {huber_rms:.2}°); undetermined {:?}",
                solution.report.termination,
                solution.report.iterations,
                observations.observations.len(),
                solution.report.undetermined_dof_names(&model)
            );
            let n = count as f64;
            fitted_sq += rms * rms * n;
            start_sq += start_rms * start_rms * n;
            huber_sq += huber_rms * huber_rms * n;
            angles += count;
            // The reprojection error left, the swapped wrists aside.
            let errors = observations
                .reprojection_errors_px(&model, &solution.state)
                .unwrap();
            for (observation, error) in observations.observations.iter().zip(&errors) {
                let Some(error) = error else { continue };
                if observation.camera == 2 && swapped.contains(&observation.point) {
                    // A swap farther apart than the cutoff pulls nothing:
                    // the fitted wrist stays where the truth is, the
                    // swapped detection as far from it as the wrists are
                    // apart (closer swaps are ordinary errors, and pull).
                    if swap_px > 60.0 {
                        assert!(
                            (error - swap_px).abs() < 6.0,
                            "a swapped wrist {error:.1} px off, the wrists {swap_px:.1} px apart"
                        );
                    }
                    continue;
                }
                squared_px += error * error;
                coordinates += 2;
            }
        }
        let rms_of = |sum: f64| (sum / angles as f64).sqrt();
        let (angle_rms, start_rms, huber_rms) =
            (rms_of(fitted_sq), rms_of(start_sq), rms_of(huber_sq));
        let reprojection_rms_px = (squared_px / coordinates as f64).sqrt();
        println!(
            "keypoints: angle RMS {angle_rms:.2}° over {angles} determined DOFs of 5 trials (start {start_rms:.2}°, Huber alone {huber_rms:.2}°), reprojection RMS {reprojection_rms_px:.2} px per coordinate (noise 1.5 px)"
        );
        // Measured: 1.91° over 85 DOFs (start 5.03°, Huber alone 2.93°),
        // 1.37 px; other seeds gave 1.2–2.4° (Huber alone 1.3–2.4 times
        // that) and 1.3–1.55 px.
        assert!(angles >= 80, "{angles} determined DOFs");
        assert!(angle_rms < 2.2, "angle RMS {angle_rms:.2}°");
        assert!(huber_rms > 1.25 * angle_rms, "Huber alone {huber_rms:.2}°");
        assert!(
            (1.2..1.6).contains(&reprojection_rms_px),
            "reprojection RMS {reprojection_rms_px:.2} px"
        );
    }
}
