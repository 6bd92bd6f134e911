//! # solver — the bodycap method as a library
//!
//! Every stage of Fua, Gruen, Plänkers, D'Apuzzo and Thalmann (1998) is a pure
//! function here: no I/O beyond byte slices, no threads, and the same code runs
//! natively (in the `bodycap` bridge) and in the browser (compiled to
//! `wasm32-unknown-unknown`).
//!
//! Modules in pipeline order:
//!
//! | module | stage |
//! |---|---|
//! | [`image`] | 8-bit grey images as they come from a camera |
//! | [`camera`] | camera model: collinearity, Brown distortion, affinity, Jacobians |
//! | [`rig`] | the calibrated cameras of a capture and their JSON calibration file |
//! | [`rig_formats`] | other tools' calibrations: Anipose / Pose2Sim / Caliscope TOML, OpenCV-style JSON, Qualisys, Vicon, EasyMocap |
//! | [`board`] | intrinsics from checkerboard photos: corners, grid, Zhang's closed form, refinement |
//! | [`detect`] | target detection: high-pass, threshold, regions, centroids |
//! | [`correspond`] | multi-view correspondence in epipolar bands, confirmed in further views |
//! | [`intersect`] | forward intersection of rays with a precision per point |
//! | [`keypoints3d`] | 2-D keypoints of several views: the tracked person, left/right swaps, landmarks in 3-D |
//! | [`orient`] | initial approximations: relative orientation, resection |
//! | [`pipeline`] | the stages chained over frame sets, as the bridge and the browser run them |
//! | [`workflow`] | the standalone synthetic workflow, calibration to animation (the browser app without a bridge) |
//! | [`calibrate`] | system calibration from a moving bar: initial values, adjustment, report |
//! | [`lsq`] | the least-squares core: one Levenberg–Marquardt driver, robust losses, a Jacobian checker |
//! | [`bundle`] | self-calibrating bundle adjustment with a reference bar |
//! | [`track`] | 3-D tracking over three frames, with gaps bridged |
//! | [`body`] | the articulated body model: skeleton of DOFs about local z, one ellipsoid per bone; the complete animation model (metaballs, B-spline skin) |
//! | [`fit`] | the weighted, robust least-squares fit of the body to observations (markers) |
//! | [`export`] | the fitted skeleton and motion as BVH |
//! | [`bvh`] | BVH motion files: hierarchy, motion, forward kinematics |
//! | [`gltf`] | the skinned, animated body as glTF 2.0 binary (`.glb`) |
//! | [`markerless`] | the image-based observations of a frame set (stereo, silhouettes) and the fit to any subset |
//! | [`silhouette`] | silhouettes: background subtraction, outlines, least-squares B-spline snakes, rays |
//! | [`stereo`] | correlation stereo: rectified pairs, sub-pixel disparities, 3-D attractors with a σ each |
//! | [`synth`] | the synthetic capture with exactly known truth |
//! | [`trc`] | OpenSim TRC marker trajectories |
//! | [`formats`] | the files the command line, the bridge and the page share (`trajectories.json`) |
//! | [`c3d`] | C3D marker files as Vicon, Qualisys, Motion Analysis and Codamotion write them, read and written |
//! | [`wand_files`] | wand (bar) observations from other tools' CSV files |
//! | [`wire`] | the binary messages between bridge and browser |
//!
//! Dependency rule: `bridge` and `web` depend on `solver`, never the other way.

pub mod board;
pub mod body;
pub mod bundle;
pub mod bvh;
pub mod c3d;
pub mod calibrate;
pub mod camera;
pub mod correspond;
pub mod detect;
pub mod export;
pub mod fit;
pub mod formats;
pub mod gltf;
pub mod image;
pub mod intersect;
pub mod keypoints3d;
pub mod lsq;
pub mod markerless;
pub mod orient;
pub mod pipeline;
pub mod rig;
pub mod rig_formats;
pub mod silhouette;
pub mod stereo;
pub mod synth;
pub mod track;
pub mod trc;
pub mod wand_files;
pub mod wire;
pub mod workflow;

pub use camera::{Camera, WorldFromCamera};
pub use image::GrayImage;

#[cfg(all(test, target_arch = "wasm32"))]
wasm_bindgen_test::wasm_bindgen_test_configure!(run_in_browser);
