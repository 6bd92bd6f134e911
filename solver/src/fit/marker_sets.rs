//! Marker sets shipped by name, each a [`MarkerSet`] file compiled in: the
//! markers' bones and offsets on the standard body, the starting point that
//! a static trial then places on the subject
//! ([`super::static_trial`]).
//!
//! | name | markers | source of the offsets |
//! |---|---|---|
//! | `opensim-gait` | OpenSim's full-body gait set (`R.ASIS`, `V.Sacral`, thigh and shank clusters, knee and ankle epicondyles and malleoli, heel, midfoot, toes, `Sternum`, acromia, elbows, wrists …) | the generic model of Hamner et al. 2010 (opensim-org/opensim-models, Apache 2.0), turned into this crate's bone frames by `marker_sets/opensim_gait_from_osim.py` |
//! | `plug-in-gait-lower` | Vicon Plug-in Gait lower body, 21: `LASI` `RASI`, `LPSI` `RPSI` or `SACR`, `LTHI` `LKNE` `LTIB` `LANK` `LHEE` `LTOE` and the right's, with the medial variant's `LKNM` (knee) and `LMMA` (malleolus, alias `LMED`); `THI` and `TIB` technical; aliases `L.ASIS`, `LASIS`, `L_ASIS`, `L.Knee.Lat` … | the placements of Vicon's Plug-in Gait guide on the standard body's anatomy (`marker_sets/sets_from_anatomy.py`): the ASIS and PSIS where Harrington 2007 puts the hip centres at ±0.09 m (pelvis width 0.251 m, depth 0.16 m), each epicondyle or malleolus pair across its joint centre (knee width 0.10 m, ankle 0.076 m), heel and toe 0.035 m below the ankle |
//! | `plug-in-gait-full` | the lower body's 21 and 25 more: `C7` `T10` `CLAV` `STRN` `RBAK` (technical), `LSHO` `LUPA` `LELB` `LFRM` `LWRA` `LWRB` `LFIN` and the right's (`UPA` and `FRM` technical; `WRA`/`WRB` the radial and ulnar wrist landmarks; an optional medial epicondyle `LMEL`), `LFHD` `RFHD` `LBHD` `RBHD` | as the lower body; the trunk's spinous processes and sternum, the acromia, epicondyles (elbow width 0.074 m) and the wrist bar (0.06 m) on the standard trunk and arms, palms forward |
//! | `isb-anatomical` | the ISB landmarks in the Qualisys/IOR-CAST spelling, 45: `L_IAS` `L_IPS` `L_FTC` `L_FLE` `L_FME` `L_FAX` `L_TTC` `L_FAL` `L_TAM` `L_FCC` `L_FM1` `L_FM2` `L_FM5` `L_SAE` `L_HLE` `L_HME` `L_RSP` `L_USP` (alias `L_UHE`) `L_HM2` `L_HM5` and the right's, `CV7` `TV10` `SJN` `SXS` `SGL`; every pair a landmark; aliases without the underscore (`LFLE`) and in Plug-in Gait's names where the point is one (`LKNE`, `LANK`) | the landmarks of Wu et al. 2002 and 2005 on the standard body, with the same pelvis, pair widths and trunk as `plug-in-gait-*` (`sets_from_anatomy.py`) |
//! | `cluster` | CAST-style clusters, 38: four markers on a rigid shell on the sacrum (`PELVIS_1`…`4`), each lateral thigh (`L_THIGH_1`…`4`, alias `L_TH1`…) and shank (`L_SHANK_1`…`4`, alias `L_SK1`…), all technical; on the feet `L_FCC` `L_FM1` `L_FM5`; and CAST's static-trial calibration landmarks (`L_IAS` `L_IPS` `L_FLE` `L_FME` `L_FAL` `L_TAM`), taken off for the motion trials | shells 0.07 × 0.10 m (thigh) and 0.06 × 0.09 m (shank) on the middle of each segment's lateral side, one diagonal standing 0.01 m out so the four are not coplanar; the landmarks and feet as `isb-anatomical` |
//!
//! Every set's offsets are for the standard body (an adult of about 1.75 m, the
//! arms hanging, palms forward); a static trial scales and places them on the
//! subject. The shells' and wands' (technical) offsets are rough by nature.

use super::markers::{MarkerSet, MarkerSetError};
use crate::body::BodyModel;

/// A set shipped with the program.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NamedSet {
    /// Its name, as `--markers` takes it.
    pub name: &'static str,
    /// One line on what it is.
    pub description: &'static str,
    /// Its bodycap-markerset JSON.
    pub json: &'static str,
}

/// The sets shipped, `name: description`, each read from
/// `marker_sets/<name>.json`.
macro_rules! shipped {
    ($($name:literal: $description:literal,)*) => {
        &[$(NamedSet {
            name: $name,
            description: $description,
            json: include_str!(concat!("marker_sets/", $name, ".json")),
        },)*]
    };
}

/// Every set shipped.
pub const NAMED_SETS: &[NamedSet] = shipped! {
    "opensim-gait": "OpenSim's full-body gait markers (Hamner 2010 / gait2392 names: R.ASIS, V.Sacral, R.Knee.Lat …)",
    "plug-in-gait-lower": "Vicon Plug-in Gait lower body (LASI, LPSI or SACR, LTHI, LKNE, LTIB, LANK, LHEE, LTOE …; medial LKNM, LMMA optional)",
    "plug-in-gait-full": "Vicon Plug-in Gait full body (the lower body plus C7, T10, CLAV, STRN, RBAK, LSHO, LELB, LWRA, LWRB, LFIN, LFHD …)",
    "isb-anatomical": "ISB bony landmarks in Qualisys/CAST names (L_IAS, L_IPS, L_FLE, L_FME, L_FAL, L_TAM, L_FCC, L_FM1, L_SAE, L_HLE, L_RSP …)",
    "cluster": "CAST-style rigid clusters of four on the pelvis, thighs and shanks (L_THIGH_1…4), feet markers, static-trial landmarks",
};

/// The set shipped as `name`, or `None`.
///
/// # Errors
/// Never for the sets shipped (their files are tested); the error of
/// [`MarkerSet::from_json`] otherwise.
#[must_use]
pub fn named(name: &str, model: &BodyModel) -> Option<Result<MarkerSet, MarkerSetError>> {
    NAMED_SETS
        .iter()
        .find(|set| set.name.eq_ignore_ascii_case(name))
        .map(|set| MarkerSet::from_json(set.json, model))
}

/// The names of the sets shipped, for messages.
#[must_use]
pub fn names() -> Vec<&'static str> {
    NAMED_SETS.iter().map(|s| s.name).collect()
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Vector3};

    use super::*;
    use crate::fit::markers::Landmark as L;
    use crate::fit::static_trial::{StaticTrialConfig, calibrate};
    use crate::fit::{BodyState, FitConfig};

    /// The sets written by `marker_sets/sets_from_anatomy.py`.
    const ANATOMICAL: [&str; 4] = [
        "plug-in-gait-lower",
        "plug-in-gait-full",
        "isb-anatomical",
        "cluster",
    ];

    fn read(name: &str, model: &BodyModel) -> MarkerSet {
        named(name, model)
            .unwrap_or_else(|| panic!("{name} not found by name"))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    /// Per marker name, its world position on the standard body at rest.
    fn at_rest<'a>(model: &'a BodyModel, set: &'a MarkerSet) -> impl Fn(&str) -> Point3<f64> + 'a {
        let posed = model
            .forward(&model.standard_shape, &model.rest_pose())
            .unwrap();
        move |name: &str| {
            let marker = set
                .markers
                .iter()
                .find(|m| m.answers_to(name))
                .unwrap_or_else(|| panic!("no {name}"));
            posed.world_from_joint[marker.joint] * marker.local_m
        }
    }

    /// The side a marker's name gives: `L_…`/`R_…` (Qualisys), or four
    /// capitals starting with `L`/`R` (Plug-in Gait); `None` on the midline.
    fn side_of(name: &str) -> Option<f64> {
        let pig = name.len() == 4 && name.chars().all(|c| c.is_ascii_uppercase());
        match name.as_bytes() {
            [b'L', b'_', ..] => Some(1.0),
            [b'R', b'_', ..] => Some(-1.0),
            [b'L', ..] if pig => Some(1.0),
            [b'R', ..] if pig => Some(-1.0),
            _ => None,
        }
    }

    #[test]
    fn every_shipped_set_reads_on_the_standard_body() {
        let model = BodyModel::standard();
        for set in NAMED_SETS {
            let read = read(set.name, &model);
            assert!(read.markers.len() >= 10, "{}", set.name);
            assert!(!set.description.is_empty() && !set.description.contains('\n'));
        }
        assert!(named("no-such-set", &model).is_none());
        assert!(named("Plug-In-Gait-Lower", &model).is_some());
        assert_eq!(names().len(), NAMED_SETS.len());
    }

    #[test]
    fn the_opensim_set_puts_its_markers_where_the_body_has_them() {
        let model = BodyModel::standard();
        let set = read("opensim-gait", &model);
        let at = at_rest(&model, &set);
        // The standard body faces −y, its left is +x, z is up.
        let (r_asis, l_asis, sacral) = (at("R.ASIS"), at("L.ASIS"), at("V.Sacral"));
        assert!(r_asis.x < -0.1 && l_asis.x > 0.1);
        assert!(
            r_asis.y < sacral.y - 0.15,
            "the ASIS lie in front of the sacrum"
        );
        let (knee, heel, toe) = (at("R.Knee.Lat"), at("R.Heel"), at("R.Toe.Tip"));
        assert!(knee.z < r_asis.z - 0.4 && heel.z < knee.z - 0.3);
        assert!(toe.y < heel.y - 0.15, "the toes point forward");
        assert!(at("Sternum").z > r_asis.z + 0.2 && at("Sternum").y < sacral.y);
    }

    #[test]
    fn the_anatomical_sets_put_left_markers_left_and_pairs_across_their_joints() {
        let model = BodyModel::standard();
        let posed = model
            .forward(&model.standard_shape, &model.rest_pose())
            .unwrap();
        let origin = |joint: &str| {
            let j = model
                .joint_index(joint)
                .unwrap_or_else(|| panic!("no {joint}"));
            posed.world_from_joint[j].translation.vector
        };
        let pairs = [
            (L::KneeLateralL, L::KneeMedialL, "LeftLeg", 0.05),
            (L::KneeLateralR, L::KneeMedialR, "RightLeg", 0.05),
            (L::AnkleLateralL, L::AnkleMedialL, "LeftFoot", 0.03),
            (L::AnkleLateralR, L::AnkleMedialR, "RightFoot", 0.03),
            (L::ElbowLateralL, L::ElbowMedialL, "LeftForeArm", 0.03),
            (L::ElbowLateralR, L::ElbowMedialR, "RightForeArm", 0.03),
            (L::WristRadialL, L::WristUlnarL, "LeftHand", 0.025),
            (L::WristRadialR, L::WristUlnarR, "RightHand", 0.025),
        ];
        for name in ANATOMICAL {
            let set = read(name, &model);
            let world: Vec<Point3<f64>> =
                set.positions(&model, &BodyState::standard(&model)).unwrap();
            for (marker, x) in set.markers.iter().zip(&world) {
                match side_of(&marker.name) {
                    Some(side) => assert!(x.x * side > 0.02, "{name}: {} at {x}", marker.name),
                    // Unsided names on the midline, but for a shell's
                    // corners (the sacral cluster's).
                    None => assert!(
                        marker.technical || x.x.abs() < 1e-9,
                        "{name}: {} off the midline",
                        marker.name
                    ),
                }
                // Every marker sits on the skin or a shell, not inside its
                // bone: 15 mm or more from the bone's axis (the foot's
                // origin, the ankle, for the foot), and within 20 cm of it
                // (the acromia, 17 cm out from the spine, the farthest).
                let local = marker.local_m;
                let from_axis = if model.joints[marker.joint].name.ends_with("Foot") {
                    local.coords.norm()
                } else {
                    local.x.hypot(local.y)
                };
                assert!(
                    from_axis > 0.015 && from_axis < 0.2,
                    "{name}: {} is {from_axis} m from its bone's axis",
                    marker.name
                );
            }
            let landmark = |l: L| {
                set.markers
                    .iter()
                    .zip(&world)
                    .find(|(m, _)| m.landmark == Some(l))
                    .map(|(_, x)| *x)
            };
            for (lateral, medial, joint, half_width_m) in pairs {
                let (Some(a), Some(b)) = (landmark(lateral), landmark(medial)) else {
                    continue;
                };
                let centre = origin(joint);
                assert!(
                    (nalgebra::center(&a, &b).coords - centre).norm() < 1e-3,
                    "{name}: {lateral:?} and {medial:?} straddle {joint}"
                );
                // The lateral (radial) one away from the midline.
                assert!(
                    a.x.abs() > b.x.abs() && (a.x - b.x).abs() > 1.5 * half_width_m,
                    "{name}: {lateral:?} at {a}, {medial:?} at {b}"
                );
            }
        }
    }

    #[test]
    fn plug_in_gait_markers_sit_where_the_guide_puts_them() {
        let model = BodyModel::standard();
        let set = read("plug-in-gait-full", &model);
        let at = at_rest(&model, &set);
        let knee_z = at("LKNE").z;
        // ASIS in front of the PSIS and level with them, the sacrum between.
        assert!(at("LASI").y < at("LPSI").y - 0.12 && at("RASI").y < at("RPSI").y - 0.12);
        assert!((at("LASI").z - at("LPSI").z).abs() < 1e-9);
        assert!((at("SACR") - nalgebra::center(&at("LPSI"), &at("RPSI"))).norm() < 1e-9);
        // The knee markers at the knee, 0.45 m below the hips; the tibia
        // and thigh markers between; ankle, heel and toe below.
        assert!((knee_z - (at("LASI").z - 0.45 - 0.086)).abs() < 0.01);
        assert!(at("LTHI").z > knee_z && at("LTHI").z < at("LASI").z);
        assert!(at("LTIB").z < knee_z && at("LTIB").z > at("LANK").z);
        assert!(at("LHEE").z < at("LANK").z && at("LTOE").z < at("LANK").z);
        assert!(at("LHEE").y > at("LANK").y && at("LTOE").y < at("LHEE").y - 0.15);
        // The thigh and tibia markers at different heights left and right
        // (a labeller tells the sides apart).
        assert!((at("LTHI").z - at("RTHI").z).abs() > 0.05);
        // Head above the shoulders, its front markers in front; C7 behind
        // the clavicle marker, the sternum below it.
        assert!(at("LFHD").z > at("LSHO").z + 0.1 && at("RBHD").z > at("RSHO").z + 0.1);
        assert!(at("LFHD").y < at("LBHD").y - 0.1);
        assert!(at("C7").y > at("CLAV").y + 0.1 && at("STRN").z < at("CLAV").z - 0.1);
        assert!(at("T10").y > at("STRN").y + 0.15);
        // Elbow at the elbow, the wrist bar below, the finger below that.
        assert!(at("LELB").z < at("LSHO").z - 0.3 && at("LWRA").z < at("LELB").z - 0.25);
        assert!(at("LFIN").z < at("LWRA").z - 0.05);
        // Aliases answer.
        for alias in ["L.ASIS", "LASIS", "LMED", "R.Knee.Lat", "V.Sacral"] {
            assert!(set.markers.iter().any(|m| m.answers_to(alias)), "{alias}");
        }
        let lower = read("plug-in-gait-lower", &model);
        assert_eq!(lower.markers.len(), 21);
        assert!(lower.markers.iter().all(|m| set.markers.contains(m)));
    }

    #[test]
    fn isb_and_cluster_markers_sit_on_their_landmarks() {
        let model = BodyModel::standard();
        let set = read("isb-anatomical", &model);
        let at = at_rest(&model, &set);
        assert!(at("L_IAS").y < at("L_IPS").y - 0.12);
        assert!(at("R_FTC").z < at("R_IAS").z && at("R_FTC").x < at("R_IAS").x);
        assert!(at("R_TTC").y < at("R_FLE").y && at("R_TTC").z < at("R_FLE").z);
        assert!(at("R_FCC").y > at("R_FM1").y + 0.15 && at("R_FCC").y > at("R_FM5").y + 0.15);
        assert!(
            at("R_FM5").x < at("R_FM1").x,
            "the fifth metatarsal lateral"
        );
        assert!(at("CV7").z > at("SXS").z + 0.15 && at("SGL").z > at("R_SAE").z + 0.1);
        assert!(at("R_HM2").z < at("R_RSP").z - 0.05);
        assert!(set.markers.iter().all(|m| !m.technical));
        for alias in ["LFLE", "R_UHE", "C7", "LKNE"] {
            assert!(set.markers.iter().any(|m| m.answers_to(alias)), "{alias}");
        }
        let clusters = read("cluster", &model);
        let at = at_rest(&model, &clusters);
        for k in 1..=4 {
            let (thigh, shank, pelvis) = (
                at(&format!("L_THIGH_{k}")),
                at(&format!("L_SHANK_{k}")),
                at(&format!("PELVIS_{k}")),
            );
            assert!(thigh.z < at("L_IAS").z - 0.2 && thigh.z > at("L_FLE").z + 0.1);
            assert!(shank.z < at("L_FLE").z - 0.1 && shank.z > at("L_FAL").z + 0.1);
            assert!(thigh.x > at("L_FLE").x && shank.x > at("L_FAL").x);
            assert!(pelvis.y > at("L_IPS").y);
            assert!(at(&format!("L_TH{k}")) == thigh && at(&format!("R_SK{k}")).x < 0.0);
        }
        let technical = clusters.markers.iter().filter(|m| m.technical).count();
        assert_eq!(technical, 20, "the 4 × 5 shell markers");
    }

    /// `calibrate` on a synthetic static trial of every anatomical set: the
    /// standard body standing with the arms abducted 40° and the knees bent
    /// 5°, turned and moved, its markers where the set puts them plus 3 mm
    /// of deterministic noise. The joint centres of the set's landmarks are
    /// found, and so are the legs' angles.
    #[test]
    fn a_static_trial_of_each_set_finds_its_centres_and_the_legs() {
        let model = BodyModel::standard();
        let mut truth = BodyState::standard(&model);
        truth.place(&model, 0.4, &Vector3::new(0.3, -0.2, 0.95));
        for (k, dof) in model.dofs.iter().enumerate() {
            truth.pose[k] = match dof.name.as_str() {
                "LeftArm.abduct" => 40_f64.to_radians(),
                "RightArm.abduct" => -40_f64.to_radians(),
                "LeftLeg.flex" | "RightLeg.flex" => 5_f64.to_radians(),
                _ => truth.pose[k],
            };
        }
        // name, joint centres from its landmarks (hips, knees, ankles,
        // elbows, wrists).
        let expected = [
            ("plug-in-gait-lower", 6),
            ("plug-in-gait-full", 10),
            ("isb-anatomical", 10),
            ("cluster", 6),
        ];
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut noise = move || {
            // xorshift64*, mapped to ±1.
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            let bits = state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
            (bits as f64 / (1_u64 << 53) as f64).mul_add(2.0, -1.0)
        };
        for (name, centres) in expected {
            let set = read(name, &model);
            let frame: Vec<Option<Point3<f64>>> = set
                .positions(&model, &truth)
                .unwrap()
                .into_iter()
                .map(|x| {
                    let offset = Vector3::new(noise(), noise(), noise());
                    let offset = offset.try_normalize(1e-9).unwrap_or_else(Vector3::x) * 0.003;
                    Some(x + offset)
                })
                .collect();
            let trial = calibrate(
                &model,
                &set,
                &[frame],
                &StaticTrialConfig::default(),
                &FitConfig::default(),
            )
            .unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(trial.centres.len(), centres, "{name}: {:?}", trial.centres);
            // Each where the truth has its joint: the landmarks agree with
            // the static trial's rules (Harrington's hips, the midpoints) on
            // the standard body.
            let posed = model.forward(&truth.shape, &truth.pose).unwrap();
            for centre in &trial.centres {
                let error_m = (centre.position.coords
                    - posed.world_from_joint[centre.joint].translation.vector)
                    .norm();
                assert!(
                    error_m < 0.01,
                    "{name}: {} {} off by {:.1} mm",
                    model.joints[centre.joint].name,
                    centre.method,
                    error_m * 1e3
                );
            }
            let mut worst = (0.0_f64, "");
            for (k, dof) in model.dofs.iter().enumerate() {
                let joint = &model.joints[dof.joint].name;
                if joint.ends_with("Leg") || joint.ends_with("Foot") {
                    let error = (trial.pose[k] - truth.pose[k]).abs().to_degrees();
                    if error > worst.0 {
                        worst = (error, &dof.name);
                    }
                }
            }
            println!(
                "{name}: {} centres, residual {:.1} mm, worst leg angle {:.2}° ({})",
                trial.centres.len(),
                trial.residual_m * 1e3,
                worst.0,
                worst.1
            );
            assert!(worst.0 < 5.0, "{name}: {} off by {:.1}°", worst.1, worst.0);
            assert!(
                trial.implausible.is_empty(),
                "{name}: {:?}",
                trial.implausible
            );
        }
    }
}
