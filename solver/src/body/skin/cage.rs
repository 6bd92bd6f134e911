//! The control cage of the skin: cross-sections sampled by rays from the
//! bones to the metaball surface, and the trunk, legs and arms built from
//! them as quad patches joined at the hips and shoulders.

use nalgebra::{Point3, Vector3};

use super::config::{MAX_RAY_M, RAY_STEP_M, SkinError, Unit};
use crate::body::metaballs::{MetaballBody, THRESHOLD, bisect};
use crate::body::{BodyModel, Kinematics};

/// One sampling ray of the control net.
#[derive(Clone, Copy, Debug)]
pub(super) struct Ray {
    pub(super) origin: Point3<f64>,
    pub(super) direction: Vector3<f64>,
}

/// A cross-section: centre, the axis it is perpendicular to (its samples
/// run counter-clockwise about it) and the reference direction of its
/// first sample.
#[derive(Clone, Copy, Debug)]
pub(super) struct Section {
    pub(super) centre: Point3<f64>,
    pub(super) axis: Vector3<f64>,
    pub(super) reference: Vector3<f64>,
}

/// The control net under construction: samples and faces.
pub(super) struct Cage<'a> {
    pub(super) model: &'a BodyModel,
    pub(super) body: &'a MetaballBody,
    pub(super) kinematics: &'a Kinematics,
    pub(super) samples: Vec<Point3<f64>>,
    pub(super) faces: Vec<Vec<usize>>,
}

impl Cage<'_> {
    pub(super) fn joint(&self, name: &str) -> Result<usize, SkinError> {
        self.model
            .joint_index(name)
            .ok_or_else(|| SkinError::MissingJoint(name.to_owned()))
    }

    pub(super) fn origin_of(&self, joint: usize) -> Point3<f64> {
        Point3::from(self.kinematics.world_from_joint[joint].translation.vector)
    }

    /// The joint's bone direction and length in the bind pose.
    pub(super) fn bone(&self, joint: usize, shape: &[f64]) -> (Vector3<f64>, f64) {
        let frame = &self.kinematics.world_from_joint[joint];
        let length = shape
            .get(self.model.joints[joint].length)
            .copied()
            .unwrap_or(0.0);
        (frame.rotation * Vector3::z(), length)
    }

    /// Casts one ray to the skin: its first crossing of `F = T`.
    pub(super) fn cast(&self, ray: Ray, joint: usize) -> Result<Point3<f64>, SkinError> {
        let field = |t: f64| {
            self.body
                .field(self.kinematics, &(ray.origin + ray.direction * t))
        };
        let start = field(0.0);
        if start <= THRESHOLD {
            return Err(SkinError::OutsideSkin {
                joint: self.model.joints[joint].name.clone(),
                centre: [ray.origin.x, ray.origin.y, ray.origin.z],
                field: start,
            });
        }
        let mut inside = 0.0;
        let mut t = RAY_STEP_M;
        while t <= MAX_RAY_M {
            if field(t) <= THRESHOLD {
                let crossing = bisect(inside, t, 40, |mid| field(mid) > THRESHOLD);
                return Ok(ray.origin + ray.direction * crossing);
            }
            inside = t;
            t += RAY_STEP_M;
        }
        Err(SkinError::RayDoesNotExit {
            joint: self.model.joints[joint].name.clone(),
        })
    }

    pub(super) fn sample(&mut self, ray: Ray, joint: usize) -> Result<usize, SkinError> {
        let point = self.cast(ray, joint)?;
        self.samples.push(point);
        Ok(self.samples.len() - 1)
    }

    /// A ring of samples counter-clockwise about `section.axis`, at the
    /// given angles from the reference (radians), tilted towards `+axis` by
    /// `elevation` (0: in the section's plane).
    pub(super) fn ring(
        &mut self,
        section: &Section,
        angles: &[f64],
        elevation: f64,
        joint: usize,
    ) -> Result<Vec<usize>, SkinError> {
        self.ring_above(section, angles, elevation, joint, &[])
    }

    /// [`Self::ring`], each ray's tilt raised until its sample lies at
    /// least `floors_m[k]` along the axis from the centre, so that a dome
    /// of tilted rays (the crown) rises above the ring before it.
    pub(super) fn ring_above(
        &mut self,
        section: &Section,
        angles: &[f64],
        elevation: f64,
        joint: usize,
        floors_m: &[f64],
    ) -> Result<Vec<usize>, SkinError> {
        let axis = section.axis.unit();
        let e1 = (section.reference - axis * section.reference.dot(&axis)).unit();
        let e2 = axis.cross(&e1);
        let step = 2.0_f64.to_radians();
        let highest = 85.0_f64.to_radians();
        angles
            .iter()
            .enumerate()
            .map(|(k, &angle)| {
                let radial = e1 * angle.cos() + e2 * angle.sin();
                let cast = |tilt: f64| {
                    self.cast(
                        Ray {
                            origin: section.centre,
                            direction: (radial * tilt.cos() + axis * tilt.sin()).unit(),
                        },
                        joint,
                    )
                };
                let height = |point: &Point3<f64>| (point - section.centre).dot(&axis);
                let mut tilt = elevation;
                let mut point = cast(tilt)?;
                if let Some(&floor) = floors_m.get(k) {
                    while height(&point) < floor && tilt < highest {
                        tilt = (tilt + step).min(highest);
                        point = cast(tilt)?;
                    }
                }
                self.samples.push(point);
                Ok(self.samples.len() - 1)
            })
            .collect()
    }

    /// Quads between two rings of equal size, both counter-clockwise about
    /// the direction from `lower` to `upper`.
    pub(super) fn connect(&mut self, lower: &[usize], upper: &[usize]) {
        let n = lower.len();
        for a in 0..n {
            let b = (a + 1) % n;
            self.faces
                .push(vec![lower[a], lower[b], upper[b], upper[a]]);
        }
    }

    /// Closes a ring with triangles to an apex beyond it (away from the
    /// ring's chain).
    pub(super) fn close(&mut self, ring: &[usize], apex: usize) {
        let n = ring.len();
        for a in 0..n {
            self.faces.push(vec![ring[(a + 1) % n], ring[a], apex]);
        }
    }

    /// A loop's angles relative to its first vertex about its own normal
    /// (Newell's) through its centroid, unwrapped to increase; the loop
    /// first put in the order in which the faces already built run along it
    /// (so that the faces attached to it run the other way, as a closed
    /// surface needs). Returns the first vertex's direction from the
    /// centroid, the angles and the normal.
    pub(super) fn loop_angles(&self, ring: &mut [usize]) -> (Vector3<f64>, Vec<f64>, Vector3<f64>) {
        let runs_along = |a: usize, b: usize| {
            self.faces.iter().any(|face| {
                (0..face.len()).any(|k| face[k] == a && face[(k + 1) % face.len()] == b)
            })
        };
        if ring.len() > 1 && !runs_along(ring[0], ring[1]) {
            ring.reverse();
            ring.rotate_right(1);
        }
        let points: Vec<Point3<f64>> = ring.iter().map(|&v| self.samples[v]).collect();
        let centroid = Point3::from(
            points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len().max(1) as f64,
        );
        let normal = (0..points.len())
            .map(|k| {
                let (p, q) = (
                    points[k] - centroid,
                    points[(k + 1) % points.len()] - centroid,
                );
                p.cross(&q)
            })
            .sum::<Vector3<f64>>()
            .try_normalize(1e-30)
            .unwrap_or_else(Vector3::z);
        let flat = |p: &Point3<f64>| {
            let v = p - centroid;
            v - normal * v.dot(&normal)
        };
        let reference = points[0] - centroid;
        let e1 = flat(&points[0])
            .try_normalize(1e-30)
            .unwrap_or_else(Vector3::x);
        let e2 = normal.cross(&e1);
        let mut previous = 0.0;
        let angles = points
            .iter()
            .enumerate()
            .map(|(k, p)| {
                if k == 0 {
                    return 0.0;
                }
                let p = flat(p);
                let mut angle = p.dot(&e2).atan2(p.dot(&e1));
                while angle < previous {
                    angle += std::f64::consts::TAU;
                }
                previous = angle;
                angle
            })
            .collect();
        (reference, angles, normal)
    }
}

pub(super) fn uniform_angles(count: usize) -> Vec<f64> {
    (0..count)
        .map(|a| std::f64::consts::TAU * a as f64 / count as f64)
        .collect()
}

/// Angles part of the way from a loop's to uniform ones.
pub(super) fn blend_angles(from: &[f64], towards: f64) -> Vec<f64> {
    uniform_angles(from.len())
        .iter()
        .zip(from)
        .map(|(u, f)| f + (u - f) * towards)
        .collect()
}

/// How far a limb's first section lies beyond the loop it starts from,
/// along the limb, at least, metres.
pub(super) const LOOP_CLEARANCE_M: f64 = 0.025;

/// The trunk's ring at the arm holes' centres.
pub(super) const SHOULDER: usize = 7;

/// Samples per ring of the trunk, neck and head.
pub(super) const TRUNK_RING: usize = 16;
/// Trunk ring indices (of [`TRUNK_RING`]): left side, back, right, front.
pub(super) const LEFT: usize = 0;
pub(super) const BACK: usize = 4;
pub(super) const RIGHT: usize = 8;
pub(super) const FRONT: usize = 12;

/// A point along a polyline of joint positions at fraction `t` of segment
/// `segment`.
pub(super) fn along(points: &[Point3<f64>], segment: usize, t: f64) -> Point3<f64> {
    let a = points[segment];
    let b = points[(segment + 1).min(points.len() - 1)];
    a + (b - a) * t
}

/// Where the limbs leave the trunk: the loops they start from.
pub(super) struct Branches {
    pub(super) left_leg: Vec<usize>,
    pub(super) right_leg: Vec<usize>,
    pub(super) left_arm: Vec<usize>,
    pub(super) right_arm: Vec<usize>,
}

/// The trunk, neck and head: one vertical chain of sections from the
/// crotch to the crown. Returns the two leg loops and the two arm holes.
pub(super) fn trunk(cage: &mut Cage<'_>, shape: &[f64]) -> Result<Branches, SkinError> {
    let hips = cage.joint("Hips")?;
    let spine = cage.joint("Spine")?;
    let neck = cage.joint("Neck")?;
    let head = cage.joint("Head")?;
    let (head_axis, head_length) = cage.bone(head, shape);
    let chain = [
        cage.origin_of(hips),
        cage.origin_of(spine),
        cage.origin_of(neck),
        cage.origin_of(head),
        cage.origin_of(head) + head_axis * head_length,
    ];
    let (up, _) = cage.bone(spine, shape);
    let left = cage.kinematics.world_from_joint[hips].rotation * Vector3::x();
    let (_, pelvis_length) = cage.bone(hips, shape);
    // (segment of the chain, fraction, tilt up in degrees, joint): crotch
    // level, pelvis, trunk (the arm holes around index SHOULDER), neck,
    // head, the crown.
    let stations: [(usize, f64, f64, usize); 17] = [
        (0, -0.3, 0.0, hips),
        (0, 0.35, 0.0, hips),
        (1, 0.0, 0.0, spine),
        (1, 0.2, 0.0, spine),
        (1, 0.4, 0.0, spine),
        (1, 0.6, 0.0, spine),
        (1, 0.78, 0.0, spine),
        (1, 0.93, 0.0, spine),
        (1, 1.0, 0.0, spine),
        (2, 0.4, 0.0, neck),
        (2, 0.85, 0.0, neck),
        (3, 0.1, 0.0, head),
        (3, 0.25, 0.0, head),
        (3, 0.4, 0.0, head),
        (3, 0.55, 0.0, head),
        (3, 0.55, 35.0, head),
        (3, 0.55, 65.0, head),
    ];
    let mut rings: Vec<Vec<usize>> = Vec::with_capacity(stations.len());
    for &(segment, t, elevation, joint) in &stations {
        let centre = if t < 0.0 {
            chain[0] - up * (-t * pelvis_length)
        } else {
            along(&chain, segment, t)
        };
        let section = Section {
            centre,
            axis: up,
            reference: left,
        };
        // A tilted ring rises 5 mm above the ring before it, at least.
        let floors_m: Vec<f64> = match rings.last() {
            Some(previous) if elevation > 0.0 => previous
                .iter()
                .map(|&v| (cage.samples[v] - centre).dot(&up) + 0.005)
                .collect(),
            _ => Vec::new(),
        };
        rings.push(cage.ring_above(
            &section,
            &uniform_angles(TRUNK_RING),
            elevation.to_radians(),
            joint,
            &floors_m,
        )?);
    }
    // The crown's apex, straight up from the crown's rings' centre.
    let apex = cage.sample(
        Ray {
            origin: along(&chain, 3, 0.55),
            direction: up,
        },
        head,
    )?;
    trunk_faces(cage, &rings, apex);
    let bottom = chain[0] - up * (0.3 * pelvis_length);
    branches(cage, &rings, bottom, up, hips)
}

/// The trunk's faces between consecutive rings, but for the arm holes (the
/// 2 × 2 faces about the shoulder's left and right samples), and the
/// crown's fan.
pub(super) fn trunk_faces(cage: &mut Cage<'_>, rings: &[Vec<usize>], apex: usize) {
    let hole = |k: usize, a: usize| -> bool {
        (k == SHOULDER - 1 || k == SHOULDER)
            && [LEFT, RIGHT]
                .iter()
                .any(|&side| a == side || a == (side + TRUNK_RING - 1) % TRUNK_RING)
    };
    for k in 0..rings.len() - 1 {
        for a in 0..TRUNK_RING {
            if hole(k, a) {
                continue;
            }
            let b = (a + 1) % TRUNK_RING;
            let (lower, upper) = (&rings[k], &rings[k + 1]);
            cage.faces
                .push(vec![lower[a], lower[b], upper[b], upper[a]]);
        }
    }
    if let Some(last) = rings.last() {
        let n = last.len();
        for a in 0..n {
            cage.faces.push(vec![last[a], last[(a + 1) % n], apex]);
        }
    }
}

/// The crotch (the lowest ring split into two leg loops through one sample
/// straight down from `bottom`) and the arm holes.
pub(super) fn branches(
    cage: &mut Cage<'_>,
    rings: &[Vec<usize>],
    bottom: Point3<f64>,
    up: Vector3<f64>,
    hips: usize,
) -> Result<Branches, SkinError> {
    let crotch = cage.sample(
        Ray {
            origin: bottom,
            direction: -up,
        },
        hips,
    )?;
    let lowest = &rings[0];
    let mut left_leg: Vec<usize> = (FRONT..TRUNK_RING)
        .chain(0..=BACK)
        .map(|a| lowest[a])
        .collect();
    left_leg.push(crotch);
    let mut right_leg: Vec<usize> = (BACK..=FRONT).map(|a| lowest[a]).collect();
    right_leg.push(crotch);
    let hole_loop = |side: usize| -> Vec<usize> {
        let before = (side + TRUNK_RING - 1) % TRUNK_RING;
        let after = (side + 1) % TRUNK_RING;
        let (below, at, above) = (&rings[SHOULDER - 1], &rings[SHOULDER], &rings[SHOULDER + 1]);
        vec![
            below[before],
            below[side],
            below[after],
            at[after],
            above[after],
            above[side],
            above[before],
            at[before],
        ]
    };
    let (left_hole, right_hole) = (hole_loop(LEFT), hole_loop(RIGHT));
    for (name, hole) in [("LeftArm", &left_hole), ("RightArm", &right_hole)] {
        aim_hole(cage, cage.joint(name)?, up, hole)?;
    }
    Ok(Branches {
        left_leg,
        right_leg,
        left_arm: left_hole,
        right_arm: right_hole,
    })
}

/// Re-samples an arm hole's loop as the arm's root section: rays from the
/// shoulder joint across the arm, tilted 45° towards the hand, so that the
/// loop surrounds the arm wherever the trunk's rings would have met it (a
/// short upper arm, a narrow chest). The loop's order is [`trunk`]'s: below (front, side,
/// back), at, above (back, side, front), at.
pub(super) fn aim_hole(
    cage: &mut Cage<'_>,
    arm: usize,
    up: Vector3<f64>,
    hole: &[usize],
) -> Result<(), SkinError> {
    let shoulder = cage.origin_of(arm);
    let along = cage.kinematics.world_from_joint[arm].rotation * Vector3::z();
    let vertical = (up - along * up.dot(&along)).unit();
    // Towards trunk index side + 1 (counter-clockwise about up).
    let outward = {
        let v = shoulder.coords - up * shoulder.coords.dot(&up);
        v.try_normalize(1e-12).unwrap_or_else(Vector3::x)
    };
    let tangent = {
        let t = up.cross(&outward);
        (t - along * t.dot(&along)).unit()
    };
    // (vertical, along the tangent) per loop vertex, on a unit circle.
    let diagonal = std::f64::consts::FRAC_1_SQRT_2;
    let offsets = [
        (-diagonal, -diagonal),
        (-1.0, 0.0),
        (-diagonal, diagonal),
        (0.0, 1.0),
        (diagonal, diagonal),
        (1.0, 0.0),
        (diagonal, -diagonal),
        (0.0, -1.0),
    ];
    for (&v, &(up_part, across)) in hole.iter().zip(&offsets) {
        let ray = Ray {
            origin: shoulder,
            // Tilted towards the hand, so that the rays across the arm's
            // root leave through the deltoid and the armpit, not the chest.
            direction: ((vertical * up_part + tangent * across).unit() + along).unit(),
        };
        cage.samples[v] = cage.cast(ray, arm)?;
    }
    Ok(())
}

/// A limb: a chain of sections from the loop where it leaves the trunk,
/// along `stations` (points on the limb's axis with their joints), closed
/// by a cap of tilted rings and an apex along the last direction.
pub(super) fn limb(
    cage: &mut Cage<'_>,
    mut first: Vec<usize>,
    stations: &[(Point3<f64>, Vector3<f64>, usize)],
    cap: &[f64],
) -> Result<(), SkinError> {
    // The loop's angles about its normal, blended to uniform ones over the
    // first sections.
    let (reference, loop_angles, _) = cage.loop_angles(&mut first);
    // Sections must lie beyond the loop along the limb, or the first
    // faces fold back: drop those too near (a short upper arm, a deep
    // crotch), keeping at least the limb's last ones.
    let Some(&(root, root_direction, _)) = stations.first() else {
        return Ok(());
    };
    let reach = first
        .iter()
        .map(|&v| (cage.samples[v] - root).dot(&root_direction))
        .fold(f64::NEG_INFINITY, f64::max);
    let keep_from = stations
        .iter()
        .position(|(centre, _, _)| (centre - root).dot(&root_direction) > reach + LOOP_CLEARANCE_M)
        .unwrap_or(0)
        .min(stations.len().saturating_sub(3));
    let stations = &stations[keep_from..];
    let mut previous = first;
    let mut reference = reference;
    for (k, &(centre, direction, joint)) in stations.iter().enumerate() {
        let blend = match k {
            0 => 0.35,
            1 => 0.75,
            _ => 1.0,
        };
        // Carry the reference direction along the (bending) axis.
        reference -= direction * reference.dot(&direction);
        let section = Section {
            centre,
            axis: -direction,
            reference,
        };
        let ring = cage.ring(&section, &blend_angles(&loop_angles, blend), 0.0, joint)?;
        cage.connect(&ring, &previous);
        previous = ring;
    }
    let Some(&(centre, direction, joint)) = stations.last() else {
        return Ok(());
    };
    let section = Section {
        centre,
        axis: -direction,
        reference,
    };
    for &elevation in cap {
        let ring = cage.ring(
            &section,
            &uniform_angles(previous.len()),
            // Towards the limb's end, −axis.
            (-elevation).to_radians(),
            joint,
        )?;
        cage.connect(&ring, &previous);
        previous = ring;
    }
    let apex = cage.sample(
        Ray {
            origin: centre,
            direction,
        },
        joint,
    )?;
    cage.close(&previous, apex);
    Ok(())
}

/// Stations along a straight bone: fractions of its length.
pub(super) fn bone_stations(
    cage: &Cage<'_>,
    shape: &[f64],
    joint: usize,
    fractions: &[f64],
    out: &mut Vec<(Point3<f64>, Vector3<f64>, usize)>,
) {
    let (direction, length) = cage.bone(joint, shape);
    let origin = cage.origin_of(joint);
    for &t in fractions {
        out.push((origin + direction * (t * length), direction, joint));
    }
}

pub(super) fn leg(
    cage: &mut Cage<'_>,
    shape: &[f64],
    side: &str,
    leg_loop: Vec<usize>,
) -> Result<(), SkinError> {
    let thigh = cage.joint(&format!("{side}UpLeg"))?;
    let shank = cage.joint(&format!("{side}Leg"))?;
    let foot = cage.joint(&format!("{side}Foot"))?;
    let mut stations = Vec::new();
    bone_stations(
        cage,
        shape,
        thigh,
        &[0.2, 0.35, 0.55, 0.75, 0.9],
        &mut stations,
    );
    bone_stations(
        cage,
        shape,
        shank,
        &[0.1, 0.22, 0.35, 0.5, 0.72],
        &mut stations,
    );
    // The ankle: sections swept along a quadratic Bézier from the shank's
    // axis above the ankle, about the ankle, into the foot's axis.
    let (down, _) = cage.bone(shank, shape);
    let (forward, foot_length) = cage.bone(foot, shape);
    let ankle = cage.origin_of(foot);
    let reach = 0.45 * foot_length;
    let (p0, p1, p2) = (ankle - down * reach, ankle, ankle + forward * reach);
    for t in [0.0, 0.3, 0.55, 0.8, 1.0] {
        let point = p0 + (p1 - p0) * (2.0 * t * (1.0 - t)) + (p2 - p0) * (t * t);
        let tangent = ((p1 - p0) * (2.0 * (1.0 - t)) + (p2 - p1) * (2.0 * t)).unit();
        stations.push((point, tangent, if t < 0.5 { shank } else { foot }));
    }
    bone_stations(cage, shape, foot, &[0.6, 0.8], &mut stations);
    limb(cage, leg_loop, &stations, &[40.0, 70.0])
}

pub(super) fn arm(
    cage: &mut Cage<'_>,
    shape: &[f64],
    side: &str,
    arm_loop: Vec<usize>,
) -> Result<(), SkinError> {
    let upper = cage.joint(&format!("{side}Arm"))?;
    let lower = cage.joint(&format!("{side}ForeArm"))?;
    let hand = cage.joint(&format!("{side}Hand"))?;
    let mut stations = Vec::new();
    bone_stations(
        cage,
        shape,
        upper,
        &[0.2, 0.35, 0.5, 0.7, 0.88],
        &mut stations,
    );
    bone_stations(
        cage,
        shape,
        lower,
        &[0.05, 0.25, 0.5, 0.75, 0.92],
        &mut stations,
    );
    bone_stations(cage, shape, hand, &[0.15, 0.45, 0.72], &mut stations);
    limb(cage, arm_loop, &stations, &[40.0, 70.0])
}
