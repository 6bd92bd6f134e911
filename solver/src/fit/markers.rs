//! Tracked markers as observations of the fit (section 5.2: "tracked markers
//! enter the same way with much higher weight"): a marker fixed on a bone at
//! a known point of the bone's joint frame, observed as a 3-D point.
//!
//! Residual per coordinate: `(x_obs − x(S)) / σ`, `x(S)` the marker's world
//! position, with the Jacobian of [`BodyModel::point_jacobian`].

use nalgebra::{Point3, Vector3};
use serde::Deserialize;
use thiserror::Error;

use super::{BodyState, ObservationType, Posed, Residual};
use crate::body::{BodyModel, PoseLengthError};

/// A marker on a bone.
#[derive(Clone, Debug, PartialEq)]
pub struct Marker {
    /// Its name.
    pub name: String,
    /// The joint whose bone carries it.
    pub joint: usize,
    /// Where, in the joint's frame, metres.
    pub local_m: Point3<f64>,
    /// Other names a file may give it (`LASI` for `L.ASIS`).
    pub aliases: Vec<String>,
    /// The anatomical landmark it is on, where a joint centre is found from
    /// it ([`super::static_trial`]).
    pub landmark: Option<Landmark>,
    /// A technical marker (a cluster or wand marker, anywhere on the
    /// segment's skin): the set's offset is only a guess, so a static trial
    /// places it but does not pose the body by it.
    pub technical: bool,
}

/// A bony landmark that a joint centre is found from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Landmark {
    /// Right anterior superior iliac spine.
    AsisR,
    /// Left anterior superior iliac spine.
    AsisL,
    /// Right posterior superior iliac spine.
    PsisR,
    /// Left posterior superior iliac spine.
    PsisL,
    /// The sacrum, between the two PSIS.
    Sacrum,
    /// Right lateral femoral epicondyle.
    KneeLateralR,
    /// Right medial femoral epicondyle.
    KneeMedialR,
    /// Left lateral femoral epicondyle.
    KneeLateralL,
    /// Left medial femoral epicondyle.
    KneeMedialL,
    /// Right lateral malleolus.
    AnkleLateralR,
    /// Right medial malleolus.
    AnkleMedialR,
    /// Left lateral malleolus.
    AnkleLateralL,
    /// Left medial malleolus.
    AnkleMedialL,
    /// Right lateral humeral epicondyle.
    ElbowLateralR,
    /// Right medial humeral epicondyle.
    ElbowMedialR,
    /// Left lateral humeral epicondyle.
    ElbowLateralL,
    /// Left medial humeral epicondyle.
    ElbowMedialL,
    /// Right radial styloid.
    WristRadialR,
    /// Right ulnar styloid.
    WristUlnarR,
    /// Left radial styloid.
    WristRadialL,
    /// Left ulnar styloid.
    WristUlnarL,
}

impl Marker {
    /// A marker without aliases or landmark.
    #[must_use]
    pub fn new(name: &str, joint: usize, local_m: Point3<f64>) -> Self {
        Self {
            name: name.to_owned(),
            joint,
            local_m,
            aliases: Vec::new(),
            landmark: None,
            technical: false,
        }
    }

    /// Whether a file's column `label` is this marker: its name or an alias,
    /// ignoring case and a subject prefix (`Sub01:LASI`).
    #[must_use]
    pub fn answers_to(&self, label: &str) -> bool {
        let label = label.rsplit(':').next().unwrap_or(label).trim();
        self.name.eq_ignore_ascii_case(label)
            || self.aliases.iter().any(|a| a.eq_ignore_ascii_case(label))
    }
}

/// The markers of a capture and where they sit.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerSet {
    /// The markers, in the order of the observations.
    pub markers: Vec<Marker>,
}

/// Why a marker set file could not be read.
#[derive(Debug, Error)]
pub enum MarkerSetError {
    /// Not JSON of the marker set's shape.
    #[error("marker set: {0}")]
    Json(#[from] serde_json::Error),
    /// Another format or version.
    #[error("marker set: format {0:?}, expected \"bodycap-markerset\" version 1")]
    Format(String),
    /// A marker on a bone the model does not have, or a repeated name.
    #[error("marker set: marker {marker:?}: {reason}")]
    Marker {
        /// The marker.
        marker: String,
        /// What is wrong.
        reason: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkerSetFile {
    format: String,
    version: u32,
    markers: Vec<MarkerFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkerFile {
    name: String,
    joint: String,
    offset_m: [f64; 3],
    #[serde(default)]
    aliases: Vec<String>,
    #[serde(default)]
    landmark: Option<Landmark>,
    #[serde(default)]
    technical: bool,
}

impl MarkerSet {
    /// Reads a marker set file: `{"format": "bodycap-markerset", "version":
    /// 1, "markers": [{"name": "LASI", "joint": "Hips", "offset_m": [x, y,
    /// z]}, …]}`, each offset in the joint's frame ([`crate::body`]: `z` along
    /// the bone, `x` the flexion axis), metres.
    ///
    /// # Errors
    /// Another shape or format, a joint the model does not have, a repeated
    /// name, an offset that is not finite or farther than
    /// [`MAX_MARKER_OFFSET_M`] from its bone's origin.
    pub fn from_json(text: &str, model: &BodyModel) -> Result<Self, MarkerSetError> {
        let file: MarkerSetFile = serde_json::from_str(text)?;
        if file.format != "bodycap-markerset" || file.version != 1 {
            return Err(MarkerSetError::Format(format!(
                "{} {}",
                file.format, file.version
            )));
        }
        let mut markers: Vec<Marker> = Vec::with_capacity(file.markers.len());
        for marker in file.markers {
            let invalid = |reason: String| MarkerSetError::Marker {
                marker: marker.name.clone(),
                reason,
            };
            let Some(joint) = model.joint_index(&marker.joint) else {
                let names: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
                return Err(invalid(format!(
                    "unknown bone {:?}; bones: {}",
                    marker.joint,
                    names.join(", ")
                )));
            };
            if !marker.offset_m.iter().all(|v| v.is_finite()) {
                return Err(invalid("offset_m is not finite".into()));
            }
            let distance_m = Vector3::from(marker.offset_m).norm();
            if distance_m > MAX_MARKER_OFFSET_M {
                return Err(invalid(format!(
                    "offset_m is {distance_m:.3e} m from its bone's origin, more than the {MAX_MARKER_OFFSET_M} m a skin marker can be"
                )));
            }
            if markers.iter().any(|m| m.answers_to(&marker.name))
                || marker
                    .aliases
                    .iter()
                    .any(|a| markers.iter().any(|m| m.answers_to(a)))
            {
                return Err(invalid("named twice (as a name or an alias)".into()));
            }
            if let Some(landmark) = marker.landmark
                && markers.iter().any(|m| m.landmark == Some(landmark))
            {
                return Err(invalid(format!("landmark {landmark:?} given twice")));
            }
            markers.push(Marker {
                name: marker.name.clone(),
                joint,
                local_m: Point3::from(marker.offset_m),
                aliases: marker.aliases,
                landmark: marker.landmark,
                technical: marker.technical,
            });
        }
        Ok(Self { markers })
    }

    /// The marker set as a file [`Self::from_json`] reads.
    #[must_use]
    pub fn to_json(&self, model: &BodyModel) -> String {
        let markers: Vec<serde_json::Value> = self
            .markers
            .iter()
            .map(|m| {
                let mut record = serde_json::json!({
                    "name": m.name,
                    "joint": model.joints[m.joint].name,
                    "offset_m": [m.local_m.x, m.local_m.y, m.local_m.z],
                });
                if !m.aliases.is_empty() {
                    record["aliases"] = serde_json::json!(m.aliases);
                }
                if let Some(landmark) = m.landmark {
                    record["landmark"] = serde_json::json!(landmark);
                }
                if m.technical {
                    record["technical"] = serde_json::json!(true);
                }
                record
            })
            .collect();
        serde_json::to_string_pretty(&serde_json::json!({
            "format": "bodycap-markerset",
            "version": 1,
            "markers": markers,
        }))
        .unwrap_or_default()
    }

    /// A full-body set for `model`: on every bone of the standard body,
    /// markers on its ellipsoid's surface at a third and two thirds of its
    /// length (front, side and back), 60 for the standard model.
    #[must_use]
    pub fn standard(model: &BodyModel) -> Self {
        let shape = &model.standard_shape;
        let mut markers = Vec::new();
        for (index, joint) in model.joints.iter().enumerate() {
            let (length, width) = (shape[joint.length], shape[joint.width]);
            // Three on the neck, head and hands, four on every other bone
            // (16 bones: 60 markers).
            let placements: &[(f64, f64, f64)] = match joint.name.as_str() {
                "Neck" | "Head" | "LeftHand" | "RightHand" => {
                    &[(1.0, 0.0, 0.35), (0.0, 1.0, 0.65), (-0.7, -0.7, 0.9)]
                }
                _ => &[
                    (1.0, 0.0, 0.3),
                    (-1.0, 0.0, 0.3),
                    (0.0, 1.0, 0.7),
                    (0.0, -1.0, 0.7),
                ],
            };
            for (k, &(x, y, along)) in placements.iter().enumerate() {
                markers.push(Marker {
                    name: format!("{}{}", joint.name, k + 1),
                    joint: index,
                    local_m: Point3::new(x * width, y * width, along * length),
                    aliases: Vec::new(),
                    landmark: None,
                    technical: false,
                });
            }
        }
        Self { markers }
    }

    /// Shape and motion from marker frames: one shape and a pose per frame
    /// adjusted together ([`super::sequence::fit_sequence`]), each frame
    /// started from the automatic upright start of its markers, the shape from
    /// the standard body.
    ///
    /// # Errors
    /// As [`super::sequence::fit_sequence`].
    pub fn fit_sequence(
        &self,
        model: &BodyModel,
        frames: &[Vec<Option<Point3<f64>>>],
        sigma_m: f64,
        config: &super::FitConfig,
    ) -> Result<super::sequence::SequenceSolution, super::FitError> {
        let observations = self.per_frame_observations(frames, sigma_m);
        let per_frame: Vec<Vec<&dyn ObservationType>> = observations
            .iter()
            .map(|o| vec![o as &dyn ObservationType])
            .collect();
        let starts: Vec<Vec<f64>> = frames
            .iter()
            .map(|positions| self.initial_state(model, positions).pose)
            .collect();
        super::sequence::fit_sequence(model, &model.standard_shape, &starts, &per_frame, config)
    }

    /// One [`MarkerObservations`] per frame.
    pub(super) fn per_frame_observations<'a>(
        &'a self,
        frames: &'a [Vec<Option<Point3<f64>>>],
        sigma_m: f64,
    ) -> Vec<MarkerObservations<'a>> {
        frames
            .iter()
            .map(|positions| MarkerObservations {
                set: self,
                positions,
                sigma_m,
            })
            .collect()
    }

    /// Motion with a known shape: every frame fitted with `shape` held, each
    /// from the previous frame's pose (the first from the automatic upright
    /// start). Frames with fewer than `min_markers` markers keep the previous
    /// pose (the rest pose before any) and are listed as skipped; `progress`
    /// hears `(frames done, frames)`.
    ///
    /// # Errors
    /// As [`super::fit`].
    #[allow(clippy::too_many_arguments, reason = "the fit's inputs, named")]
    pub fn track(
        &self,
        model: &BodyModel,
        shape: &[f64],
        frames: &[Vec<Option<Point3<f64>>>],
        sigma_m: f64,
        min_markers: usize,
        config: &super::FitConfig,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Tracked, super::FitError> {
        let held = super::FitConfig {
            fit_shape: false,
            ..*config
        };
        let mut tracked = Tracked {
            poses: Vec::with_capacity(frames.len()),
            skipped: Vec::new(),
            undetermined_dofs: Vec::with_capacity(frames.len()),
        };
        let mut previous: Option<BodyState> = None;
        for (index, positions) in frames.iter().enumerate() {
            if positions.iter().flatten().count() < min_markers {
                tracked.skipped.push(index);
                tracked
                    .undetermined_dofs
                    .push((0..model.dofs.len()).collect());
                tracked.poses.push(
                    previous
                        .as_ref()
                        .map_or_else(|| model.rest_pose(), |s| s.pose.clone()),
                );
            } else {
                let start = previous.take().unwrap_or_else(|| BodyState {
                    shape: shape.to_vec(),
                    ..self.initial_state(model, positions)
                });
                let observations = MarkerObservations {
                    set: self,
                    positions,
                    sigma_m,
                };
                let solution = super::fit(model, &start, &[&observations], &held)?;
                tracked.poses.push(solution.state.pose.clone());
                tracked
                    .undetermined_dofs
                    .push(solution.report.undetermined_dofs.clone());
                previous = Some(solution.state);
            }
            progress(index + 1, frames.len());
        }
        Ok(tracked)
    }

    /// RMS distance of the seen markers from the body of `shape` in `poses`,
    /// metres.
    ///
    /// # Errors
    /// A shape or a pose of another length than the model's.
    pub fn rms_m(
        &self,
        model: &BodyModel,
        shape: &[f64],
        poses: &[Vec<f64>],
        frames: &[Vec<Option<Point3<f64>>>],
    ) -> Result<f64, PoseLengthError> {
        let (squared, count) = self
            .squared_distances(model, shape, poses, frames)?
            .iter()
            .fold((0.0, 0_usize), |(s, c), &(ms, mc)| (s + ms, c + mc));
        Ok((squared / count.max(1) as f64).sqrt())
    }

    /// Per marker, the RMS distance from the body of `shape` in `poses` over
    /// the frames that see it, metres (`None` when none does).
    ///
    /// # Errors
    /// A shape or a pose of another length than the model's.
    pub fn rms_per_marker_m(
        &self,
        model: &BodyModel,
        shape: &[f64],
        poses: &[Vec<f64>],
        frames: &[Vec<Option<Point3<f64>>>],
    ) -> Result<Vec<Option<f64>>, PoseLengthError> {
        Ok(self
            .squared_distances(model, shape, poses, frames)?
            .into_iter()
            .map(|(squared, count)| (count > 0).then(|| (squared / count as f64).sqrt()))
            .collect())
    }

    /// Per marker, the sum of its squared distances from the body and the
    /// number of frames that see it.
    fn squared_distances(
        &self,
        model: &BodyModel,
        shape: &[f64],
        poses: &[Vec<f64>],
        frames: &[Vec<Option<Point3<f64>>>],
    ) -> Result<Vec<(f64, usize)>, PoseLengthError> {
        let mut sums = vec![(0.0, 0_usize); self.markers.len()];
        for (pose, positions) in poses.iter().zip(frames) {
            let state = BodyState {
                shape: shape.to_vec(),
                pose: pose.clone(),
            };
            for ((found, seen), sum) in self
                .positions(model, &state)?
                .iter()
                .zip(positions)
                .zip(&mut sums)
            {
                if let Some(seen) = seen {
                    sum.0 += (found - seen).norm_squared();
                    sum.1 += 1;
                }
            }
        }
        Ok(sums)
    }

    /// The markers' world positions on a body in `state`.
    ///
    /// # Errors
    /// A state of another length than the model's.
    pub fn positions(
        &self,
        model: &BodyModel,
        state: &BodyState,
    ) -> Result<Vec<Point3<f64>>, PoseLengthError> {
        let kinematics = model.forward(&state.shape, &state.pose)?;
        Ok(self
            .markers
            .iter()
            .map(|m| kinematics.world_from_joint[m.joint] * m.local_m)
            .collect())
    }

    /// Every marker seen at its exact place on the body in `state` (the
    /// observations of synthetic truth).
    ///
    /// # Errors
    /// A state of another length than the model's.
    pub fn seen_exactly(
        &self,
        model: &BodyModel,
        state: &BodyState,
    ) -> Result<Vec<Option<Point3<f64>>>, PoseLengthError> {
        Ok(self
            .positions(model, state)?
            .into_iter()
            .map(Some)
            .collect())
    }

    /// An automatic start for a person standing roughly upright: the
    /// standard body, turned about the vertical and moved so that its markers
    /// best match the observed ones (those present).
    #[must_use]
    pub fn initial_state(&self, model: &BodyModel, observed: &[Option<Point3<f64>>]) -> BodyState {
        let mut state = BodyState::standard(model);
        // The standard state has the model's lengths; were the model's own
        // standard shape altered, the start stays unplaced and the fit
        // refuses it by its length.
        let rest = self.positions(model, &state).unwrap_or_default();
        let pairs: Vec<(Point3<f64>, Point3<f64>)> = rest
            .iter()
            .zip(observed)
            .filter_map(|(r, o)| Some((*r, (*o)?)))
            .collect();
        if pairs.is_empty() {
            return state;
        }
        let count = pairs.len() as f64;
        let rest_centre: Vector3<f64> =
            pairs.iter().map(|(r, _)| r.coords).sum::<Vector3<f64>>() / count;
        let observed_centre: Vector3<f64> =
            pairs.iter().map(|(_, o)| o.coords).sum::<Vector3<f64>>() / count;
        // The rotation about z that best maps the centred rest markers onto
        // the observed ones.
        let (mut sine, mut cosine) = (0.0, 0.0);
        for (r, o) in &pairs {
            let (a, b) = (r.coords - rest_centre, o.coords - observed_centre);
            sine += a.x * b.y - a.y * b.x;
            cosine += a.x * b.x + a.y * b.y;
        }
        let heading = sine.atan2(cosine);
        let turned_centre =
            nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), heading) * rest_centre;
        state.place(model, heading, &(observed_centre - turned_centre));
        state
    }
}

/// The farthest a marker may sit from its bone's origin, metres: longer
/// than any human bone, so only an absurd file exceeds it.
pub const MAX_MARKER_OFFSET_M: f64 = 1.0;

/// A pose held by a prior: every angle near `pose` (σ per DOF), the root
/// (heading and translation) free — a static trial's known posture, or a
/// standing one ([`super::static_trial`]).
#[derive(Clone, Copy, Debug)]
pub struct ReferencePose<'a> {
    /// The posture, one value per DOF.
    pub pose: &'a [f64],
    /// σ of each angle about it, radians, one per DOF.
    pub sigmas_rad: &'a [f64],
}

impl ObservationType for ReferencePose<'_> {
    fn name(&self) -> &'static str {
        "reference pose"
    }

    fn residuals(&self, posed: &Posed<'_>, out: &mut Vec<Residual>) {
        let Posed { model, state, .. } = *posed;
        for (k, dof) in model.dofs.iter().enumerate() {
            let (Some(target), Some(&sigma), Some(value)) =
                (self.pose.get(k), self.sigmas_rad.get(k), state.pose.get(k))
            else {
                continue;
            };
            if dof.places_the_body() || sigma.is_nan() || sigma <= 0.0 {
                continue;
            }
            out.push(Residual {
                value: (target - value) / sigma,
                gradient: vec![(k, 1.0 / sigma)],
            });
        }
    }
}

/// The result of [`MarkerSet::track`].
#[derive(Clone, Debug, PartialEq)]
pub struct Tracked {
    /// One pose per frame.
    pub poses: Vec<Vec<f64>>,
    /// Frames with too few markers, which kept the previous pose.
    pub skipped: Vec<usize>,
    /// Per frame, the DOFs its markers left undetermined (every DOF in a
    /// skipped frame).
    pub undetermined_dofs: Vec<Vec<usize>>,
}

/// Observed marker positions (`None`: not seen this frame) with their σ.
#[derive(Clone, Copy, Debug)]
pub struct MarkerObservations<'a> {
    /// Where the markers sit.
    pub set: &'a MarkerSet,
    /// Per marker, its observed world position, metres.
    pub positions: &'a [Option<Point3<f64>>],
    /// A-priori σ per coordinate, metres.
    pub sigma_m: f64,
}

impl ObservationType for MarkerObservations<'_> {
    fn name(&self) -> &'static str {
        "markers"
    }

    fn residuals(&self, posed: &Posed<'_>, out: &mut Vec<Residual>) {
        let (model, kinematics) = (posed.model, posed.kinematics);
        let n_pose = model.dofs.len();
        for (marker, observed) in self.set.markers.iter().zip(self.positions) {
            let Some(observed) = observed else {
                continue;
            };
            let jacobian = model.point_jacobian(kinematics, marker.joint, &marker.local_m);
            for axis in 0..3 {
                let mut gradient = Vec::new();
                for k in 0..n_pose {
                    let d = jacobian.d_pose[(axis, k)];
                    if d != 0.0 {
                        gradient.push((k, d / self.sigma_m));
                    }
                }
                for q in 0..jacobian.d_shape.ncols() {
                    let d = jacobian.d_shape[(axis, q)];
                    if d != 0.0 {
                        gradient.push((n_pose + q, d / self.sigma_m));
                    }
                }
                out.push(Residual {
                    value: (observed[axis] - jacobian.position[axis]) / self.sigma_m,
                    gradient,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use rand::{Rng, SeedableRng, rngs::SmallRng};
    use rand_distr::{Distribution, Normal};

    use super::super::{FitConfig, determined_angle_errors_deg, fit};
    use super::*;
    use crate::body::DofKind;

    /// A walking-like pose: every rotation within ±0.6 rad of rest (inside
    /// its limits), the body turned and moved.
    fn random_state(model: &BodyModel, seed: u64) -> BodyState {
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut state = BodyState::standard(model);
        for (k, dof) in model.dofs.iter().enumerate() {
            let (low, high) = dof.limits;
            state.pose[k] = match dof.kind {
                DofKind::Translation(_) => rng.random_range(-0.5..0.5),
                DofKind::Rotation(_) => rng.random_range(low.max(-0.6)..high.min(0.6)),
            };
        }
        state.pose[model.dof_index("Hips.z").expect("z")] += 0.95;
        for value in &mut state.shape {
            *value *= rng.random_range(0.93..1.07);
        }
        state
    }

    #[test]
    fn marker_gradients_match_central_differences() {
        use nalgebra::{DMatrix, DVector};

        use crate::lsq::check::{central_differences, compare};
        let model = BodyModel::standard();
        let set = MarkerSet::standard(&model);
        let state = random_state(&model, 11);
        // Seen somewhere else than the body puts them: nonzero residuals.
        let positions: Vec<Option<Point3<f64>>> = set
            .positions(&model, &random_state(&model, 12))
            .unwrap()
            .into_iter()
            .map(Some)
            .collect();
        let observations = MarkerObservations {
            set: &set,
            positions: &positions,
            sigma_m: 0.004,
        };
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
        // The gradients are the model's, f(S)/σ: minus the residual's.
        let mut analytic = DMatrix::zeros(residuals.len(), unknowns);
        for (i, r) in residuals.iter().enumerate() {
            for &(j, g) in &r.gradient {
                analytic[(i, j)] = -g;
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
    fn markers_recover_pose_and_bone_lengths() {
        let model = BodyModel::standard();
        let set = MarkerSet::standard(&model);
        assert_eq!(set.markers.len(), 60);
        let noise = Normal::new(0.0, 0.0005).expect("σ");
        let mut rng = SmallRng::seed_from_u64(4);
        let (mut angle_sq, mut angles) = (0.0, 0);
        for seed in 0..5 {
            let truth = random_state(&model, seed);
            let observed: Vec<Option<Point3<f64>>> = set
                .positions(&model, &truth)
                .unwrap()
                .into_iter()
                .map(|p| Some(super::super::jittered(p, &noise, &mut rng)))
                .collect();
            let start = set.initial_state(&model, &observed);
            let observations = MarkerObservations {
                set: &set,
                positions: &observed,
                sigma_m: 0.0005,
            };
            let solution =
                fit(&model, &start, &[&observations], &FitConfig::default()).expect("fits");
            for error in determined_angle_errors_deg(&model, &truth.pose, &solution) {
                angle_sq += error * error;
                angles += 1;
            }
            // Bones between two marked joints: within 1 %.
            for joint in &model.joints {
                if !model
                    .joints
                    .iter()
                    .any(|j| j.parent.is_some_and(|p| model.joints[p].name == joint.name))
                {
                    continue;
                }
                let q = joint.length;
                let error = (solution.state.shape[q] - truth.shape[q]).abs() / truth.shape[q];
                assert!(
                    error < 0.01,
                    "{}: length off by {:.2} %",
                    joint.name,
                    error * 100.0
                );
            }
            println!(
                "seed {seed}: {:?} after {} iterations; undetermined {:?}",
                solution.report.termination,
                solution.report.iterations,
                solution.report.undetermined_dof_names(&model)
            );
        }
        let rms = (angle_sq / f64::from(angles)).sqrt();
        println!("joint-angle RMS {rms:.3}° over {angles} angles");
        assert!(rms < 1.0, "joint-angle RMS {rms}°");
    }

    #[test]
    fn unknown_offsets_are_found_with_the_motion() {
        let model = BodyModel::standard();
        let nominal = MarkerSet::standard(&model);
        // The real placement: every marker up to 15 mm off the nominal one.
        let mut placed = nominal.clone();
        for (m, marker) in placed.markers.iter_mut().enumerate() {
            let k = m as f64;
            marker.local_m +=
                Vector3::new((k * 1.3).sin(), (k * 2.1).cos(), (k * 0.7).sin()) * 0.015;
        }
        let shape = random_state(&model, 0).shape;
        let poses: Vec<Vec<f64>> = (0..12)
            .map(|seed| random_state(&model, seed).pose)
            .collect();
        let noise = Normal::new(0.0, 0.0005).expect("σ");
        let mut rng = SmallRng::seed_from_u64(12);
        let frames: Vec<Vec<Option<Point3<f64>>>> = poses
            .iter()
            .map(|pose| {
                let state = BodyState {
                    shape: shape.clone(),
                    pose: pose.clone(),
                };
                placed
                    .positions(&model, &state)
                    .unwrap()
                    .into_iter()
                    .map(|p| Some(p + Vector3::from_fn(|_, _| noise.sample(&mut rng))))
                    .collect()
            })
            .collect();
        let config = FitConfig::default();
        let angle_rms = |found: &[Vec<f64>]| {
            let (mut squared, mut count) = (0.0, 0);
            for (f, t) in found.iter().zip(&poses) {
                for (k, dof) in model.dofs.iter().enumerate() {
                    if matches!(dof.kind, DofKind::Rotation(_)) {
                        squared += (f[k] - t[k]).to_degrees().powi(2);
                        count += 1;
                    }
                }
            }
            (squared / f64::from(count)).sqrt()
        };
        let naive = nominal
            .fit_sequence(&model, &frames, 0.0005, &config)
            .expect("fits");
        // The static trial: standing at rest, turned and moved.
        let mut standing = model.rest_pose();
        standing[model.dof_index("Hips.heading").expect("heading")] = 0.4;
        standing[model.dof_index("Hips.x").expect("x")] = 0.3;
        standing[model.dof_index("Hips.z").expect("z")] = 0.95;
        let static_frame: Vec<Option<Point3<f64>>> = placed
            .positions(
                &model,
                &BodyState {
                    shape: shape.clone(),
                    pose: standing,
                },
            )
            .unwrap()
            .into_iter()
            .map(|p| Some(p + Vector3::from_fn(|_, _| noise.sample(&mut rng))))
            .collect();
        let (found, solution) = nominal
            .fit_sequence_with_offsets(
                &model,
                &static_frame,
                &model.rest_pose(),
                &frames,
                0.0005,
                &config,
                100,
            )
            .expect("fits");
        let offset_rms = (found
            .markers
            .iter()
            .zip(&placed.markers)
            .map(|(a, b)| (a.local_m - b.local_m).norm_squared())
            .sum::<f64>()
            / found.markers.len() as f64)
            .sqrt();
        let (naive_rms, rms) = (angle_rms(&naive.poses), angle_rms(&solution.poses));
        println!(
            "offsets 15 mm off: joint-angle RMS {naive_rms:.2}° with the nominal set, {rms:.2}° with the offsets fitted (offsets within {:.1} mm RMS)",
            offset_rms * 1e3
        );
        assert!(rms <= 1.0, "joint-angle RMS {rms}°");
        assert!(rms < 0.5 * naive_rms);
        assert!(
            offset_rms < 0.005,
            "offsets off by {:.1} mm RMS",
            offset_rms * 1e3
        );
    }

    #[test]
    fn marker_set_files_round_trip_and_name_their_errors() {
        let model = BodyModel::standard();
        let set = MarkerSet::standard(&model);
        let text = set.to_json(&model);
        assert_eq!(MarkerSet::from_json(&text, &model).expect("reads"), set);
        let unknown = text.replacen("\"Hips\"", "\"Tail\"", 1);
        let error = MarkerSet::from_json(&unknown, &model)
            .expect_err("unknown bone")
            .to_string();
        assert!(
            error.contains("Tail") && error.contains("LeftUpLeg"),
            "{error}"
        );
        // Issue 24, finding 8: an absurd offset (1.8e19 m) is refused.
        let mut file: serde_json::Value = serde_json::from_str(&text).expect("json");
        file["markers"][0]["offset_m"][0] = serde_json::json!(1.8e19);
        let error = MarkerSet::from_json(&file.to_string(), &model)
            .expect_err("absurd offset")
            .to_string();
        assert!(error.contains("offset_m"), "{error}");
        let twice = text.replacen("\"Hips2\"", "\"Hips1\"", 1);
        assert!(
            MarkerSet::from_json(&twice, &model)
                .expect_err("twice")
                .to_string()
                .contains("twice")
        );
    }

    #[test]
    fn missing_markers_are_skipped_and_an_empty_frame_is_refused() {
        let model = BodyModel::standard();
        let set = MarkerSet::standard(&model);
        let truth = random_state(&model, 9);
        let mut observed = set.seen_exactly(&model, &truth).unwrap();
        for k in (0..observed.len()).step_by(5) {
            observed[k] = None;
        }
        let observations = MarkerObservations {
            set: &set,
            positions: &observed,
            sigma_m: 0.0005,
        };
        let start = set.initial_state(&model, &observed);
        let solution = fit(&model, &start, &[&observations], &FitConfig::default()).expect("fits");
        assert_eq!(solution.report.cost_by_type[0].1, 3 * (60 - 12));
        let none = vec![None; 60];
        let empty = MarkerObservations {
            set: &set,
            positions: &none,
            sigma_m: 0.0005,
        };
        assert_eq!(
            fit(&model, &start, &[&empty], &FitConfig::default()).err(),
            Some(super::super::FitError::NoObservations)
        );
    }
}
