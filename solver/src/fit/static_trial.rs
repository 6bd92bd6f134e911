//! The static trial: the subject standing still in whatever posture they
//! took (arms abducted, knees soft), from which the body's dimensions, the
//! joint centres and each marker's place on its bone are found before any
//! motion is fitted — what OpenSim's scaling and marker placement and
//! Vicon's subject calibration do.
//!
//! 1. **One frame.** Each marker's position is the per-coordinate median
//!    over the trial's frames (a marker missing in some frames still counts;
//!    a stray frame does not move it).
//! 2. **Joint centres from landmarks**, where the set names them
//!    ([`Landmark`]):
//!    - hips: Harrington et al. 2007 (J. Biomech. 40:595), from the two ASIS
//!      and the mid-PSIS (or the sacrum marker in its place). In the pelvis
//!      frame at the mid-ASIS (`x` forward, `y` up, `z` right; PW the ASIS
//!      distance, PD the mid-ASIS to mid-PSIS depth, mm):
//!      `x = −0.24 PD − 9.9`, `y = −0.30 PW − 10.9`, `z = ±(0.33 PW + 7.3)`;
//!    - knees and ankles: the midpoint of the lateral and medial epicondyles
//!      and malleoli; elbows of the humeral epicondyles; wrists of the
//!      styloids;
//!    - or, with [`HipCentre::MarkerSet`], the hips where the set's pelvis
//!      markers put them (no regression);
//!    - from a functional trial ([`super::functional`]), when one is given:
//!      the hips by SCoRE and the knees on their SARA axis (at the
//!      epicondyles' midpoint along it, where the trial has them), in place
//!      of the above;
//!    - without the landmarks, the joint stays where the model's shape puts
//!      it (the report says which method served each joint).
//!
//!    Each centre observes its joint's origin, σ [`StaticTrialConfig::midpoint_sigma_m`]
//!    or [`StaticTrialConfig::regression_sigma_m`]; the segment lengths follow.
//! 3. **The pose and the shape**, fitted to the markers at the set's offsets
//!    (σ [`StaticTrialConfig::marker_sigma_m`], wide: the offsets are only the
//!    set's) and the joint centres, with a standing prior instead of a fixed
//!    rest pose: every posture angle near 0 with σ
//!    [`StaticTrialConfig::standing_sigma_rad`], the shoulders' flexion and
//!    abduction with σ [`StaticTrialConfig::arm_sigma_rad`] (static trials
//!    hold the arms anywhere from the sides to a T), the root free. The
//!    humerus' twist, the elbow and the forearm keep the standing σ: with a
//!    marker or two per bone the trial cannot tell them, and a person holding
//!    the arms out keeps the elbows straight and the palms as they were (the
//!    coordinate tasks of OpenSim's marker placement say the same).
//! 4. **Marker placement.** With that pose, every marker seen is placed where
//!    it was observed, in its bone's frame, `R_jᵀ (x − p_j)`. A marker not
//!    seen keeps the set's offset; one that moved farther than
//!    [`StaticTrialConfig::implausible_move_m`] is named in the report (a
//!    mislabelled or misplaced marker, most often).
//!
//! The markers alone cannot tell a bone's frame from its markers' placement
//! (turning a bone and its offsets together changes no marker); here the
//! set's offsets, the landmarks and the standing prior decide, as the model's
//! markers and the coordinate tasks decide in OpenSim's marker placement.

use nalgebra::Point3;
use thiserror::Error;

use super::functional::{FunctionalCentre, FunctionalMethod};
use super::markers::{Landmark, Marker, MarkerObservations, MarkerSet, ReferencePose};
use super::{BodyState, FitConfig, FitError, ObservationType};
use crate::body::BodyModel;

/// Settings of [`calibrate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StaticTrialConfig {
    /// σ of a marker at the set's offset while the pose is found, metres:
    /// how far a real marker sits from where a generic set puts it.
    pub marker_sigma_m: f64,
    /// σ of a joint centre at the midpoint of two landmarks, metres.
    pub midpoint_sigma_m: f64,
    /// σ of a joint centre from a regression (Harrington's hip), metres:
    /// its error in Harrington's validation.
    pub regression_sigma_m: f64,
    /// σ of a posture angle about the rest pose, radians.
    pub standing_sigma_rad: f64,
    /// σ of a shoulder's flexion and abduction about the rest pose, radians.
    pub arm_sigma_rad: f64,
    /// A placed marker farther than this from the set's offset is reported,
    /// metres.
    pub implausible_move_m: f64,
    /// Fewest markers seen for a trial to be used.
    pub min_markers: usize,
    /// Where the hip centres come from.
    pub hip_centre: HipCentre,
}

/// Where a static trial puts the hip centres.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum HipCentre {
    /// Harrington 2007's regression from the ASIS and the mid-PSIS (or
    /// sacrum), where the set names them.
    #[default]
    Harrington,
    /// Where the marker set's pelvis markers put them: no regression, the
    /// set's own pelvis geometry scaled to the trial. For `opensim-gait`
    /// that is OpenSim's scaled generic pelvis, the hip its inverse
    /// kinematics measures the thigh from.
    MarkerSet,
}

impl Default for StaticTrialConfig {
    fn default() -> Self {
        Self {
            marker_sigma_m: 0.015,
            midpoint_sigma_m: 0.005,
            regression_sigma_m: 0.01,
            standing_sigma_rad: 10_f64.to_radians(),
            arm_sigma_rad: 90_f64.to_radians(),
            implausible_move_m: 0.06,
            min_markers: 6,
            hip_centre: HipCentre::Harrington,
        }
    }
}

/// How a joint centre was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CentreMethod {
    /// Harrington 2007 from the ASIS and the mid-PSIS.
    Harrington,
    /// Harrington 2007 with the sacrum marker as the mid-PSIS.
    HarringtonSacrum,
    /// The midpoint of two landmarks.
    Midpoint(Landmark, Landmark),
    /// SCoRE in a functional trial ([`super::functional`]).
    Score,
    /// The SARA axis of a functional trial, at its point nearest to the
    /// midpoint of two landmarks, or (`None`) to the middle between the
    /// segments.
    Sara(Option<(Landmark, Landmark)>),
}

impl std::fmt::Display for CentreMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Harrington => write!(f, "Harrington 2007 (ASIS, PSIS)"),
            Self::HarringtonSacrum => write!(f, "Harrington 2007 (ASIS, sacrum as mid-PSIS)"),
            Self::Midpoint(a, b) => write!(f, "midpoint of {a:?} and {b:?}"),
            Self::Score => write!(f, "SCoRE (Ehrig 2006) in the functional trial"),
            Self::Sara(Some((a, b))) => write!(
                f,
                "SARA axis (Ehrig 2007) in the functional trial, at the midpoint of {a:?} and {b:?}"
            ),
            Self::Sara(None) => write!(
                f,
                "SARA axis (Ehrig 2007) in the functional trial, between the segments"
            ),
        }
    }
}

/// A joint centre found in the static trial.
#[derive(Clone, Debug, PartialEq)]
pub struct JointCentre {
    /// The joint whose origin it is.
    pub joint: usize,
    /// How it was found.
    pub method: CentreMethod,
    /// Where, world, metres.
    pub position: Point3<f64>,
}

/// What the static trial gave.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticTrial {
    /// The set with every seen marker placed.
    pub set: MarkerSet,
    /// The body's dimensions.
    pub shape: Vec<f64>,
    /// The static posture found.
    pub pose: Vec<f64>,
    /// The joint centres found from landmarks.
    pub centres: Vec<JointCentre>,
    /// Per joint, the factor its markers' offsets were scaled by.
    pub scales: Vec<f64>,
    /// Frames of the trial.
    pub frames: usize,
    /// The trial as one frame: per marker of the set, the per-coordinate
    /// median of its positions (`None` where never seen).
    pub frame: MarkerFrame,
    /// Markers of the set the trial does not see (their offsets stay the
    /// set's).
    pub unseen: Vec<usize>,
    /// Markers on bones with fewer than three anatomical points (posing
    /// markers and joint centres): a turn of the bone is left to the standing
    /// prior, and so are their placements.
    pub undetermined: Vec<usize>,
    /// Per marker, how far it was moved from the set's offset, metres.
    pub moved_m: Vec<f64>,
    /// Anatomical markers moved farther than
    /// [`StaticTrialConfig::implausible_move_m`].
    pub implausible: Vec<usize>,
    /// Anatomical markers left out of the pose for sitting that far from the
    /// set's offsets in a first fit (then only placed).
    pub excluded: Vec<usize>,
    /// 3-D RMS of the anatomical markers that posed the body about the set's
    /// offsets, metres (before placement).
    pub residual_m: f64,
}

impl StaticTrial {
    /// The posture DOFs of the static pose, largest first, with their angle
    /// in degrees (the root's placement left out).
    #[must_use]
    pub fn from_rest_deg(&self, model: &BodyModel) -> Vec<(usize, f64)> {
        let mut angles: Vec<(usize, f64)> = model
            .dofs
            .iter()
            .enumerate()
            .filter(|(_, d)| !d.places_the_body() && d.name != "Hips.tilt" && d.name != "Hips.roll")
            .map(|(k, _)| (k, self.pose[k].to_degrees()))
            .collect();
        angles.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
        angles
    }
}

/// Why a static trial could not be used.
#[derive(Debug, Error, PartialEq)]
pub enum StaticTrialError {
    /// Too few of the set's markers in the trial.
    #[error(
        "the static trial sees {seen} of the marker set's markers, fewer than the {needed} needed (missing: {missing})"
    )]
    TooFewMarkers {
        /// Markers seen.
        seen: usize,
        /// Markers needed.
        needed: usize,
        /// The set's markers it lacks.
        missing: String,
    },
    /// The fit failed.
    #[error("static trial: {0}")]
    Fit(#[from] FitError),
}

/// The static trial `frames` (per frame, per marker of `set`, its world
/// position) calibrated: see the module documentation.
///
/// # Errors
/// Fewer than [`StaticTrialConfig::min_markers`] markers seen, or a failed
/// fit.
pub fn calibrate(
    model: &BodyModel,
    set: &MarkerSet,
    frames: &[Vec<Option<Point3<f64>>>],
    config: &StaticTrialConfig,
    fit_config: &FitConfig,
) -> Result<StaticTrial, StaticTrialError> {
    calibrate_with_functional(model, set, frames, &[], config, fit_config)
}

/// As [`calibrate`], with joint centres from a functional trial
/// ([`super::functional`]): each placed in the static trial by its parent
/// segment's markers, in place of the landmarks' centre for its joint (a
/// knee's axis keeps the epicondyles' midpoint along it where the trial has
/// them). One whose segment the static trial does not see is left out.
///
/// # Errors
/// As [`calibrate`].
pub fn calibrate_with_functional(
    model: &BodyModel,
    set: &MarkerSet,
    frames: &[Vec<Option<Point3<f64>>>],
    functional: &[FunctionalCentre],
    config: &StaticTrialConfig,
    fit_config: &FitConfig,
) -> Result<StaticTrial, StaticTrialError> {
    let observed = median_frame(frames, set.markers.len());
    let seen = observed.iter().flatten().count();
    let unseen: Vec<usize> = (0..set.markers.len())
        .filter(|&m| observed[m].is_none())
        .collect();
    if seen < config.min_markers {
        return Err(StaticTrialError::TooFewMarkers {
            seen,
            needed: config.min_markers,
            missing: unseen
                .iter()
                .map(|&m| set.markers[m].name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    let mut centres = joint_centres(model, set, &observed, config.hip_centre);
    for found in functional {
        if let Some(centre) = functional_centre(found, &observed, &centres) {
            centres.retain(|c| c.joint != found.joint);
            centres.push(centre);
        }
    }
    let scales = segment_scales(model, set, &observed, &centres);
    let mut scaled = set.clone();
    for marker in &mut scaled.markers {
        marker.local_m.coords *= scales[marker.joint];
    }
    let set = &scaled;
    let (solution, posing, excluded) =
        pose_static(model, set, &observed, &centres, config, fit_config)?;
    let BodyState { shape, pose } = solution.state;
    let posed = model.forward(&shape, &pose).map_err(FitError::from)?;
    let residual_m = set
        .rms_m(
            model,
            &shape,
            std::slice::from_ref(&pose),
            std::slice::from_ref(&posing),
        )
        .map_err(FitError::from)?;
    // Placement.
    let mut placed = set.clone();
    let mut moved_m = vec![0.0; set.markers.len()];
    for (m, marker) in placed.markers.iter_mut().enumerate() {
        if let Some(x) = observed[m] {
            let local = posed.world_from_joint[marker.joint].inverse_transform_point(&x);
            moved_m[m] = (local - marker.local_m).norm();
            marker.local_m = local;
        }
    }
    // Technical markers may sit anywhere on their segment: only an
    // anatomical one far from the set's place is a doubt.
    let implausible = (0..set.markers.len())
        .filter(|&m| !set.markers[m].technical && moved_m[m] > config.implausible_move_m)
        .collect();
    // A bone is oriented by the anatomical points on it: its posing
    // markers, the centre at its origin and those at its children's. With
    // fewer than three, a turn about the line through them is left to the
    // standing prior, and so are its markers' placements.
    let anatomical_points = |joint: usize| {
        let markers = (0..set.markers.len())
            .filter(|&m| set.markers[m].joint == joint && posing[m].is_some())
            .count();
        let centres = centres
            .iter()
            .filter(|c| c.joint == joint || model.joints[c.joint].parent == Some(joint))
            .count();
        markers + centres
    };
    let undetermined = (0..set.markers.len())
        .filter(|&m| observed[m].is_some() && anatomical_points(set.markers[m].joint) < 3)
        .collect();
    Ok(StaticTrial {
        set: placed,
        shape,
        pose,
        centres,
        scales,
        frames: frames.len(),
        frame: observed,
        unseen,
        undetermined,
        moved_m,
        implausible,
        excluded,
        residual_m,
    })
}

/// Per marker, its world position or `None`.
type MarkerFrame = Vec<Option<Point3<f64>>>;

/// The static pose and shape (step 3 of the module documentation): the
/// solution, the markers that posed it, and those left out for sitting
/// implausibly far from the set's offsets in a first fit.
fn pose_static(
    model: &BodyModel,
    set: &MarkerSet,
    observed: &[Option<Point3<f64>>],
    centres: &[JointCentre],
    config: &StaticTrialConfig,
    fit_config: &FitConfig,
) -> Result<(super::FitSolution, MarkerFrame, Vec<usize>), FitError> {
    // The centres as markers at their joints' origins, σ by method.
    let (mut midpoints, mut regressions) = (
        (MarkerSet { markers: vec![] }, vec![]),
        (MarkerSet { markers: vec![] }, vec![]),
    );
    for centre in centres {
        let target = if matches!(centre.method, CentreMethod::Midpoint(..)) {
            &mut midpoints
        } else {
            &mut regressions
        };
        target.0.markers.push(Marker::new(
            &model.joints[centre.joint].name,
            centre.joint,
            Point3::origin(),
        ));
        target.1.push(Some(centre.position));
    }
    let sigmas: Vec<f64> = model
        .dofs
        .iter()
        .map(|dof| {
            let joint = &model.joints[dof.joint].name;
            let lifts_the_arm = joint.ends_with("Arm")
                && !joint.ends_with("ForeArm")
                && matches!(dof.name.rsplit('.').next(), Some("flex" | "abduct"));
            if lifts_the_arm {
                config.arm_sigma_rad
            } else {
                config.standing_sigma_rad
            }
        })
        .collect();
    // Standing: every posture angle near 0, however the person stands.
    let rest = model.rest_pose();
    let standing = ReferencePose {
        pose: &rest,
        sigmas_rad: &sigmas,
    };
    let midpoint_observations = MarkerObservations {
        set: &midpoints.0,
        positions: &midpoints.1,
        sigma_m: config.midpoint_sigma_m,
    };
    let regression_observations = MarkerObservations {
        set: &regressions.0,
        positions: &regressions.1,
        sigma_m: config.regression_sigma_m,
    };
    let fit_config = FitConfig {
        fit_shape: true,
        ..*fit_config
    };
    // The pose from the anatomical markers; then again without any that
    // sits implausibly far from the set's offset (a mislabelled marker, or a
    // set's guess gone wrong), which is only placed.
    let mut posing: Vec<Option<Point3<f64>>> = set
        .markers
        .iter()
        .zip(observed)
        .map(|(m, p)| if m.technical { None } else { *p })
        .collect();
    let start = set.initial_state(model, observed);
    let mut excluded = Vec::new();
    let solution = loop {
        let markers = MarkerObservations {
            set,
            positions: &posing,
            sigma_m: config.marker_sigma_m,
        };
        let observations: [&dyn ObservationType; 4] = [
            &markers,
            &midpoint_observations,
            &regression_observations,
            &standing,
        ];
        let solution = super::fit(model, &start, &observations, &fit_config)?;
        let posed = model.forward(&solution.state.shape, &solution.state.pose)?;
        let far: Vec<usize> = (0..set.markers.len())
            .filter(|&m| {
                posing[m].is_some_and(|x| {
                    let at = posed.world_from_joint[set.markers[m].joint] * set.markers[m].local_m;
                    (at - x).norm() > config.implausible_move_m
                })
            })
            .collect();
        if far.is_empty() || !excluded.is_empty() {
            break solution;
        }
        for &m in &far {
            posing[m] = None;
        }
        excluded = far;
    };
    Ok((solution, posing, excluded))
}

/// Per joint, the factor its markers' offsets are scaled by before the pose
/// is fitted, as OpenSim's scaling does: the spread of the anatomical points
/// on the bone as observed over their spread in the set (the ratio of RMS
/// distances from their centroid, which no pose changes). The points are the
/// bone's anatomical markers and the joint centre at its origin; a bone with
/// fewer than three takes the median factor of the others (1 when none has
/// three).
fn segment_scales(
    model: &BodyModel,
    set: &MarkerSet,
    observed: &[Option<Point3<f64>>],
    centres: &[JointCentre],
) -> Vec<f64> {
    let mut measured: Vec<Option<f64>> = vec![None; model.joints.len()];
    for (joint, factor) in measured.iter_mut().enumerate() {
        let mut pairs: Vec<(Point3<f64>, Point3<f64>)> = set
            .markers
            .iter()
            .zip(observed)
            .filter(|(m, _)| m.joint == joint && !m.technical)
            .filter_map(|(m, seen)| Some((m.local_m, (*seen)?)))
            .collect();
        pairs.extend(
            centres
                .iter()
                .filter(|c| c.joint == joint)
                .map(|c| (Point3::origin(), c.position)),
        );
        if pairs.len() < 3 {
            continue;
        }
        let spread = |points: &mut dyn Iterator<Item = Point3<f64>>| {
            let points: Vec<Point3<f64>> = points.collect();
            let centroid = points
                .iter()
                .map(|p| p.coords)
                .sum::<nalgebra::Vector3<f64>>()
                / points.len() as f64;
            (points
                .iter()
                .map(|p| (p.coords - centroid).norm_squared())
                .sum::<f64>()
                / points.len() as f64)
                .sqrt()
        };
        let in_set = spread(&mut pairs.iter().map(|p| p.0));
        let seen = spread(&mut pairs.iter().map(|p| p.1));
        if in_set > 1e-3 && seen.is_finite() {
            *factor = Some((seen / in_set).clamp(MIN_SCALE, MAX_SCALE));
        }
    }
    let mut known: Vec<f64> = measured.iter().flatten().copied().collect();
    known.sort_by(f64::total_cmp);
    let median = known.get(known.len() / 2).copied().unwrap_or(1.0);
    measured.into_iter().map(|f| f.unwrap_or(median)).collect()
}

/// The smallest and largest segment scale: a child's to a tall adult's
/// against the sets' standard adult.
const MIN_SCALE: f64 = 0.5;
/// See [`MIN_SCALE`].
const MAX_SCALE: f64 = 1.6;

/// Per marker, the per-coordinate median of its positions over `frames`.
fn median_frame(frames: &[Vec<Option<Point3<f64>>>], markers: usize) -> Vec<Option<Point3<f64>>> {
    (0..markers)
        .map(|m| {
            let seen: Vec<Point3<f64>> = frames
                .iter()
                .filter_map(|f| f.get(m).copied().flatten())
                .filter(|p| p.coords.iter().all(|v| v.is_finite()))
                .collect();
            if seen.is_empty() {
                return None;
            }
            let median = |axis: usize| {
                let mut values: Vec<f64> = seen.iter().map(|p| p[axis]).collect();
                values.sort_by(f64::total_cmp);
                values[values.len() / 2]
            };
            Some(Point3::new(median(0), median(1), median(2)))
        })
        .collect()
}

/// The joint centres the set's landmarks give in `observed`.
fn joint_centres(
    model: &BodyModel,
    set: &MarkerSet,
    observed: &[Option<Point3<f64>>],
    hip_centre: HipCentre,
) -> Vec<JointCentre> {
    let at = |landmark: Landmark| {
        set.markers
            .iter()
            .zip(observed)
            .find(|(m, _)| m.landmark == Some(landmark))
            .and_then(|(_, p)| *p)
    };
    let mut centres = Vec::new();
    let mut push = |joint: &str, method: CentreMethod, position: Point3<f64>| {
        if let Some(joint) = model.joint_index(joint) {
            centres.push(JointCentre {
                joint,
                method,
                position,
            });
        }
    };
    if hip_centre == HipCentre::Harrington
        && let (Some(asis_r), Some(asis_l)) = (at(Landmark::AsisR), at(Landmark::AsisL))
    {
        let back = match (
            at(Landmark::PsisR),
            at(Landmark::PsisL),
            at(Landmark::Sacrum),
        ) {
            (Some(r), Some(l), _) => Some((nalgebra::center(&r, &l), CentreMethod::Harrington)),
            (_, _, Some(sacrum)) => Some((sacrum, CentreMethod::HarringtonSacrum)),
            _ => None,
        };
        if let Some((back, method)) = back
            && let Some([right, left]) = harrington(&asis_r, &asis_l, &back)
        {
            push("RightUpLeg", method, right);
            push("LeftUpLeg", method, left);
        }
    }
    let pairs = [
        ("RightLeg", Landmark::KneeLateralR, Landmark::KneeMedialR),
        ("LeftLeg", Landmark::KneeLateralL, Landmark::KneeMedialL),
        ("RightFoot", Landmark::AnkleLateralR, Landmark::AnkleMedialR),
        ("LeftFoot", Landmark::AnkleLateralL, Landmark::AnkleMedialL),
        (
            "RightForeArm",
            Landmark::ElbowLateralR,
            Landmark::ElbowMedialR,
        ),
        (
            "LeftForeArm",
            Landmark::ElbowLateralL,
            Landmark::ElbowMedialL,
        ),
        ("RightHand", Landmark::WristRadialR, Landmark::WristUlnarR),
        ("LeftHand", Landmark::WristRadialL, Landmark::WristUlnarL),
    ];
    for (joint, a, b) in pairs {
        if let (Some(p), Some(q)) = (at(a), at(b)) {
            push(
                joint,
                CentreMethod::Midpoint(a, b),
                nalgebra::center(&p, &q),
            );
        }
    }
    centres
}

/// A functional centre placed in the static trial's `observed` markers; a
/// knee's axis at its point nearest to the landmarks' midpoint among
/// `landmark_centres`, where one is.
fn functional_centre(
    found: &FunctionalCentre,
    observed: &[Option<Point3<f64>>],
    landmark_centres: &[JointCentre],
) -> Option<JointCentre> {
    let pose = found.parent.pose(observed)?;
    let at = pose * found.centre;
    let (position, method) = match found.method {
        FunctionalMethod::Score => (at, CentreMethod::Score),
        FunctionalMethod::Sara => {
            let midpoint = landmark_centres.iter().find_map(|c| match c.method {
                CentreMethod::Midpoint(a, b) if c.joint == found.joint => Some((c.position, a, b)),
                _ => None,
            });
            match (midpoint, found.axis) {
                (Some((mid, a, b)), Some(axis)) => {
                    let axis = pose.rotation * axis.into_inner();
                    (
                        at + axis * axis.dot(&(mid - at)),
                        CentreMethod::Sara(Some((a, b))),
                    )
                }
                _ => (at, CentreMethod::Sara(None)),
            }
        }
    };
    position
        .coords
        .iter()
        .all(|v| v.is_finite())
        .then_some(JointCentre {
            joint: found.joint,
            method,
            position,
        })
}

/// Harrington 2007's hip centres `[right, left]` (world, metres) from the
/// ASIS and the mid-PSIS; `None` for degenerate landmarks.
#[must_use]
pub fn harrington(
    asis_r: &Point3<f64>,
    asis_l: &Point3<f64>,
    mid_psis: &Point3<f64>,
) -> Option<[Point3<f64>; 2]> {
    let mid_asis = nalgebra::center(asis_r, asis_l);
    let across = asis_r - asis_l;
    let width_mm = across.norm() * 1e3;
    let z = across.try_normalize(1e-9)?;
    let forward = mid_asis - mid_psis;
    let depth_mm = forward.norm() * 1e3;
    let x = (forward - z * z.dot(&forward)).try_normalize(1e-9)?;
    let y = z.cross(&x);
    let along_x = (-0.24 * depth_mm - 9.9) * 1e-3;
    let along_y = (-0.30 * width_mm - 10.9) * 1e-3;
    let along_z = (0.33 * width_mm + 7.3) * 1e-3;
    let centre = |side: f64| mid_asis + x * along_x + y * along_y + z * (along_z * side);
    Some([centre(1.0), centre(-1.0)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn harrington_puts_the_hips_below_behind_and_inside_the_asis() {
        // A pelvis 250 mm wide and 160 mm deep, facing +x, z up, right −y.
        let asis_r = Point3::new(0.0, -0.125, 1.0);
        let asis_l = Point3::new(0.0, 0.125, 1.0);
        let psis = Point3::new(-0.16, 0.0, 1.0);
        let [right, left] = harrington(&asis_r, &asis_l, &psis).unwrap_or_else(|| panic!());
        // x: −0.24·160 − 9.9 = −48.3 mm; up: −0.30·250 − 10.9 = −85.9 mm;
        // lateral 0.33·250 + 7.3 = 89.8 mm.
        assert!((right.x + 0.0483).abs() < 1e-6, "{right}");
        assert!((right.z - (1.0 - 0.0859)).abs() < 1e-6, "{right}");
        assert!((right.y + 0.0898).abs() < 1e-6, "{right}");
        assert!((left.y - 0.0898).abs() < 1e-6, "{left}");
        assert!(harrington(&asis_r, &asis_r, &psis).is_none());
    }
}
