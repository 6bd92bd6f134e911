//! The articulated body model (section 4.2 of the paper): a skeleton whose
//! degrees of freedom are rotations about local `z` axes, with one
//! cylindrically symmetric ellipsoid per bone.
//!
//! ## Skeleton (section 4.2.1)
//!
//! The state is `S_body = [S_skel, S_motion]`: the shape (bone lengths,
//! widths, the hips' and shoulders' half widths) and the pose (one value per
//! degree of freedom). A joint's frame follows from its parent's frame by the
//! joint's offset and rest rotation, then by each of its DOFs in turn:
//!
//! ```text
//! T_joint = T_parent · D_rest · Π_k (D_ini,k · D_rot(θ_k)) · D_close
//! D_rest  = (R_rest, Σ_j q_j v_j)       offset: shape values q_j along unit vectors v_j
//! D_ini,k = (S_k S_{k−1}ᵀ, 0)           the axis swap that makes DOF k's axis the local z
//! D_rot   = R_z(θ)                      rotation about the local z
//! D_close = S_lastᵀ                     back to the joint's anatomical axes
//! ```
//!
//! `S_x`, `S_y`, `S_z = I` are the cyclic permutations that take `z` onto the
//! joint's `x`, `y` or `z` axis (the paper's `R` is `S_y`), so DOF `k` turns
//! the body about the joint's own axis `a_k`: `S R_z(θ) Sᵀ = R_{a_k}(θ)`. The
//! root (`Hips`) also has three translations along world axes. A joint's
//! anatomical frame has `z` along its bone (towards its child), `x` the axis of
//! flexion.
//!
//! ## Joint ranges
//!
//! Every rotation is kept inside the range of a healthy adult joint; the fit
//! clamps to it ([`crate::fit`]). Signs as the DOFs turn (flexion of the
//! hip, shoulder and elbow is negative, of the knee positive):
//!
//! | DOF | range (°) | source |
//! |---|---|---|
//! | `Spine.flex` / `.bend` / `.twist` | −40…90 / ±40 / ±50 | thoracolumbar flexion 80, extension 25–30, lateral 35, rotation 45 (AAOS 1965), with the pelvis's share |
//! | `Neck.flex` / `.twist` | −50…60 / ±70 | cervical flexion and extension 45–60, rotation 60–80 (AAOS 1965) |
//! | `Head.flex` / `.bend` | ±40 / ±40 | the upper cervical joints' share of the same |
//! | `*Arm.flex` | −180…60 | shoulder flexion 180, extension 60 (AAOS 1965) |
//! | `*Arm.abduct` | −40…180 (outward) | abduction 180, adduction 30–50 (AAOS 1965) |
//! | `*Arm.twist` | ±90 | internal rotation 70, external 90 (AAOS 1965) |
//! | `*ForeArm.flex` | −160…0 | elbow flexion 150 (AAOS 1965), 140–146 active (Soucie 2011); the 0–5° of hyperextension some reach is left out |
//! | `*ForeArm.twist` | ±90 | pronation and supination 80 (AAOS 1965) |
//! | `*Hand.flex` / `.bend` | ±80 / ±30 | wrist flexion 80, extension 70, ulnar 30, radial 20 (AAOS 1965) |
//! | `*UpLeg.flex` | −120…30 | hip flexion 120, extension 30 (AAOS 1965) |
//! | `*UpLeg.abduct` / `.twist` | ±45 / ±45 | abduction 45, adduction 30; internal and external rotation 45 (AAOS 1965) |
//! | `*Leg.flex` | −10…150 | knee flexion 150 (AAOS 1965), 142–144 active (Soucie 2011); hyperextension 2–5° in healthy adults, beyond in hypermobile ones (Soucie 2011) |
//! | `*Foot.flex` / `.bend` | −45…30 / ±30 | ankle plantar flexion 50, dorsiflexion 20; inversion 35, eversion 15–25 (AAOS 1965; Soucie 2011) |
//!
//! AAOS 1965: American Academy of Orthopaedic Surgeons, *Joint motion:
//! method of measuring and recording*. Soucie et al. 2011, *Range of motion
//! measurements: reference values and a database for comparison studies*,
//! Haemophilia 17:500. The root's turns (`Hips.*`) are not a joint's and
//! have wide limits.
//!
//! World frame as in [`crate::camera`]: metres, `z` up; the standard body
//! stands at the origin facing `−y` (towards the synthetic rig's cameras).
//!
//! ## Derivatives
//!
//! A point `x` carried by joint `J` moves with every DOF of `J` and its
//! ancestors: for a rotation about world axis `a` through the DOF's joint
//! origin `p`, `∂x/∂θ = a × (x − p)`; for a root translation along `e`,
//! `∂x/∂t = e`; for a shape value `q_j` in the offset of an ancestor-or-self
//! joint `K`, `∂x/∂q_j = R_parent(K) v_j` (the offset's world direction).
//! [`BodyModel::point_jacobian`] returns these; they are tested against
//! central differences.
//!
//! ## Ellipsoids (section 4.2.2, Eq. 3)
//!
//! Each joint's bone carries the ellipsoid
//! `(x/ω)² + (y/ω)² + ((z − l)/l)² = 1` in the joint's frame, `l` half the
//! bone's length and `ω` half its width ([`BodyModel::ellipsoid`]).
//!
//! ## The complete animation model (section 4.1)
//!
//! [`metaballs`]: ellipsoidal metaballs on the skeleton, sized by the fitted
//! simplified model; [`skin`]: their implicit surface sampled along
//! cross-sections, B-spline patches through the samples tessellated into one
//! closed mesh, deformed by the skeleton; [`contact`]: the knees, elbows
//! and upper arms pressed where the parts meet; [`untangle`]: what still
//! crosses at the shoulders and hips taken apart; [`refine`]: the metaballs
//! adjusted to observed skin points; [`mesh`]: the checks of that mesh
//! (closed, self-intersections).

/// Joint influences per vertex of the skin (glTF's `JOINTS_0` /
/// `WEIGHTS_0`): a constant of the body's leaf, so that the skin, the
/// contact and the untangling share it without importing each other.
pub const INFLUENCES: usize = 4;

pub mod contact;
pub mod mesh;
pub mod metaballs;
pub mod refine;
pub mod skin;
pub mod surface;
pub mod untangle;

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

/// A joint's local axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// `x`: flexion for limbs.
    X,
    /// `y`: abduction.
    Y,
    /// `z`: along the bone, twist.
    Z,
}

impl Axis {
    /// The unit vector.
    #[must_use]
    pub fn unit(self) -> Vector3<f64> {
        match self {
            Self::X => Vector3::x(),
            Self::Y => Vector3::y(),
            Self::Z => Vector3::z(),
        }
    }

    /// `S`: the cyclic permutation that takes `z` onto this axis.
    #[must_use]
    pub fn swap(self) -> Matrix3<f64> {
        match self {
            Self::X => Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
            Self::Y => Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0),
            Self::Z => Matrix3::identity(),
        }
    }

    /// The BVH channel name of a rotation about this axis.
    #[must_use]
    pub fn bvh_rotation(self) -> &'static str {
        match self {
            Self::X => "Xrotation",
            Self::Y => "Yrotation",
            Self::Z => "Zrotation",
        }
    }
}

/// What a degree of freedom does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DofKind {
    /// A rotation about the joint's axis, radians.
    Rotation(Axis),
    /// A translation of the root along a world axis, metres.
    Translation(Axis),
}

/// One degree of freedom.
#[derive(Clone, Debug, PartialEq)]
pub struct Dof {
    /// `Joint.kind`, e.g. `LeftForeArm.flex`.
    pub name: String,
    /// The joint it moves.
    pub joint: usize,
    /// Rotation or translation, and about which axis.
    pub kind: DofKind,
    /// Anatomical limits (radians, or metres for translations).
    pub limits: (f64, f64),
}

impl Dof {
    /// Whether it places the body rather than postures it: the root's
    /// heading or one of its translations.
    #[must_use]
    pub fn places_the_body(&self) -> bool {
        self.name == "Hips.heading" || matches!(self.kind, DofKind::Translation(_))
    }
}

/// One joint with its bone.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Its name (as animation tools know it: `Hips`, `LeftUpLeg`, …).
    pub name: String,
    /// Its parent, `None` for the root.
    pub parent: Option<usize>,
    /// Rotation of the joint's frame in its parent's at zero angles.
    pub rest_rotation: Rotation3<f64>,
    /// The offset from the parent's joint, in the parent's frame: shape
    /// values along unit vectors.
    pub offset: Vec<(usize, Vector3<f64>)>,
    /// Its DOFs (indices into [`BodyModel::dofs`]), in order.
    pub dofs: Vec<usize>,
    /// Shape index of its bone's length, metres.
    pub length: usize,
    /// Shape index of its bone's half width, metres.
    pub width: usize,
}

/// A skeleton with its DOFs and shape parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyModel {
    /// Joints, parents first.
    pub joints: Vec<Joint>,
    /// DOFs in pose-vector order.
    pub dofs: Vec<Dof>,
    /// Names of the shape values (`LeftLeg.length`, `hips.half_width`, …).
    pub shape_names: Vec<String>,
    /// The standard body's shape, metres.
    pub standard_shape: Vec<f64>,
}

/// A shape or pose of another length than the model's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the {what} has {found} values; the model needs {expected}")]
pub struct PoseLengthError {
    /// "shape" or "pose".
    pub what: &'static str,
    /// Its length.
    pub found: usize,
    /// The model's.
    pub expected: usize,
}

impl PoseLengthError {
    /// `Ok` when `found == expected`.
    fn check(what: &'static str, found: usize, expected: usize) -> Result<(), Self> {
        if found == expected {
            Ok(())
        } else {
            Err(Self {
                what,
                found,
                expected,
            })
        }
    }
}

/// Joint frames of one posed body.
#[derive(Clone, Debug, PartialEq)]
pub struct Kinematics {
    /// Per joint, its frame in the world after its DOFs.
    pub world_from_joint: Vec<Isometry3<f64>>,
    /// Per DOF, its world axis and the point it turns about (its joint's
    /// origin).
    pub dof_axes: Vec<(Vector3<f64>, Point3<f64>)>,
    /// Per joint, its parent's frame rotation (identity for the root).
    pub parent_rotation: Vec<Rotation3<f64>>,
}

impl Kinematics {
    /// The derivatives of a point at world `point` carried by joint `joint`
    /// (see the module documentation), as `(index, ∂x/∂value)` with `index`
    /// a pose index below `model.dofs.len()` or `model.dofs.len()` plus a
    /// shape index; a shape index may come more than once (the columns add).
    pub fn point_columns(
        &self,
        model: &BodyModel,
        joint: usize,
        point: &Point3<f64>,
        mut column: impl FnMut(usize, Vector3<f64>),
    ) {
        let n_pose = model.dofs.len();
        let mut current = Some(joint);
        while let Some(j) = current {
            let chain_joint = &model.joints[j];
            for &k in &chain_joint.dofs {
                let (axis, pivot) = self.dof_axes[k];
                column(
                    k,
                    match model.dofs[k].kind {
                        DofKind::Rotation(_) => axis.cross(&(point - pivot)),
                        DofKind::Translation(_) => axis,
                    },
                );
            }
            for (q, v) in &chain_joint.offset {
                column(n_pose + q, self.parent_rotation[j] * v);
            }
            current = chain_joint.parent;
        }
    }
}

/// A point's world position and its derivatives.
#[derive(Clone, Debug, PartialEq)]
pub struct PointJacobian {
    /// World position, metres.
    pub position: Point3<f64>,
    /// `∂x/∂pose`, 3 × DOFs (m/rad, or 1 for translations).
    pub d_pose: DMatrix<f64>,
    /// `∂x/∂shape`, 3 × shape values.
    pub d_shape: DMatrix<f64>,
}

/// Builder of the standard skeleton.
struct Builder {
    model: BodyModel,
}

impl Builder {
    fn shape(&mut self, name: &str, value: f64) -> usize {
        self.model.shape_names.push(name.to_owned());
        self.model.standard_shape.push(value);
        self.model.shape_names.len() - 1
    }

    /// A joint with its bone (`length`, `half_width`) and rotational DOFs
    /// `(kind, axis, limits in degrees)`.
    fn joint(
        &mut self,
        name: &str,
        parent: Option<usize>,
        rest_rotation: Rotation3<f64>,
        offset: Vec<(usize, Vector3<f64>)>,
        (length, half_width): (f64, f64),
        dofs: &[(&str, Axis, (f64, f64))],
    ) -> usize {
        let index = self.model.joints.len();
        let length = self.shape(&format!("{name}.length"), length);
        let width = self.shape(&format!("{name}.half_width"), half_width);
        let dof_indices = dofs
            .iter()
            .map(|&(kind, axis, (low, high))| {
                self.model.dofs.push(Dof {
                    name: format!("{name}.{kind}"),
                    joint: index,
                    kind: DofKind::Rotation(axis),
                    limits: (low.to_radians(), high.to_radians()),
                });
                self.model.dofs.len() - 1
            })
            .collect();
        self.model.joints.push(Joint {
            name: name.to_owned(),
            parent,
            rest_rotation,
            offset,
            dofs: dof_indices,
            length,
            width,
        });
        index
    }
}

/// A rotation whose columns are the joint's axes in its parent's frame.
fn axes(x: Vector3<f64>, y: Vector3<f64>, z: Vector3<f64>) -> Rotation3<f64> {
    Rotation3::from_basis_unchecked(&[x, y, z])
}

impl BodyModel {
    /// The standard body of 39 DOFs: an adult of 1.75 m (shape values in
    /// [`Self::standard_shape`]).
    #[must_use]
    #[allow(
        clippy::too_many_lines,
        reason = "the skeleton reads best as one table"
    )]
    pub fn standard() -> Self {
        let mut b = Builder {
            model: Self {
                joints: Vec::new(),
                dofs: Vec::new(),
                shape_names: Vec::new(),
                standard_shape: Vec::new(),
            },
        };
        let (ex, ey, ez) = (Vector3::x(), Vector3::y(), Vector3::z());
        // Hips: z up, x to the person's left, facing −y.
        let hips = b.joint(
            "Hips",
            None,
            Rotation3::identity(),
            Vec::new(),
            (0.10, 0.16),
            &[
                ("heading", Axis::Z, (-360.0, 360.0)),
                ("tilt", Axis::X, (-90.0, 90.0)),
                ("roll", Axis::Y, (-90.0, 90.0)),
            ],
        );
        // The root's translations come first in the pose vector's joint.
        let translations: Vec<usize> = [("x", Axis::X), ("y", Axis::Y), ("z", Axis::Z)]
            .iter()
            .map(|&(name, axis)| {
                b.model.dofs.push(Dof {
                    name: format!("Hips.{name}"),
                    joint: hips,
                    kind: DofKind::Translation(axis),
                    limits: (-100.0, 100.0),
                });
                b.model.dofs.len() - 1
            })
            .collect();
        let rotations = std::mem::take(&mut b.model.joints[hips].dofs);
        b.model.joints[hips].dofs = translations.into_iter().chain(rotations).collect();
        let pelvis = b.model.joints[hips].length;
        let hip_half_width = b.shape("hips.half_width", 0.09);
        let shoulder_half_width = b.shape("shoulders.half_width", 0.18);
        let spine = b.joint(
            "Spine",
            Some(hips),
            Rotation3::identity(),
            vec![(pelvis, ez)],
            (0.45, 0.14),
            &[
                ("flex", Axis::X, (-40.0, 90.0)),
                ("bend", Axis::Y, (-40.0, 40.0)),
                ("twist", Axis::Z, (-50.0, 50.0)),
            ],
        );
        let spine_length = b.model.joints[spine].length;
        let neck = b.joint(
            "Neck",
            Some(spine),
            Rotation3::identity(),
            vec![(spine_length, ez)],
            (0.10, 0.05),
            &[
                ("flex", Axis::X, (-50.0, 60.0)),
                ("twist", Axis::Z, (-70.0, 70.0)),
            ],
        );
        let neck_length = b.model.joints[neck].length;
        b.joint(
            "Head",
            Some(neck),
            Rotation3::identity(),
            vec![(neck_length, ez)],
            (0.22, 0.09),
            &[
                ("flex", Axis::X, (-40.0, 40.0)),
                ("bend", Axis::Y, (-40.0, 40.0)),
            ],
        );
        for (side, sign) in [("Left", 1.0), ("Right", -1.0)] {
            // Arms hang down: z down, x to the left (flexion forward is a
            // rotation about x), y = z × x.
            let down = axes(ex, -ey, -ez);
            let arm = b.joint(
                &format!("{side}Arm"),
                Some(spine),
                down,
                vec![(spine_length, ez), (shoulder_half_width, ex * sign)],
                (0.30, 0.05),
                &[
                    ("flex", Axis::X, (-180.0, 60.0)),
                    // Outward (away from the body) is a positive turn on
                    // the left and a negative one on the right.
                    (
                        "abduct",
                        Axis::Y,
                        if sign > 0.0 {
                            (-40.0, 180.0)
                        } else {
                            (-180.0, 40.0)
                        },
                    ),
                    ("twist", Axis::Z, (-90.0, 90.0)),
                ],
            );
            let upper = b.model.joints[arm].length;
            let forearm = b.joint(
                &format!("{side}ForeArm"),
                Some(arm),
                Rotation3::identity(),
                vec![(upper, ez)],
                (0.27, 0.04),
                &[
                    ("flex", Axis::X, (-160.0, 0.0)),
                    ("twist", Axis::Z, (-90.0, 90.0)),
                ],
            );
            let lower = b.model.joints[forearm].length;
            b.joint(
                &format!("{side}Hand"),
                Some(forearm),
                Rotation3::identity(),
                vec![(lower, ez)],
                (0.18, 0.035),
                &[
                    ("flex", Axis::X, (-80.0, 80.0)),
                    ("bend", Axis::Y, (-30.0, 30.0)),
                ],
            );
            let thigh = b.joint(
                &format!("{side}UpLeg"),
                Some(hips),
                down,
                vec![(hip_half_width, ex * sign)],
                (0.45, 0.08),
                &[
                    ("flex", Axis::X, (-120.0, 30.0)),
                    ("abduct", Axis::Y, (-45.0, 45.0)),
                    ("twist", Axis::Z, (-45.0, 45.0)),
                ],
            );
            let thigh_length = b.model.joints[thigh].length;
            let shank = b.joint(
                &format!("{side}Leg"),
                Some(thigh),
                Rotation3::identity(),
                vec![(thigh_length, ez)],
                (0.43, 0.055),
                // Flexion to 150° (AAOS 1965; Soucie 2011: 142–144° active),
                // hyperextension to −10° (healthy adults reach −2 to −5°,
                // hypermobile ones beyond; Soucie 2011).
                &[("flex", Axis::X, (-10.0, 150.0))],
            );
            let shank_length = b.model.joints[shank].length;
            // The foot points forward (−y of the body, which is +y of the
            // shank's frame since that frame is turned upside down).
            b.joint(
                &format!("{side}Foot"),
                Some(shank),
                axes(ex, -ez, ey),
                vec![(shank_length, ez)],
                (0.20, 0.04),
                &[
                    ("flex", Axis::X, (-45.0, 30.0)),
                    ("bend", Axis::Y, (-30.0, 30.0)),
                ],
            );
        }
        b.model
    }

    /// Index of the joint named `name`.
    #[must_use]
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Index of the DOF named `name`.
    #[must_use]
    pub fn dof_index(&self, name: &str) -> Option<usize> {
        self.dofs.iter().position(|d| d.name == name)
    }

    /// The joints whose parent is `joint`, in order.
    pub fn children(&self, joint: usize) -> impl Iterator<Item = usize> + '_ {
        (0..self.joints.len()).filter(move |&c| self.joints[c].parent == Some(joint))
    }

    /// Whether joints `a` and `b` are one, or parent and child: their bones'
    /// skins meet at a joint.
    #[must_use]
    pub fn meet_at_a_joint(&self, a: usize, b: usize) -> bool {
        a == b || self.joints[a].parent == Some(b) || self.joints[b].parent == Some(a)
    }

    /// The pose vector with every DOF at 0 (standing, arms down).
    #[must_use]
    pub fn rest_pose(&self) -> Vec<f64> {
        vec![0.0; self.dofs.len()]
    }

    /// Whether `shape` and `pose` have this model's lengths.
    ///
    /// # Errors
    /// [`PoseLengthError`] naming the first of the two that does not.
    pub fn check_lengths(&self, shape: &[f64], pose: &[f64]) -> Result<(), PoseLengthError> {
        PoseLengthError::check("shape", shape.len(), self.standard_shape.len())?;
        PoseLengthError::check("pose", pose.len(), self.dofs.len())
    }

    /// The body posed: joint frames and DOF axes.
    ///
    /// # Errors
    /// [`PoseLengthError`] when `shape` or `pose` is not of this model's
    /// length: a short pose is refused, never read as zeros.
    pub fn forward(&self, shape: &[f64], pose: &[f64]) -> Result<Kinematics, PoseLengthError> {
        self.check_lengths(shape, pose)?;
        // In range after the check: every offset names a shape value and
        // every DOF index is below `dofs.len()` by construction.
        let value = |v: &[f64], k: usize| v.get(k).copied().unwrap_or(f64::NAN);
        let mut world_from_joint: Vec<Isometry3<f64>> = Vec::with_capacity(self.joints.len());
        let mut parent_rotation = Vec::with_capacity(self.joints.len());
        let mut dof_axes = vec![(Vector3::zeros(), Point3::origin()); self.dofs.len()];
        for joint in &self.joints {
            let parent = joint
                .parent
                .map_or_else(Isometry3::identity, |p| world_from_joint[p]);
            let offset: Vector3<f64> = joint.offset.iter().map(|(q, v)| v * value(shape, *q)).sum();
            // Root translations act in the world before anything else.
            let mut translation = Vector3::zeros();
            for &k in &joint.dofs {
                if let DofKind::Translation(axis) = self.dofs[k].kind {
                    translation += axis.unit() * value(pose, k);
                    dof_axes[k] = (axis.unit(), Point3::origin());
                }
            }
            let origin = Isometry3::from_parts(
                Translation3::from(
                    parent.translation.vector + parent.rotation * offset + translation,
                ),
                parent.rotation * UnitQuaternion::from_rotation_matrix(&joint.rest_rotation),
            );
            // Π (D_ini · R_z(θ)) · D_close, accumulated as a rotation.
            let mut rotation = origin.rotation.to_rotation_matrix().into_inner();
            let mut previous_swap = Matrix3::identity();
            for &k in &joint.dofs {
                let DofKind::Rotation(axis) = self.dofs[k].kind else {
                    continue;
                };
                let swap = axis.swap();
                rotation *= swap * previous_swap.transpose();
                dof_axes[k] = (
                    rotation * Vector3::z(),
                    Point3::from(origin.translation.vector),
                );
                rotation *=
                    Rotation3::from_axis_angle(&Vector3::z_axis(), value(pose, k)).into_inner();
                previous_swap = swap;
            }
            rotation *= previous_swap.transpose();
            parent_rotation.push(parent.rotation.to_rotation_matrix());
            world_from_joint.push(Isometry3::from_parts(
                origin.translation,
                // A product of rotations: orthonormal to rounding, so the
                // direct conversion (not the iterative one) serves.
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rotation)),
            ));
        }
        Ok(Kinematics {
            world_from_joint,
            dof_axes,
            parent_rotation,
        })
    }

    /// A point fixed in joint `joint`'s frame at `local`, in the world, with
    /// its derivatives (see the module documentation).
    #[must_use]
    pub fn point_jacobian(
        &self,
        kinematics: &Kinematics,
        joint: usize,
        local: &Point3<f64>,
    ) -> PointJacobian {
        let position = kinematics.world_from_joint[joint] * local;
        let n_pose = self.dofs.len();
        let mut d_pose = DMatrix::zeros(3, n_pose);
        let mut d_shape = DMatrix::zeros(3, self.standard_shape.len());
        kinematics.point_columns(self, joint, &position, |index, derivative| {
            let mut column = if index < n_pose {
                d_pose.column_mut(index)
            } else {
                d_shape.column_mut(index - n_pose)
            };
            column += derivative;
        });
        PointJacobian {
            position,
            d_pose,
            d_shape,
        }
    }

    /// Joint positions (frame origins) in the world.
    ///
    /// # Errors
    /// As [`BodyModel::forward`].
    pub fn joint_positions(
        &self,
        shape: &[f64],
        pose: &[f64],
    ) -> Result<Vec<Point3<f64>>, PoseLengthError> {
        Ok(self
            .forward(shape, pose)?
            .world_from_joint
            .iter()
            .map(|frame| Point3::from(frame.translation.vector))
            .collect())
    }

    /// Eq. 3 for joint `joint`'s ellipsoid at a point in the joint's frame:
    /// `(x/ω)² + (y/ω)² + ((z − l)/l)²`, 1 on the surface (`l` half the bone
    /// length, `ω` its half width).
    ///
    /// # Errors
    /// [`PoseLengthError`] when `shape` is not of this model's length.
    pub fn ellipsoid(
        &self,
        shape: &[f64],
        joint: usize,
        local: &Point3<f64>,
    ) -> Result<f64, PoseLengthError> {
        PoseLengthError::check("shape", shape.len(), self.standard_shape.len())?;
        let j = &self.joints[joint];
        Ok(ellipsoid_value(
            0.5 * shape[j.length],
            shape[j.width],
            local,
        ))
    }
}

/// Eq. 3 for an ellipsoid of half length `half_length` and half width
/// `half_width` along `z` from the origin, at `local`.
pub(crate) fn ellipsoid_value(half_length: f64, half_width: f64, local: &Point3<f64>) -> f64 {
    (local.x / half_width).powi(2)
        + (local.y / half_width).powi(2)
        + ((local.z - half_length) / half_length).powi(2)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    fn some_pose(model: &BodyModel) -> Vec<f64> {
        model
            .dofs
            .iter()
            .enumerate()
            .map(|(k, dof)| {
                let (low, high) = dof.limits;
                let t = 0.5 + 0.4 * (k as f64 * 1.7).sin();
                match dof.kind {
                    DofKind::Translation(_) => 0.3 * (k as f64).cos(),
                    DofKind::Rotation(_) => low.max(-1.0) + t * (high.min(1.0) - low.max(-1.0)),
                }
            })
            .collect()
    }

    #[test]
    fn the_standard_body_has_about_forty_dofs_and_stands_upright() {
        let model = BodyModel::standard();
        assert_eq!(model.dofs.len(), 39);
        for name in [
            "Hips",
            "Spine",
            "Neck",
            "Head",
            "LeftArm",
            "LeftForeArm",
            "LeftHand",
            "RightUpLeg",
            "RightLeg",
            "RightFoot",
        ] {
            assert!(model.joint_index(name).is_some(), "{name}");
        }
        let shape = &model.standard_shape;
        let joints = model.joint_positions(shape, &model.rest_pose()).unwrap();
        let at = |name: &str| joints[model.joint_index(name).expect("joint")];
        // Feet below the hips, head above, arms hanging at the sides.
        assert!(
            (at("LeftFoot").z - (-0.88)).abs() < 1e-9,
            "{}",
            at("LeftFoot")
        );
        assert!((at("Head").z - 0.65).abs() < 1e-9);
        assert!(at("LeftHand").x > 0.1 && at("RightHand").x < -0.1);
        assert!((at("LeftForeArm").z - (at("LeftArm").z - 0.30)).abs() < 1e-9);
        // Either arm may be raised sideways to horizontal within its limits.
        for (side, outward_x) in [("Left", 1.0), ("Right", -1.0)] {
            let dof = model
                .dof_index(&format!("{side}Arm.abduct"))
                .expect("abduct");
            let (low, high) = model.dofs[dof].limits;
            let raised = [90_f64.to_radians(), -90_f64.to_radians()]
                .into_iter()
                .find(|&angle| {
                    let mut pose = model.rest_pose();
                    pose[dof] = angle;
                    let hand = model.joint_index(&format!("{side}Hand")).expect("hand");
                    let arm = model.joint_index(&format!("{side}Arm")).expect("arm");
                    let at = model.joint_positions(shape, &pose).unwrap();
                    (at[hand].x - at[arm].x) * outward_x > 0.25
                })
                .expect("a sideways raise");
            assert!(
                (low..=high).contains(&raised),
                "{side}: {raised} outside {low}..{high}"
            );
        }
        // Knee flexion bends the shank backwards (+y: the body faces −y).
        let mut pose = model.rest_pose();
        pose[model.dof_index("LeftLeg.flex").expect("knee")] = 1.0;
        let bent = model.joint_positions(shape, &pose).unwrap();
        assert!(bent[model.joint_index("LeftFoot").expect("foot")].y > 0.3);
    }

    #[test]
    fn a_pose_or_shape_of_another_length_is_refused_not_read_as_zeros() {
        let model = BodyModel::standard();
        let shape = &model.standard_shape;
        let (dofs, values) = (model.dofs.len(), shape.len());
        let short_pose = vec![0.1; dofs - 1];
        assert_eq!(
            model.forward(shape, &short_pose).err(),
            Some(PoseLengthError {
                what: "pose",
                found: dofs - 1,
                expected: dofs
            })
        );
        let long_shape = vec![0.3; values + 2];
        assert_eq!(
            model.joint_positions(&long_shape, &model.rest_pose()).err(),
            Some(PoseLengthError {
                what: "shape",
                found: values + 2,
                expected: values
            })
        );
        let error = model.ellipsoid(&[], 0, &Point3::origin()).unwrap_err();
        assert_eq!((error.what, error.found), ("shape", 0));
        assert_eq!(
            error.to_string(),
            format!("the shape has 0 values; the model needs {values}")
        );
        assert!(model.forward(shape, &model.rest_pose()).is_ok());
        let surface = surface::BodySurface::new(&model, shape, &short_pose);
        assert!(surface.is_err());
        let bvh = crate::export::to_bvh(&model, shape, &[model.rest_pose(), short_pose], 0.04);
        assert_eq!(bvh.unwrap_err().found, dofs - 1);
        assert!(crate::export::angles_csv(&model, &[vec![0.0; dofs + 1]], 0.04).is_err());
    }

    #[test]
    fn point_jacobians_match_central_differences() {
        let model = BodyModel::standard();
        let shape: Vec<f64> = model.standard_shape.iter().map(|v| v * 1.05).collect();
        let pose = some_pose(&model);
        let kinematics = model.forward(&shape, &pose).unwrap();
        let h = 1e-6;
        for joint in [
            model.joint_index("LeftHand"),
            model.joint_index("RightFoot"),
            model.joint_index("Head"),
        ]
        .into_iter()
        .flatten()
        {
            let local = Point3::new(0.02, -0.03, 0.07);
            let analytic = model.point_jacobian(&kinematics, joint, &local);
            let at = |shape: &[f64], pose: &[f64]| {
                model.forward(shape, pose).unwrap().world_from_joint[joint] * local
            };
            for k in 0..pose.len() {
                let (mut plus, mut minus) = (pose.clone(), pose.clone());
                plus[k] += h;
                minus[k] -= h;
                let numeric = (at(&shape, &plus) - at(&shape, &minus)) / (2.0 * h);
                let error = (numeric - analytic.d_pose.column(k)).norm();
                assert!(
                    error < 1e-7,
                    "{} wrt {}: {error}",
                    model.joints[joint].name,
                    model.dofs[k].name
                );
            }
            for q in 0..shape.len() {
                let (mut plus, mut minus) = (shape.clone(), shape.clone());
                plus[q] += h;
                minus[q] -= h;
                let numeric = (at(&plus, &pose) - at(&minus, &pose)) / (2.0 * h);
                let error = (numeric - analytic.d_shape.column(q)).norm();
                assert!(
                    error < 1e-7,
                    "{} wrt {}: {error}",
                    model.joints[joint].name,
                    model.shape_names[q]
                );
            }
        }
    }

    #[test]
    fn each_dof_turns_about_its_local_z_after_the_axis_swap() {
        for axis in [Axis::X, Axis::Y, Axis::Z] {
            let s = axis.swap();
            assert!((s * Vector3::z() - axis.unit()).norm() < 1e-12);
            assert!((s.determinant() - 1.0).abs() < 1e-12);
            let theta = 0.4;
            let via_z = s
                * Rotation3::from_axis_angle(&Vector3::z_axis(), theta).into_inner()
                * s.transpose();
            let direct =
                Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis.unit()), theta)
                    .into_inner();
            assert!((via_z - direct).norm() < 1e-12);
        }
    }

    #[test]
    fn the_ellipsoid_is_one_on_its_surface() {
        let model = BodyModel::standard();
        let shape = &model.standard_shape;
        let thigh = model.joint_index("LeftUpLeg").expect("thigh");
        let (l, w) = (
            0.5 * shape[model.joints[thigh].length],
            shape[model.joints[thigh].width],
        );
        for local in [
            Point3::new(w, 0.0, l),
            Point3::new(0.0, -w, l),
            Point3::new(0.0, 0.0, 2.0 * l),
            Point3::origin(),
        ] {
            assert!((model.ellipsoid(shape, thigh, &local).unwrap() - 1.0).abs() < 1e-12);
        }
        assert!(
            model
                .ellipsoid(shape, thigh, &Point3::new(0.0, 0.0, l))
                .unwrap()
                < 1e-12
        );
    }
}
