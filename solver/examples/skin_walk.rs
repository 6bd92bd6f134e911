//! Evaluation of the complete animation model's skin on a CMU walk: the
//! body retargeted to the clip, its skin built and posed by every fourth
//! frame (30 Hz), and the figures of the acceptance printed — the skin's
//! size, closedness, distance to the implicit surface, and its
//! self-intersections at the joints (those at the knees and elbows counted
//! apart: the contact presses them; after the shoulders' and hips'
//! untangling) and between parts.
//!
//! ```sh
//! cargo run --release -p solver --example skin_walk [CLIP.bvh]
//! SKIN_BLEND_M=0.08 SKIN_DUMP=/tmp/worst.txt cargo run … # another blend; the worst frame
//! ```

#![allow(
    clippy::disallowed_methods,
    reason = "a native evaluation command: it reads a clip and times its steps"
)]

use std::fmt::Write as _;
use std::time::Instant;

use solver::body::BodyModel;
use solver::body::mesh::topology;
use solver::body::metaballs::MetaballBody;
use solver::body::skin::{SkinConfig, SkinMesh};
use solver::bvh::{CMU_METRES_PER_UNIT, Motion};
use solver::fit::retarget::{CMU_JOINTS, retarget};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args().nth(1).unwrap_or_else(|| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/cmu/131_01.bvh").to_owned()
    });
    let motion = Motion::parse(&std::fs::read_to_string(&path)?, CMU_METRES_PER_UNIT)?;
    let model = BodyModel::standard();
    let frames: Vec<usize> = (0..motion.frames.len()).step_by(4).collect();
    let walk = retarget(&model, &motion, CMU_JOINTS, &frames, 8)?;
    let body = MetaballBody::standard(&model, &walk.shape);
    let started = Instant::now();
    let mut config = SkinConfig {
        // `SKIN_REFINE_FACES=0`: the faces far from the implicit surface left
        // unsplit.
        refine_far_faces: !std::env::var("SKIN_REFINE_FACES").is_ok_and(|v| v == "0"),
        ..SkinConfig::default()
    };
    if let Some(blend_m) = std::env::var("SKIN_BLEND_M")
        .ok()
        .and_then(|p| p.parse().ok())
    {
        config.weight_blend_m = blend_m;
    }
    if let Some(blend_m) = std::env::var("SKIN_LIMB_BLEND_M")
        .ok()
        .and_then(|p| p.parse().ok())
    {
        config.limb_weight_blend_m = blend_m;
    }
    let skin = SkinMesh::build(&model, &walk.shape, &body, &config)?;
    let build_s = started.elapsed().as_secs_f64();
    let shape = topology(&skin.triangles);
    println!(
        "skin: {} vertices, {} triangles, closed genus-0 surface: {}, built in {build_s:.2} s",
        skin.positions_bind.len(),
        skin.triangles.len(),
        shape.is_closed_sphere()
    );
    let kinematics = model.forward(&walk.shape, &skin.bind_pose)?;
    let faces = solver::body::skin::face_deviation(
        &body,
        &kinematics,
        &skin.positions_bind,
        &skin.triangles,
    );
    println!(
        "B-spline surface from the implicit one: RMS {:.1} mm, max {:.1} mm; the skin's \
         vertices: RMS {:.2} mm, max {:.1} mm; its triangles' centres: RMS {:.2} mm, max {:.1} mm",
        1e3 * skin.spline_deviation.rms_m,
        1e3 * skin.spline_deviation.max_m,
        1e3 * skin.deviation.rms_m,
        1e3 * skin.deviation.max_m,
        1e3 * faces.rms_m,
        1e3 * faces.max_m
    );
    if let Ok(path) = std::env::var("SKIN_BIND_DUMP") {
        dump_bind(&path, &model, &walk.shape, &body, &skin)?;
    }
    let bind = skin.crossings(&model, &skin.positions_bind);
    println!(
        "bind pose: {} crossings at joints, {} contacts",
        bind.at_joints, bind.contacts
    );
    walk_report(&model, &walk.shape, &walk.poses, &skin)
}

/// Writes the posed skin as text for inspection (`v x y z flag` per vertex,
/// the flag 0.05 on triangles that cross another; `f a b c`, one-based).
fn dump(
    path: &str,
    skin: &SkinMesh,
    posed: &[nalgebra::Point3<f64>],
) -> Result<(), Box<dyn std::error::Error>> {
    let mut flag = vec![0.0; posed.len()];
    for (i, j) in solver::body::mesh::self_intersections(posed, &skin.triangles, 0.02) {
        for t in [i, j] {
            for &v in &skin.triangles[t] {
                flag[v as usize] = 0.05;
            }
        }
    }
    let mut out = String::new();
    for (x, f) in posed.iter().zip(&flag) {
        writeln!(out, "v {} {} {} {f}", x.x, x.y, x.z)?;
    }
    for t in &skin.triangles {
        writeln!(out, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
    }
    std::fs::write(path, out)?;
    Ok(())
}

/// Poses the skin by every frame of the walk and prints its crossings.
fn walk_report(
    model: &BodyModel,
    shape: &[f64],
    poses: &[Vec<f64>],
    skin: &SkinMesh,
) -> Result<(), Box<dyn std::error::Error>> {
    let (mut joint_frames, mut contact_frames, mut worst) = (0, 0, 0);
    // Frames crossing at a knee or an elbow: thigh and calf, upper arm and
    // forearm, or the calf or forearm with itself (which the contact
    // presses).
    let mut hinges = Vec::new();
    for side in ["Left", "Right"] {
        for (proximal, distal) in [("UpLeg", "Leg"), ("Arm", "ForeArm")] {
            if let (Some(p), Some(d)) = (
                model.joint_index(&format!("{side}{proximal}")),
                model.joint_index(&format!("{side}{distal}")),
            ) {
                hinges.extend([(p.min(d), p.max(d)), (d, d)]);
            }
        }
    }
    let mut hinge_frames = 0;
    let mut by_pair = std::collections::BTreeMap::<(usize, usize), usize>::new();
    let started = Instant::now();
    let (mut untangle_s, mut untangled_frames, mut most_rounds, mut pressed_pairs) = (0.0, 0, 0, 0);
    let mut most_moved_m = 0.0_f64;
    for pose in poses {
        let kinematics = model.forward(shape, pose)?;
        let mut posed = skin.pose_linear(&kinematics);
        skin.press(&kinematics.world_from_joint, &mut posed);
        pressed_pairs += skin.untangle.crossing_pairs(&posed).len();
        let pressed = posed.clone();
        let untangling = Instant::now();
        let report = skin.untangle(&mut posed);
        untangle_s += untangling.elapsed().as_secs_f64();
        for (a, b) in posed.iter().zip(&pressed) {
            most_moved_m = most_moved_m.max((a - b).norm());
        }
        untangled_frames += usize::from(report.rounds > 0);
        most_rounds = most_rounds.max(report.rounds);
        let crossings = skin.crossings(model, &posed);
        joint_frames += usize::from(crossings.at_joints > 0);
        let at_hinge = crossings
            .by_joints
            .iter()
            .any(|(pair, _)| hinges.contains(pair));
        hinge_frames += usize::from(at_hinge);
        if crossings.at_joints > 0 && std::env::var("SKIN_FRAMES").is_ok() {
            let angle = |name: &str| model.dof_index(name).map_or(0.0, |k| pose[k].to_degrees());
            let pairs: Vec<String> = crossings
                .by_joints
                .iter()
                .filter(|((a, b), _)| model.meet_at_a_joint(*a, *b))
                .map(|((a, b), n)| {
                    format!("{}–{} {n}", model.joints[*a].name, model.joints[*b].name)
                })
                .collect();
            println!(
                "  frame with {} crossings at joints ({}): knees {:.0}° {:.0}°, elbows {:.0}° \
                 {:.0}°, shoulders (flex) {:.0}° {:.0}°",
                crossings.at_joints,
                pairs.join(", "),
                angle("LeftLeg.flex"),
                angle("RightLeg.flex"),
                angle("LeftForeArm.flex"),
                angle("RightForeArm.flex"),
                angle("LeftArm.flex"),
                angle("RightArm.flex")
            );
        }
        contact_frames += usize::from(crossings.contacts > 0);
        if crossings.at_joints > worst {
            worst = crossings.at_joints;
            if let Ok(path) = std::env::var("SKIN_DUMP") {
                dump(&path, skin, &posed)?;
            }
        }
        for (pair, count) in crossings.by_joints {
            *by_pair.entry(pair).or_default() += count;
        }
    }
    let mut pairs: Vec<_> = by_pair.into_iter().collect();
    pairs.sort_by_key(|(_, count)| std::cmp::Reverse(*count));
    for (title, at_joint) in [("at a joint", true), ("between parts", false)] {
        println!("crossing triangle pairs over the walk {title}, by the joints carrying them:");
        for ((a, b), count) in pairs
            .iter()
            .filter(|((a, b), _)| model.meet_at_a_joint(*a, *b) == at_joint)
            .take(8)
        {
            let (a, b) = (&model.joints[*a].name, &model.joints[*b].name);
            println!("  {a} – {b}: {count}");
        }
    }
    println!(
        "untangling: {pressed_pairs} crossing pairs at the shoulders and hips after the contact, \
         in {untangled_frames} frames, taken apart in at most {most_rounds} rounds, no vertex \
         moved over {:.1} mm; {:.1} ms a frame (one search in a frame that crosses nowhere)",
        1e3 * most_moved_m,
        1e3 * untangle_s / poses.len().max(1) as f64
    );
    println!(
        "walk, {} frames: {joint_frames} with crossings at a joint (at most {worst} triangle \
         pairs; {hinge_frames} of them at a knee or an elbow), {contact_frames} with contacts \
         between parts; posing and checking {:.1} ms a frame",
        poses.len(),
        1e3 * started.elapsed().as_secs_f64() / poses.len().max(1) as f64
    );
    Ok(())
}

/// Writes the bind-pose skin with each vertex's distance from the implicit
/// surface (`v x y z distance`; `f a b c`, one-based).
fn dump_bind(
    path: &str,
    model: &BodyModel,
    shape: &[f64],
    body: &MetaballBody,
    skin: &SkinMesh,
) -> Result<(), Box<dyn std::error::Error>> {
    let kinematics = model.forward(shape, &skin.bind_pose)?;
    let mut out = String::new();
    for x in &skin.positions_bind {
        let d = body
            .distance_to_skin_m(&kinematics, x, 0.05)
            .unwrap_or(0.05);
        writeln!(out, "v {} {} {} {d}", x.x, x.y, x.z)?;
    }
    for t in &skin.triangles {
        writeln!(out, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
    }
    std::fs::write(path, out)?;
    Ok(())
}
