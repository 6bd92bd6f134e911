//! The settings of the skin's construction, its limits and its errors.

use nalgebra::Vector3;
use thiserror::Error;

/// What can go wrong building the skin.
#[derive(Debug, Error, PartialEq)]
pub enum SkinError {
    /// A shape of another length than the model's.
    #[error(transparent)]
    Lengths(#[from] crate::body::PoseLengthError),
    /// A joint the construction needs is missing from the model.
    #[error("the body model has no joint named {0}")]
    MissingJoint(String),
    /// A cross-section's centre lies outside the skin (a bone too thin for
    /// its metaballs, or a shape far from human).
    #[error("the cross-section of {joint} at {centre:?} starts outside the skin (F = {field:.3})")]
    OutsideSkin {
        /// The joint of the part.
        joint: String,
        /// The centre, world metres (bind pose).
        centre: [f64; 3],
        /// The field there.
        field: f64,
    },
    /// A ray never left the skin.
    #[error("a ray of {joint} does not leave the skin within {0} m", MAX_RAY_M)]
    RayDoesNotExit {
        /// The joint of the part.
        joint: String,
    },
}

/// Unit vectors without NaN: a zero vector (which the construction never
/// makes) becomes `z`.
pub(super) trait Unit {
    fn unit(self) -> Vector3<f64>;
}

impl Unit for Vector3<f64> {
    fn unit(self) -> Vector3<f64> {
        self.try_normalize(1e-12).unwrap_or_else(Vector3::z)
    }
}

/// Farthest a sample may lie from its cross-section's centre, metres.
pub(super) const MAX_RAY_M: f64 = 0.6;

/// Ray marching step before bisection, metres.
pub(super) const RAY_STEP_M: f64 = 0.002;

/// How finely the skin is built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SkinConfig {
    /// Catmull–Clark levels: 2 gives about 28 000 triangles, 1 about 7 000.
    pub subdivision_levels: usize,
    /// Iterations of the interpolation of the samples.
    pub interpolation_iterations: usize,
    /// How far the skin weights are blended across the mesh, metres: the
    /// joints' densities are smoothed by Laplacian passes, as many as make a
    /// diffusion this wide on the mesh's edges (`(d / ℓ)²` passes for mean
    /// edge `ℓ`), so that the blend is the same at every subdivision level.
    /// Wider blends bend joints more softly (the knee's and the shoulder's
    /// skin then cross itself less when they bend far) at the price of
    /// volume.
    pub weight_blend_m: f64,
    /// The blend on the limbs (the skin that moves mostly with the thighs,
    /// shanks, feet, upper arms, forearms and hands), metres: the knee and
    /// the elbow bend far over a thin limb and want a wider blend than the
    /// trunk, whose wide blends pull the belly and the back through each
    /// other. Vertices between trunk and limb mix the two blends in the
    /// share of their limb weight.
    pub limb_weight_blend_m: f64,
    /// Whether the tessellated vertices are finally brought within
    /// [`SNAP_TOLERANCE_M`] of the implicit surface along the field's
    /// gradient: the B-spline surface interpolates the samples but strays up
    /// to centimetres between sparse rings (the shoulders). Where moving
    /// would make the skin cross itself (gradient lines converge in concave
    /// corners, the front of the neck), the vertices move less, or stay on
    /// the B-spline surface.
    pub snap_to_skin: bool,
    /// Whether, after the snap, the faces whose centres still lie farther
    /// than [`FACE_TOLERANCE_M`] from the implicit surface have their long
    /// edges split and the new vertices snapped, up to four rounds. Such
    /// faces are slivers over the shoulders' curve, from the neck to the
    /// arm, and faces bridging the armpits' creases, between vertices on
    /// the skin: on the CMU walk's body 0.3 % of the faces, up to 24 mm
    /// off, all within 8.3 mm after three rounds, for 1.5 % more triangles
    /// and about half as much build time again. The armpits' new vertices
    /// sit in the creases, which linear blend skinning folds when the arms
    /// come down: the untangling ([`super::untangle`]) takes those apart.
    /// Edges under 1 cm are not split, and a body with far faces everywhere
    /// (over 1 %: lumpy metaballs) is not refined.
    pub refine_far_faces: bool,
}

impl Default for SkinConfig {
    fn default() -> Self {
        Self {
            subdivision_levels: 2,
            interpolation_iterations: 3,
            weight_blend_m: 0.12,
            limb_weight_blend_m: 0.16,
            snap_to_skin: true,
            refine_far_faces: true,
        }
    }
}

/// Grid cell of the self-intersection search, metres.
pub(super) const CELL_M: f64 = 0.02;
