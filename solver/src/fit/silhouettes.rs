//! Silhouette rays as observations of the fit (section 5.3): each point of
//! an outline defines a camera ray tangent to the body.
//!
//! ## Exact ray tangency, not tangent planes
//!
//! The paper writes a tangent plane per ray with its unknown contact point
//! (Eq. 11–17) and holds the contact point on the ray by collinearity and a
//! heavily weighted pseudo-observation. For a quadric the contact point has
//! a closed form, so this module eliminates it: in joint `j`'s frame scaled
//! by the spheroid's radii `(ω, ω, l)` (centre at the origin), the ray is
//! `o + λ d` and the spheroid the unit sphere; the ray's closest approach
//!
//! ```text
//! λ* = −(o · d) / |d|²,   E* = |o + λ* d|² = min_λ E(ray(λ))
//! ```
//!
//! is the value of Eq. 9's left side there, and the ray is tangent exactly
//! when `E* = 1`. The residual is that of an attractor at the world point
//! `x* = C + λ* v` (`C` the centre, `v` the unit direction):
//! `ω₀ (1 − √E*) / σ` — about the distance between ray and surface, negative
//! where the ray cuts the limb, positive where it misses it. Its
//! derivatives are those of an attractor held at `x*`: by the envelope
//! theorem `∂E*/∂s = ∂E/∂s` at fixed `λ*`, since `∂E/∂λ = 0` there. So a
//! silhouette ray costs one residual, no extra unknown, and shares
//! [`super::attractors`]' tested Jacobian.
//!
//! Each ray is written, each iteration, against the spheroid it comes
//! closest to tangency with (smallest `|1 − √E*| ω₀`), ahead of the camera.
//! Residuals beyond [`SilhouetteObservations::cutoff_sigma`] saturate, as
//! the attractors' do.

use nalgebra::{Point3, Vector3};

use super::attractors::saturating_surface_residual;
use super::{BodyState, ObservationType, Posed, Residual};
use crate::body::{BodyModel, Kinematics};
pub use crate::silhouette::SilhouetteRay;

/// Silhouette rays with their σ.
#[derive(Clone, Copy, Debug)]
pub struct SilhouetteObservations<'a> {
    /// The rays.
    pub rays: &'a [SilhouetteRay],
    /// A-priori σ of a ray's distance to the surface, metres (the outline's
    /// σ in pixels times the depth over the principal distance).
    pub sigma_m: f64,
    /// Residuals beyond this many σ saturate (they cost the same and pull
    /// nothing).
    pub cutoff_sigma: f64,
}

/// A ray's closest approach to one spheroid.
struct Tangency {
    /// The spheroid's joint.
    joint: usize,
    /// The ray's point closest to it (in its metric), world frame.
    point: Point3<f64>,
    /// That point in the joint's frame.
    local: Point3<f64>,
    /// `E*`, Eq. 9's value there.
    value: f64,
}

impl SilhouetteObservations<'_> {
    /// The spheroid `ray` comes closest to touching.
    fn tangent_spheroid(
        model: &BodyModel,
        shape: &[f64],
        kinematics: &Kinematics,
        ray: &SilhouetteRay,
    ) -> Option<Tangency> {
        let mut best: Option<(f64, Tangency)> = None;
        for (j, joint) in model.joints.iter().enumerate() {
            let (half_length, half_width) = (0.5 * shape[joint.length], shape[joint.width]);
            if half_length <= 0.0 || half_width <= 0.0 {
                continue;
            }
            let frame = &kinematics.world_from_joint[j];
            let radii = Vector3::new(half_width, half_width, half_length);
            let origin = (frame.inverse_transform_point(&ray.origin).coords
                - Vector3::new(0.0, 0.0, half_length))
            .component_div(&radii);
            let direction = frame
                .inverse_transform_vector(&ray.direction)
                .component_div(&radii);
            let lambda = -origin.dot(&direction) / direction.norm_squared();
            if lambda <= 0.0 {
                continue;
            }
            let value = (origin + direction * lambda).norm_squared();
            let measure = (1.0 - value.sqrt()).abs() * model.standard_shape[joint.width];
            if best.as_ref().is_none_or(|b| measure < b.0) {
                let point = ray.origin + ray.direction * lambda;
                let local = frame.inverse_transform_point(&point);
                best = Some((
                    measure,
                    Tangency {
                        joint: j,
                        point,
                        local,
                        value,
                    },
                ));
            }
        }
        best.map(|(_, tangency)| tangency)
    }
}

impl ObservationType for SilhouetteObservations<'_> {
    fn name(&self) -> &'static str {
        "silhouettes"
    }

    fn residuals(&self, posed: &Posed<'_>, out: &mut Vec<Residual>) {
        let (model, kinematics) = (posed.model, posed.kinematics);
        let shape = &posed.state.shape;
        for ray in self.rays {
            let Some(Tangency {
                joint: j,
                point,
                local,
                value,
            }) = Self::tangent_spheroid(model, shape, kinematics, ray)
            else {
                continue;
            };
            out.push(saturating_surface_residual(
                model,
                shape,
                kinematics,
                (j, &point, &local, value),
                (self.sigma_m, self.cutoff_sigma),
            ));
        }
    }
}

/// Rays from `centre` tangent to joint `joint`'s spheroid of `state` (its
/// contour generator seen from there, `count` of them), for tests and
/// synthetic truth; `None` where the centre is inside the spheroid, or
/// where `state` is not of the model's lengths.
#[must_use]
pub fn tangent_rays(
    model: &BodyModel,
    state: &BodyState,
    joint: usize,
    centre: &Point3<f64>,
    count: usize,
) -> Option<Vec<SilhouetteRay>> {
    let kinematics = model.forward(&state.shape, &state.pose).ok()?;
    let j = model.joints.get(joint)?;
    let (half_length, half_width) = (0.5 * state.shape[j.length], state.shape[j.width]);
    let frame = &kinematics.world_from_joint[joint];
    let radii = Vector3::new(half_width, half_width, half_length);
    let offset = Vector3::new(0.0, 0.0, half_length);
    let o = (frame.inverse_transform_point(centre).coords - offset).component_div(&radii);
    let distance_squared = o.norm_squared();
    if distance_squared <= 1.0 {
        return None;
    }
    // On the unit sphere the contact points q satisfy q · o = 1: a circle
    // about o of radius √(1 − 1/|o|²) at o/|o|².
    let axis = o / distance_squared.sqrt();
    let e1 = axis
        .cross(&Vector3::x())
        .try_normalize(1e-6)
        .or_else(|| axis.cross(&Vector3::y()).try_normalize(1e-6))?;
    let e2 = axis.cross(&e1);
    let radius = (1.0 - 1.0 / distance_squared).sqrt();
    Some(
        (0..count)
            .filter_map(|k| {
                let phi = std::f64::consts::TAU * k as f64 / count as f64;
                let q = o / distance_squared + (e1 * phi.cos() + e2 * phi.sin()) * radius;
                let point = frame.transform_point(&Point3::from(q.component_mul(&radii) + offset));
                let direction = (point - centre).try_normalize(f64::MIN_POSITIVE)?;
                Some(SilhouetteRay {
                    origin: *centre,
                    direction,
                })
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::super::{FitConfig, fit};
    use super::*;

    fn posed(model: &BodyModel) -> BodyState {
        let mut state = BodyState::standard(model);
        for (k, value) in state.pose.iter_mut().enumerate() {
            *value = 0.15 * (k as f64 * 0.9).sin();
        }
        state
    }

    #[test]
    fn a_tangent_ray_has_no_residual_and_its_gradient_matches_central_differences() {
        let model = BodyModel::standard();
        let state = posed(&model);
        let forearm = model.joint_index("LeftForeArm").expect("forearm");
        let centre = Point3::new(0.8, -3.0, 0.4);
        let rays = tangent_rays(&model, &state, forearm, &centre, 8).expect("outside");
        let kinematics = model.forward(&state.shape, &state.pose).unwrap();
        let observations = SilhouetteObservations {
            rays: &rays,
            sigma_m: 0.002,
            cutoff_sigma: f64::INFINITY,
        };
        let mut out = Vec::new();
        let posed = Posed {
            model: &model,
            state: &state,
            kinematics: &kinematics,
        };
        observations.residuals(&posed, &mut out);
        assert_eq!(out.len(), 8);
        assert!(
            out.iter().all(|r| r.value.abs() < 1e-9),
            "{:?}",
            out.iter().map(|r| r.value).collect::<Vec<_>>()
        );
        // A ray moved off the limb: its residual's gradient by the state.
        let ray = [SilhouetteRay {
            origin: centre,
            direction: (rays[3].direction + Vector3::new(0.004, -0.003, 0.002))
                .try_normalize(1e-12)
                .expect("unit"),
        }];
        let observations = SilhouetteObservations {
            rays: &ray,
            ..observations
        };
        let mut moved = Vec::new();
        observations.residuals(&posed, &mut moved);
        assert!(moved[0].value.abs() > 0.1);
        super::super::assert_gradient_matches(&model, &state, &observations);
    }

    #[test]
    fn tangent_rays_from_three_cameras_recover_a_limb_width() {
        let model = BodyModel::standard();
        let truth = posed(&model);
        let forearm = model.joint_index("LeftForeArm").expect("forearm");
        let width = model.joints[forearm].width;
        let mut rays = Vec::new();
        for centre in [
            Point3::new(-1.3, -3.6, 1.4),
            Point3::new(1.3, -3.6, 1.4),
            Point3::new(0.0, -3.4, 0.25),
        ] {
            rays.extend(tangent_rays(&model, &truth, forearm, &centre, 24).expect("outside"));
        }
        let mut start = truth.clone();
        start.shape[width] *= 1.25;
        let observations = SilhouetteObservations {
            rays: &rays,
            sigma_m: 0.002,
            cutoff_sigma: 30.0,
        };
        let config = FitConfig::default();
        let solution = fit(&model, &start, &[&observations], &config).expect("fitted");
        let found = solution.state.shape[width];
        let error = (found - truth.shape[width]).abs() / truth.shape[width];
        assert!(error < 0.01, "width {found} against {}", truth.shape[width]);
    }
}
