//! Ellipsoidal metaballs: the muscle and fat layer of the complete animation
//! model (section 4.1 of the paper, after Shen and Thalmann 1995).
//!
//! ## Field
//!
//! Metaball `i` sits in joint `j(i)`'s frame at centre `c_i` with semi-axes
//! `r_i` (the surface it would have alone). A world point `x` has the local
//! coordinates `q = R_jᵀ (x − t_j) − c_i` and the ellipsoidal distance
//! `s² = Σ_k (q_k / (ρ s_i r_ik))²`, `s_i` the metaball's thickness scale
//! (1 by default; it scales the two cross-section axes, not the one along
//! the bone) and `ρ = 1 / √(1 − T^{1/3})` the ratio of the influence
//! ellipsoid to the isolated surface. Its density is the compact
//! polynomial `f_i = (1 − s²)³` for `s² < 1`, 0 beyond (C² at the edge), and
//! the skin is the level set `F(x) = Σ_i f_i(x) = T` ([`THRESHOLD`]):
//! alone, a metaball's surface is exactly its ellipsoid `s² = 1/ρ²`; near
//! one another, their fields add and blend the shapes smoothly.
//!
//! ## Derivatives
//!
//! `∇_x f_i = −6 (1 − s²)² R_j D q` with `D = diag(1/(ρ s_i r_ik)²)`; and
//! for the thickness scale,
//! `∂f_i/∂s_i = 6 (1 − s²)² (q_x² D_x + q_y² D_y) / s_i`. Both are tested
//! against central differences.
//!
//! ## The standard arrangement
//!
//! [`MetaballBody::standard`] places a few metaballs along each bone (a
//! table of anatomical profiles in fractions of the bone's length and half
//! width), then scales each bone's cross-sections so that, alone, the
//! bone's metaballs give the skin the fitted half width at mid-bone: the
//! fitted simplified model of section 4.2 sizes the complete one.

use nalgebra::{Isometry3, Point3, Vector3};

use super::{BodyModel, Kinematics};

/// The field's iso-value of the skin, `T`.
pub const THRESHOLD: f64 = 0.2;

/// `ρ`: the influence ellipsoid's size relative to the isolated surface's.
#[must_use]
pub fn influence_ratio() -> f64 {
    1.0 / (1.0 - libm::cbrt(THRESHOLD)).sqrt()
}

/// One ellipsoidal metaball.
#[derive(Clone, Debug, PartialEq)]
pub struct Metaball {
    /// The joint carrying it.
    pub joint: usize,
    /// Its centre in the joint's frame, metres.
    pub centre_in_joint: Point3<f64>,
    /// The semi-axes of its isolated surface along the joint's `x`, `y`,
    /// `z`, metres.
    pub radii_m: Vector3<f64>,
    /// Thickness scale `s_i`: multiplies the `x` and `y` semi-axes (what
    /// the refinement against observations adjusts).
    pub thickness: f64,
}

impl Metaball {
    /// The local offset `q` and the scaled inverse squares `D` of a point
    /// given in the joint's frame.
    fn local(&self, point_in_joint: &Point3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let rho = influence_ratio();
        let q = point_in_joint - self.centre_in_joint;
        let axes = Vector3::new(
            rho * self.thickness * self.radii_m.x,
            rho * self.thickness * self.radii_m.y,
            rho * self.radii_m.z,
        );
        let d = axes.map(|a| 1.0 / (a * a));
        (q, d)
    }

    /// Density at a point in the joint's frame.
    #[must_use]
    pub fn density(&self, point_in_joint: &Point3<f64>) -> f64 {
        let (q, d) = self.local(point_in_joint);
        let s2 = q.component_mul(&q).dot(&d);
        if s2 >= 1.0 { 0.0 } else { (1.0 - s2).powi(3) }
    }

    /// Density and its gradient with respect to the point, both in the
    /// joint's frame.
    #[must_use]
    pub fn density_gradient(&self, point_in_joint: &Point3<f64>) -> (f64, Vector3<f64>) {
        let (q, d) = self.local(point_in_joint);
        let s2 = q.component_mul(&q).dot(&d);
        if s2 >= 1.0 {
            return (0.0, Vector3::zeros());
        }
        let g = 1.0 - s2;
        // ∂f/∂q = 3 g² · (−2 D q)
        (g * g * g, -6.0 * g * g * d.component_mul(&q))
    }

    /// `∂f_i/∂s_i` at a point in the joint's frame.
    #[must_use]
    pub fn density_by_thickness(&self, point_in_joint: &Point3<f64>) -> f64 {
        let (q, d) = self.local(point_in_joint);
        let s2 = q.component_mul(&q).dot(&d);
        if s2 >= 1.0 {
            return 0.0;
        }
        let g = 1.0 - s2;
        // s² = (q_x² D_x + q_y² D_y) ∝ 1/s_i², so ∂s²/∂s_i = −2 (…) / s_i.
        6.0 * g * g * (q.x * q.x * d.x + q.y * q.y * d.y) / self.thickness
    }
}

/// A body's metaballs, with the joint frames they are posed in.
#[derive(Clone, Debug, PartialEq)]
pub struct MetaballBody {
    /// All metaballs, grouped by joint.
    pub metaballs: Vec<Metaball>,
}

/// A metaball of the standard profile table: centre at `t` of the bone's
/// length (plus an offset across it in half widths), semi-axes in half
/// widths (`x`, `y`) and bone lengths (`z`).
struct Profile {
    t: f64,
    across: (f64, f64),
    radii: (f64, f64, f64),
}

const fn ball(t: f64, rx: f64, ry: f64, rz: f64) -> Profile {
    Profile {
        t,
        across: (0.0, 0.0),
        radii: (rx, ry, rz),
    }
}

const fn ball_at(t: f64, across: (f64, f64), rx: f64, ry: f64, rz: f64) -> Profile {
    Profile {
        t,
        across,
        radii: (rx, ry, rz),
    }
}

/// The standard anatomical arrangement, per joint name (suffix after
/// `Left`/`Right`). Joint frames: `z` along the bone, `x` the flexion axis
/// (left–right for the trunk and limbs at rest), `y` back (trunk) or front
/// (limbs hanging down); the foot's `y` is up.
fn profile(joint: &str) -> &'static [Profile] {
    let name = joint.trim_start_matches("Left").trim_start_matches("Right");
    match name {
        // The pelvis: wide, shallow; its bone runs up to the spine.
        "Hips" => const { &[ball(0.1, 0.95, 0.68, 1.3), ball(0.7, 0.9, 0.62, 0.9)] },
        // Abdomen, waist, chest, upper chest.
        "Spine" => {
            const {
                &[
                    ball(0.1, 1.05, 0.75, 0.2),
                    ball(0.35, 1.0, 0.72, 0.2),
                    ball(0.62, 1.12, 0.78, 0.2),
                    ball(0.85, 1.08, 0.72, 0.15),
                    // Trapezius, from the neck to the shoulders.
                    ball_at(0.97, (0.75, 0.1), 0.55, 0.45, 0.15),
                    ball_at(0.97, (-0.75, 0.1), 0.55, 0.45, 0.15),
                ]
            }
        }
        "Neck" => const { &[ball(0.45, 1.0, 1.0, 0.75)] },
        // Skull; the face in front (−y of the trunk's frame).
        "Head" => {
            const {
                &[
                    ball(0.45, 0.85, 1.0, 0.48),
                    ball_at(0.3, (0.0, -0.35), 0.65, 0.6, 0.3),
                ]
            }
        }
        // Deltoid, biceps, above the elbow.
        "Arm" => {
            const {
                &[
                    ball(0.04, 1.3, 1.3, 0.2),
                    ball(0.35, 1.05, 1.05, 0.25),
                    ball(0.72, 0.9, 0.9, 0.24),
                ]
            }
        }
        "ForeArm" => {
            const {
                &[
                    ball(0.05, 0.95, 0.95, 0.15),
                    ball(0.32, 1.15, 1.0, 0.25),
                    ball(0.72, 0.85, 0.7, 0.25),
                ]
            }
        }
        // Palm and fingers: thin along x, wide along y.
        "Hand" => const { &[ball(0.25, 0.65, 1.3, 0.3), ball(0.65, 0.5, 1.1, 0.3)] },
        "UpLeg" => {
            const {
                &[
                    ball(0.1, 1.05, 1.05, 0.2),
                    ball(0.4, 1.05, 1.05, 0.25),
                    ball(0.75, 0.85, 0.85, 0.22),
                ]
            }
        }
        // Knee, calf (behind: −y of the shank's frame is its back), ankle.
        "Leg" => {
            const {
                &[
                    ball(0.05, 1.0, 1.0, 0.18),
                    ball_at(0.3, (0.0, -0.1), 1.1, 1.1, 0.22),
                    ball(0.7, 0.78, 0.78, 0.25),
                    ball(0.95, 0.7, 0.7, 0.1),
                ]
            }
        }
        // Heel under the ankle, the arch, the toes (the sole is −y).
        "Foot" => {
            const {
                &[
                    ball_at(0.0, (0.0, -0.3), 1.05, 1.1, 0.28),
                    ball_at(0.5, (0.0, -0.3), 1.15, 0.8, 0.32),
                    ball_at(0.85, (0.0, -0.3), 1.1, 0.65, 0.2),
                ]
            }
        }
        _ => &[],
    }
}

impl MetaballBody {
    /// The standard arrangement on a body of shape `shape`: each bone's
    /// profile, its cross-sections scaled so that the bone's metaballs
    /// alone reach the fitted half width at mid-bone (along its `x`).
    #[must_use]
    pub fn standard(model: &BodyModel, shape: &[f64]) -> Self {
        let value = |k: usize| shape.get(k).copied().unwrap_or(0.0);
        let mut metaballs = Vec::new();
        for (index, joint) in model.joints.iter().enumerate() {
            let length = value(joint.length).max(1e-3);
            let half_width = value(joint.width).max(1e-3);
            let mut balls: Vec<Metaball> = profile(&joint.name)
                .iter()
                .map(|p| Metaball {
                    joint: index,
                    centre_in_joint: Point3::new(
                        p.across.0 * half_width,
                        p.across.1 * half_width,
                        p.t * length,
                    ),
                    radii_m: Vector3::new(
                        p.radii.0 * half_width,
                        p.radii.1 * half_width,
                        p.radii.2 * length,
                    ),
                    thickness: 1.0,
                })
                .collect();
            calibrate_bone(&mut balls, length, half_width);
            metaballs.extend(balls);
        }
        Self { metaballs }
    }

    /// Each metaball with a world point in its joint's frame. The point is
    /// transformed once per joint, not once per metaball: they come grouped
    /// by joint.
    pub(crate) fn in_joint_frames<'a>(
        &'a self,
        world_from_joint: &'a [Isometry3<f64>],
        point_in_world: &'a Point3<f64>,
    ) -> impl Iterator<Item = (&'a Metaball, Point3<f64>)> + 'a {
        let mut cached: Option<(usize, Point3<f64>)> = None;
        self.metaballs.iter().map(move |ball| {
            let local = match cached {
                Some((joint, local)) if joint == ball.joint => local,
                _ => {
                    let local =
                        world_from_joint[ball.joint].inverse_transform_point(point_in_world);
                    cached = Some((ball.joint, local));
                    local
                }
            };
            (ball, local)
        })
    }

    /// The skin's field `F` at a world point of the body posed by
    /// `kinematics`.
    #[must_use]
    pub fn field(&self, kinematics: &Kinematics, point_in_world: &Point3<f64>) -> f64 {
        self.in_joint_frames(&kinematics.world_from_joint, point_in_world)
            .map(|(ball, local)| ball.density(&local))
            .sum()
    }

    /// `F` and its world gradient.
    #[must_use]
    pub fn field_gradient(
        &self,
        kinematics: &Kinematics,
        point_in_world: &Point3<f64>,
    ) -> (f64, Vector3<f64>) {
        self.field_gradient_in_frames(&kinematics.world_from_joint, point_in_world)
    }

    /// `F` and its world gradient, with the joint frames `world_from_joint`
    /// alone (one per joint of the model).
    #[must_use]
    pub fn field_gradient_in_frames(
        &self,
        world_from_joint: &[Isometry3<f64>],
        point_in_world: &Point3<f64>,
    ) -> (f64, Vector3<f64>) {
        let mut value = 0.0;
        let mut gradient = Vector3::zeros();
        for (ball, local) in self.in_joint_frames(world_from_joint, point_in_world) {
            let (f, g) = ball.density_gradient(&local);
            value += f;
            gradient += world_from_joint[ball.joint].rotation * g;
        }
        (value, gradient)
    }

    /// The skin point `F = T` nearest to a point along the field's
    /// gradient line through it, within `max_m` either way, or `None`.
    #[must_use]
    pub fn project_to_skin(
        &self,
        kinematics: &Kinematics,
        point_in_world: &Point3<f64>,
        max_m: f64,
    ) -> Option<Point3<f64>> {
        let (value, gradient) = self.field_gradient(kinematics, point_in_world);
        self.skin_along_from(
            kinematics,
            point_in_world,
            value - THRESHOLD,
            &gradient,
            max_m,
        )
    }

    /// The skin point nearest to a point along the line through it in
    /// `direction` (either way), within `max_m`, or `None`. Any such
    /// distance bounds the true distance from above; in a crease the
    /// gradient line can run along the skin where another line meets it.
    #[must_use]
    pub fn skin_along(
        &self,
        kinematics: &Kinematics,
        point_in_world: &Point3<f64>,
        direction: &Vector3<f64>,
        max_m: f64,
    ) -> Option<Point3<f64>> {
        let start = self.field(kinematics, point_in_world) - THRESHOLD;
        self.skin_along_from(kinematics, point_in_world, start, direction, max_m)
    }

    /// [`Self::skin_along`] with the point's level `F − T` already known.
    fn skin_along_from(
        &self,
        kinematics: &Kinematics,
        point_in_world: &Point3<f64>,
        start: f64,
        direction: &Vector3<f64>,
        max_m: f64,
    ) -> Option<Point3<f64>> {
        if start == 0.0 {
            return Some(*point_in_world);
        }
        let direction = direction.try_normalize(1e-30)?;
        let level = |t: f64, d: &Vector3<f64>| {
            self.field(kinematics, &(point_in_world + d * t)) - THRESHOLD
        };
        // 1 mm steps to bracket the crossing (the skin has no feature that
        // thin), then bisection.
        let step = 1e-3;
        let mut t = step;
        while t <= max_m + step {
            for d in [direction, -direction] {
                if level(t, &d) * start <= 0.0 {
                    // 1 mm / 2¹⁶: well below any use of the distance.
                    let distance = bisect(t - step, t, 16, |mid| level(mid, &d) * start > 0.0);
                    return (distance <= max_m).then(|| point_in_world + d * distance);
                }
            }
            t += step;
        }
        None
    }

    /// Distance from a point to the skin along the field's gradient line
    /// through it (an upper bound of the true distance), metres, if within
    /// `max_m`.
    #[must_use]
    pub fn distance_to_skin_m(
        &self,
        kinematics: &Kinematics,
        point_in_world: &Point3<f64>,
        max_m: f64,
    ) -> Option<f64> {
        self.project_to_skin(kinematics, point_in_world, max_m)
            .map(|on_skin| (on_skin - point_in_world).norm())
    }

    /// Per joint, the density its metaballs give a world point (the skin
    /// weights' raw material).
    #[must_use]
    pub fn joint_densities(
        &self,
        kinematics: &Kinematics,
        point_in_world: &Point3<f64>,
    ) -> Vec<f64> {
        let mut densities = vec![0.0; kinematics.world_from_joint.len()];
        for (ball, local) in self.in_joint_frames(&kinematics.world_from_joint, point_in_world) {
            densities[ball.joint] += ball.density(&local);
        }
        densities
    }
}

/// Bisection of `[near, far]` for where `stays_near` turns false (true at
/// `near`, false at `far`): `iterations` halvings, then the midpoint of
/// what is left.
pub(crate) fn bisect(
    mut near: f64,
    mut far: f64,
    iterations: usize,
    mut stays_near: impl FnMut(f64) -> bool,
) -> f64 {
    for _ in 0..iterations {
        let mid = 0.5 * (near + far);
        if stays_near(mid) {
            near = mid;
        } else {
            far = mid;
        }
    }
    0.5 * (near + far)
}

/// Scales the cross-sections of one bone's metaballs so that their field
/// alone crosses [`THRESHOLD`] at `half_width` along `x` at mid-bone.
fn calibrate_bone(balls: &mut [Metaball], length: f64, half_width: f64) {
    if balls.is_empty() {
        return;
    }
    let mid = 0.5 * length;
    let field_at = |balls: &[Metaball]| -> f64 {
        balls
            .iter()
            .map(|b| b.density(&Point3::new(half_width, 0.0, mid)))
            .sum()
    };
    // F at the target point grows with the scale: bisect on it.
    let scale = bisect(0.2, 3.0, 50, |scale| {
        for b in balls.iter_mut() {
            b.thickness = scale;
        }
        field_at(balls) <= THRESHOLD
    });
    // Bake the scale into the radii: thickness stays 1 as the refinement's
    // starting value.
    for b in balls.iter_mut() {
        b.radii_m.x *= scale;
        b.radii_m.y *= scale;
        b.thickness = 1.0;
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    #[test]
    fn an_isolated_metaball_has_its_ellipsoid_for_skin() {
        let ball = Metaball {
            joint: 0,
            centre_in_joint: Point3::new(0.1, 0.0, 0.2),
            radii_m: Vector3::new(0.05, 0.03, 0.1),
            thickness: 1.2,
        };
        for surface in [
            Point3::new(0.1 + 0.06, 0.0, 0.2),
            Point3::new(0.1, -0.036, 0.2),
            Point3::new(0.1, 0.0, 0.3),
        ] {
            assert!((ball.density(&surface) - THRESHOLD).abs() < 1e-12);
        }
    }

    #[test]
    fn density_derivatives_match_central_differences() {
        let ball = Metaball {
            joint: 0,
            centre_in_joint: Point3::new(0.01, -0.02, 0.1),
            radii_m: Vector3::new(0.05, 0.04, 0.12),
            thickness: 0.9,
        };
        let x = Point3::new(0.03, 0.01, 0.15);
        let h = 1e-7;
        let (_, gradient) = ball.density_gradient(&x);
        for k in 0..3 {
            let mut step = Vector3::zeros();
            step[k] = h;
            let numeric = (ball.density(&(x + step)) - ball.density(&(x - step))) / (2.0 * h);
            assert!(
                (numeric - gradient[k]).abs() < 1e-6,
                "{k}: {numeric} vs {}",
                gradient[k]
            );
        }
        let (mut plus, mut minus) = (ball.clone(), ball.clone());
        plus.thickness += h;
        minus.thickness -= h;
        let numeric = (plus.density(&x) - minus.density(&x)) / (2.0 * h);
        assert!((numeric - ball.density_by_thickness(&x)).abs() < 1e-6);
    }

    #[test]
    fn the_world_gradient_matches_central_differences() {
        let model = BodyModel::standard();
        let shape = &model.standard_shape;
        let body = MetaballBody::standard(&model, shape);
        let mut pose = model.rest_pose();
        pose[model.dof_index("LeftLeg.flex").expect("knee")] = 0.8;
        let kinematics = model.forward(shape, &pose).unwrap();
        let knee = Point3::from(
            kinematics.world_from_joint[model.joint_index("LeftLeg").expect("knee")]
                .translation
                .vector,
        ) + Vector3::new(0.03, 0.02, 0.01);
        let (_, gradient) = body.field_gradient(&kinematics, &knee);
        let h = 1e-7;
        for k in 0..3 {
            let mut step = Vector3::zeros();
            step[k] = h;
            let numeric = (body.field(&kinematics, &(knee + step))
                - body.field(&kinematics, &(knee - step)))
                / (2.0 * h);
            assert!((numeric - gradient[k]).abs() < 1e-5, "{k}");
        }
    }

    #[test]
    fn each_bone_alone_reaches_its_fitted_half_width_at_mid_bone() {
        let model = BodyModel::standard();
        let shape: Vec<f64> = model.standard_shape.iter().map(|v| v * 1.1).collect();
        let body = MetaballBody::standard(&model, &shape);
        for (index, joint) in model.joints.iter().enumerate() {
            let own: f64 = body
                .metaballs
                .iter()
                .filter(|b| b.joint == index)
                .map(|b| {
                    b.density(&Point3::new(
                        shape[joint.width],
                        0.0,
                        0.5 * shape[joint.length],
                    ))
                })
                .sum();
            assert!((own - THRESHOLD).abs() < 1e-9, "{}: {own}", joint.name);
        }
    }
}
