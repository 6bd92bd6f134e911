//! The messages between the page ([`crate::workflow`]) and the solver's
//! worker ([`crate::worker`]): one enum per direction, [`Request`] (page →
//! worker) and [`Reply`] (worker → page), both sides compiling the same
//! code; a leaf module.
//!
//! **On the wire** a message is a JS array `[header, payload]`: `header`
//! the message as JSON text (serde; the tag `job` names a request, `kind` a
//! reply), `payload` the binary parts that travel beside it (absent where
//! the variant has none), their buffers transferred, never copied into the
//! JSON: camera images as an array of `Uint8Array`s ([`Payload::images`]),
//! the fitted motion's and the skin's parts as an object of named typed
//! arrays ([`Payload::object`]), the glTF binary as one `Uint8Array`. Each
//! variant's documentation says what its payload is.
//!
//! A message that does not read is a [`ProtocolError`] naming what was
//! wrong (the worker answers it with [`Reply::Error`]); nothing panics.
//!
//! Numbers: JSON has no NaN or infinity, which `serde_json` writes as
//! `null`; a scalar read back is NaN then, and a list drops them
//! (`json_numbers`), as the page always showed them.

mod envelope;
mod json_numbers;

use serde::{Deserialize, Serialize};

pub use envelope::{Payload, Port, ProtocolError, field, images_of, post, post_or_warn, receive};
use json_numbers::{number, number_lists, numbers, point_lists, points};

/// A job for the worker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "job", rename_all = "snake_case")]
pub enum Request {
    /// The synthetic workflow's calibration from `bar_sets` sets of the bar
    /// (1–2000; the workflow's default when absent) → [`Reply::Calibrated`],
    /// with [`Reply::Progress`] and [`Reply::Iteration`] on the way.
    Calibrate {
        /// Sets of the bar to render.
        bar_sets: Option<usize>,
    },
    /// A wand calibration from easyWand / DLTdv texts (each told apart by
    /// its content, [`solver::wand_files::kind_of`]: the wand points, and
    /// where given background points and a camera profile, whose intrinsics
    /// are then held and whose sizes stand in for `image_size`) →
    /// [`Reply::Calibrated`] (source [`CalibrationSource::WandFiles`]).
    CalibrateWand {
        /// The files' texts.
        files: Vec<String>,
        /// `WxH` pixels, or empty where a camera profile gives the sizes.
        image_size: String,
        /// The bar's length, metres.
        bar_length_m: f64,
    },
    /// The synthetic walk (`walk_sets` sets, 1–2000) reconstructed and
    /// fitted with `rig_json`'s cameras (the true ones when absent) →
    /// reconstructed sets as [`Reply::Set`], then [`Reply::Fitted`],
    /// [`Reply::Skin`] and [`Reply::Glb`].
    Motion {
        /// Sets of the walk to render.
        walk_sets: Option<usize>,
        /// The page's calibration (a bodycap rig file's JSON).
        rig_json: Option<String>,
        /// Catmull–Clark levels of the skin (0–2; 2 when absent).
        skin_levels: Option<u8>,
    },
    /// The walk rendered first, then timed through detect → correspond →
    /// intersect → track → fit → [`Reply::Bench`].
    Bench {
        /// Sets of the walk (1–2000; 100 when absent).
        walk_sets: Option<usize>,
    },
    /// The last fitted body at frame `frame` (clamped to the motion),
    /// rendered textured, observed by stereo and silhouettes and fitted with
    /// the chosen observation types → [`Reply::Markerless`], then its views
    /// as a [`Reply::Set`] with the stereo cloud and the outlines.
    Markerless {
        /// The motion's frame, 0-based.
        frame: usize,
        /// Fit to the stereo attractors.
        stereo: bool,
        /// Fit to the silhouettes' rays.
        silhouettes: bool,
        /// Fit to the markers too.
        markers: bool,
    },
    /// A sketch on camera `camera`'s markerless view refined to its edges;
    /// without `points`, the fitted body's projected outline refined in
    /// `camera` or (no `camera`) in every view → one [`Reply::Outline`] per
    /// camera; the outline replaces the view's in the frame's observations.
    Outline {
        /// The camera, 0-based (needed with a sketch).
        camera: Option<usize>,
        /// The sketch, `[x, y]` pixels (at least four).
        points: Option<Vec<[f64; 2]>>,
    },
    /// The markerless frame fitted again with its observations as they now
    /// are (outlines sketched or refined included) → [`Reply::Markerless`].
    Refit,
    /// The complete model's metaballs refined against the markerless
    /// frame's stereo cloud and the skin built again →
    /// [`Reply::SkinRefined`], then that skin as a [`Reply::Skin`].
    RefineSkin {
        /// Catmull–Clark levels of the skin (0–2; 2 when absent).
        skin_levels: Option<u8>,
    },
    /// The last fitted body's outline projected into every camera at frame
    /// `frame` (0-based) → [`Reply::FrameView`], preceded by that frame's
    /// images as a [`Reply::Set`] when the motion was the synthetic walk.
    FrameView {
        /// The motion's frame, 0-based.
        frame: usize,
    },
    /// The motion step on sets the page will pass as
    /// [`Request::StreamSet`]s (from a bridge, live or a recording it plays,
    /// or from local files), each reconstructed as it comes; fitted at
    /// [`Request::StreamEnd`] → [`Reply::Fitted`] and the rest as after
    /// [`Request::Motion`].
    StreamMotion {
        /// The sets' cameras (a bodycap rig file's JSON).
        rig_json: String,
        /// The sets' rate, frames per second.
        frame_rate_hz: f64,
        /// Whose cameras they are, for the report.
        cameras_label: String,
    },
    /// A calibration from the bar in the sets the page will pass as
    /// [`Request::StreamSet`]s, detected in each as it comes and calibrated
    /// at [`Request::StreamEnd`] (world frame: the first camera's) →
    /// [`Reply::Calibrated`], compared with the sets' own cameras
    /// (`against_stream`) when `compare`.
    StreamCalibration {
        /// The sets' cameras (their image sizes; a bodycap rig file's JSON).
        rig_json: String,
        /// The bar's length, metres.
        bar_length_m: f64,
        /// Where the sets come from.
        source: CalibrationSource,
        /// Whether `rig_json` is a calibration to compare with (not
        /// nominal cameras).
        compare: bool,
    },
    /// One set of the stream job, one image per camera in camera order.
    /// Payload: the images' pixels, an array of `Uint8Array`s.
    StreamSet {
        /// Per image `[width, height]`, pixels.
        sizes: Vec<[u32; 2]>,
    },
    /// The end of the stream job's sets: the fit or the calibration.
    StreamEnd {
        /// Catmull–Clark levels of the skin (0–2; 2 when absent).
        skin_levels: Option<u8>,
    },
}

impl Request {
    /// The request's name, for the page's messages.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Calibrate { .. } => "calibrate",
            Self::CalibrateWand { .. } => "calibrate_wand",
            Self::Motion { .. } => "motion",
            Self::Bench { .. } => "bench",
            Self::Markerless { .. } => "markerless",
            Self::Outline { .. } => "outline",
            Self::Refit => "refit",
            Self::RefineSkin { .. } => "refine_skin",
            Self::FrameView { .. } => "frame_view",
            Self::StreamMotion { .. } => "stream_motion",
            Self::StreamCalibration { .. } => "stream_calibration",
            Self::StreamSet { .. } => "stream_set",
            Self::StreamEnd { .. } => "stream_end",
        }
    }
}

/// Where the sets of a calibration came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationSource {
    /// The synthetic workflow's bar.
    #[default]
    Synthetic,
    /// A bridge's stream.
    Stream,
    /// Local files opened in the page.
    Files,
    /// easyWand / DLTdv wand files.
    #[serde(rename = "wand files")]
    WandFiles,
}

impl CalibrationSource {
    /// Its name in the panel's `data-calibration-source`.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::Synthetic => "synthetic",
            Self::Stream => "stream",
            Self::Files => "files",
            Self::WandFiles => "wand files",
        }
    }
}

/// What the worker says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Reply {
    /// The worker runs; the synthetic scene's cameras.
    Ready {
        /// A bodycap rig file's JSON.
        rig_json: String,
    },
    /// How far a job is.
    Progress {
        /// What it does.
        stage: String,
        /// Steps done.
        done: usize,
        /// Steps in all.
        total: usize,
    },
    /// One bundle adjustment iteration of a calibration.
    Iteration {
        /// Rejection round (0 first).
        round: usize,
        /// Iteration within the round (1 first).
        iteration: usize,
        /// Robust cost after it.
        #[serde(deserialize_with = "number")]
        cost: f64,
        /// RMS of the image residuals, pixels.
        #[serde(deserialize_with = "number")]
        rms_px: f64,
    },
    /// A calibration, its report and its files.
    Calibrated(Box<Calibrated>),
    /// A fitted motion's report. Payload: an object with the
    /// [`FITTED_TEXTS`] as strings and the 3-D view's parts as typed
    /// arrays: `body` (`Float32Array`, [`Fitted::limbs`] × 12 per frame:
    /// centre and three semi-axes per limb, metres), `points` (x y z of
    /// every frame's points) with `point_counts` per frame (`Uint32Array`),
    /// `trajectories` (x y z of every trajectory's samples, NaN where it
    /// was not seen) with `trajectory_lengths` (`Uint32Array`).
    Fitted(Box<Fitted>),
    /// The complete animation model's skin on the fitted body, for the page
    /// to pose. Payload (unless `error`): an object of typed arrays, see
    /// the worker's `post_skin` and [`crate::skin_view::SkinView::from_object`].
    Skin {
        /// Why no skin could be built.
        error: Option<String>,
    },
    /// The animated body as glTF binary (the page's `motion.glb`).
    /// Payload: its bytes, a `Uint8Array`.
    Glb,
    /// The skin refined against the markerless frame's stereo cloud.
    SkinRefined(SkinRefined),
    /// The markerless frame's observations and fit.
    Markerless(Box<Markerless>),
    /// One camera's refined outline.
    Outline(Box<Outline>),
    /// Frame `frame` of the fitted motion: the body's outline per camera
    /// (pixels; empty where the body is out of view, or everywhere before a
    /// motion is fitted).
    FrameView {
        /// The frame, 0-based (clamped to the motion).
        frame: usize,
        /// Per camera, a closed polyline.
        #[serde(deserialize_with = "point_lists")]
        outlines: Vec<Vec<[f64; 2]>>,
    },
    /// Camera images to show. Payload: their pixels, an array of
    /// `Uint8Array`s, one per [`SetMeta::sizes`].
    Set(Box<SetMeta>),
    /// The benchmark's figures.
    Bench(Box<Bench>),
    /// A job failed, or a request did not read.
    Error {
        /// What went wrong.
        message: String,
    },
}

/// A calibration's report: see [`Reply::Calibrated`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibrated {
    /// The report as text.
    pub report: String,
    /// The rig as a bodycap rig file.
    pub rig_json: String,
    /// The rig as Anipose TOML.
    pub rig_toml: String,
    /// The DLT coefficients (DLTdv's layout), where every camera has them.
    pub rig_dlt_csv: Option<String>,
    /// The report file, as `bodycap calibrate --report` writes it
    /// ([`solver::formats::calibration_report`]).
    pub report_json: String,
    /// Per camera.
    pub cameras: Vec<CameraFigures>,
    /// The bar's length, mm.
    #[serde(deserialize_with = "number")]
    pub bar_length_mm: f64,
    /// The adjusted lengths' mean, mm.
    #[serde(deserialize_with = "number")]
    pub bar_mean_mm: f64,
    /// The adjusted lengths' spread, mm.
    #[serde(deserialize_with = "number")]
    pub bar_spread_mm: f64,
    /// The adjusted lengths' spread, percent of the length.
    #[serde(deserialize_with = "number")]
    pub bar_spread_percent: f64,
    /// The image residuals, x and y of each, pixels.
    #[serde(deserialize_with = "numbers")]
    pub residuals_px: Vec<f64>,
    /// Iterations of the adjustment.
    pub iterations: usize,
    /// Sets used.
    pub frames_used: usize,
    /// Per camera its errors against the synthetic truth (empty elsewhere).
    pub truth_errors: Vec<TruthError>,
    /// Weak coverage or geometry, in words.
    pub warnings: Vec<String>,
    /// easyWand's wand score, percent.
    #[serde(deserialize_with = "number")]
    pub wand_score_percent: f64,
    /// The bar triangulated freely with the final cameras, mm.
    #[serde(deserialize_with = "numbers")]
    pub free_bar_lengths_mm: Vec<f64>,
    /// Whether nothing speaks against it.
    pub verdict: Verdict,
    /// Why it should not be trusted, in words.
    pub doubts: Vec<String>,
    /// Where its sets came from.
    pub source: CalibrationSource,
    /// Sets received (stream calibrations).
    pub sets: Option<usize>,
    /// Against the sets' own calibration, when there was one to compare.
    pub against_stream: Option<AgainstStream>,
}

/// One camera's figures in a calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraFigures {
    /// Its name.
    pub name: String,
    /// Sets in which it saw the bar.
    pub frames: usize,
    /// Reprojection RMS, pixels.
    #[serde(deserialize_with = "number")]
    pub rms_px: f64,
    /// Share of the image the bar covered, 0–1.
    #[serde(deserialize_with = "number")]
    pub coverage: f64,
    /// Observations rejected.
    pub rejected: usize,
}

/// One camera's errors against the synthetic truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthError {
    /// The principal distance's relative error, percent.
    #[serde(deserialize_with = "number")]
    pub principal_distance_percent: f64,
    /// The projection centre's distance from the truth, mm.
    #[serde(deserialize_with = "number")]
    pub centre_mm: f64,
}

/// A calibration's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Nothing speaks against it.
    Good,
    /// See its doubts.
    Doubtful,
}

impl Verdict {
    /// The verdict in a word.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::Good => "good",
            Self::Doubtful => "doubtful",
        }
    }
}

/// A calibration in the first camera's frame against the sets' own
/// cameras, in what the datum does not fix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgainstStream {
    /// Per camera the principal distance's relative error, percent.
    #[serde(deserialize_with = "numbers")]
    pub principal_distance_percent: Vec<f64>,
    /// Per pair of cameras the distance between their centres.
    pub baselines: Vec<Baseline>,
}

/// The distance between two cameras' centres, found and its error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Baseline {
    /// The pair.
    pub cameras: [usize; 2],
    /// As calibrated, metres.
    #[serde(deserialize_with = "number")]
    pub found_m: f64,
    /// Less the sets' own, mm.
    #[serde(deserialize_with = "number")]
    pub error_mm: f64,
}

/// One of the fitted motion's download texts: a string of its own in the
/// payload of [`Reply::Fitted`], so that the page parses none of them, and
/// the page's download of it.
pub struct FittedText {
    /// The payload's field.
    pub field: &'static str,
    /// The id of the page's download link.
    pub link_id: &'static str,
    /// The downloaded file's name.
    pub file_name: &'static str,
    /// Its MIME type.
    pub mime: &'static str,
}

/// The fitted motion's download texts.
pub const FITTED_TEXTS: [FittedText; 4] = [
    FittedText {
        field: "bvh",
        link_id: "download-bvh",
        file_name: "motion.bvh",
        mime: "text/plain",
    },
    FittedText {
        field: "angles_csv",
        link_id: "download-angles",
        file_name: "angles.csv",
        mime: "text/csv",
    },
    FittedText {
        field: "points_json",
        link_id: "download-points",
        file_name: "points.json",
        mime: "application/json",
    },
    FittedText {
        field: "trajectories_json",
        link_id: "download-trajectories",
        file_name: "trajectories.json",
        mime: "application/json",
    },
];

/// A fitted motion's report: see [`Reply::Fitted`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fitted {
    /// Which cameras reconstructed it.
    pub cameras: String,
    /// Frames fitted.
    pub frames: usize,
    /// Seconds per frame.
    #[serde(deserialize_with = "number")]
    pub frame_time_s: f64,
    /// Trajectories named as markers.
    pub named: usize,
    /// Markers of the marker set.
    pub markers: usize,
    /// Trajectories tracked.
    pub trajectories: usize,
    /// Marker RMS, mm.
    #[serde(deserialize_with = "number")]
    pub rms_mm: f64,
    /// Frames the fit skipped.
    pub skipped: Vec<usize>,
    /// The 3-D points' ray residuals, mm.
    #[serde(deserialize_with = "numbers")]
    pub ray_rms_mm: Vec<f64>,
    /// Joint angle curves.
    pub curves: Vec<AngleCurve>,
    /// The fit against the synthetic walker's joint angles, when the sets
    /// were the built-in scene's.
    pub truth_angles: Option<TruthAngles>,
    /// Limbs per frame in the payload's `body`.
    pub limbs: usize,
}

/// A joint angle over the frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AngleCurve {
    /// The degree of freedom.
    pub name: String,
    /// Per frame, degrees.
    #[serde(deserialize_with = "numbers")]
    pub degrees: Vec<f64>,
}

/// The fit's joint angles against the walker's own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthAngles {
    /// RMS of the errors, degrees.
    #[serde(deserialize_with = "number")]
    pub rms_deg: f64,
    /// The largest error, degrees.
    #[serde(deserialize_with = "number")]
    pub max_deg: f64,
    /// Rotational DOFs compared.
    pub dofs: usize,
    /// Angle values compared.
    pub compared: usize,
}

/// The skin's refinement: see [`Reply::SkinRefined`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkinRefined {
    /// Iterations of the refinement.
    pub iterations: usize,
    /// Stereo points used.
    pub points: usize,
    /// Stereo points rejected.
    pub rejected: usize,
    /// RMS distance of the points from the skin before, mm.
    #[serde(deserialize_with = "number")]
    pub rms_before_mm: f64,
    /// And after, mm.
    #[serde(deserialize_with = "number")]
    pub rms_after_mm: f64,
    /// How long the refinement took, ms.
    #[serde(deserialize_with = "number")]
    pub refine_ms: f64,
    /// How long building the skin took, ms.
    #[serde(deserialize_with = "number")]
    pub skin_ms: f64,
}

/// The markerless frame's observations and fit: see [`Reply::Markerless`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Markerless {
    /// The motion's frame.
    pub frame: usize,
    /// Stereo attractors observed.
    pub attractors: usize,
    /// Silhouette rays observed.
    pub rays: usize,
    /// Per stereo pair, its matches.
    pub pairs: Vec<StereoPair>,
    /// Joint angles' RMS against the truth over the determined, degrees.
    #[serde(deserialize_with = "number")]
    pub angle_rms_deg: f64,
    /// Rotations the observations determined.
    pub determined: usize,
    /// Per joint, the fitted width's error, percent.
    pub width_errors: Vec<WidthError>,
    /// The fit's cost per observation type.
    pub cost_by_type: Vec<TypeCost>,
    /// Rendering, ms.
    #[serde(deserialize_with = "number")]
    pub render_ms: f64,
    /// Observing, ms.
    #[serde(deserialize_with = "number")]
    pub observe_ms: f64,
    /// Fitting, ms.
    #[serde(deserialize_with = "number")]
    pub fit_ms: f64,
    /// The stereo cloud, thinned (world frame, metres).
    #[serde(deserialize_with = "points")]
    pub cloud: Vec<[f64; 3]>,
}

/// A stereo pair's matches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StereoPair {
    /// The pair's cameras.
    pub cameras: [usize; 2],
    /// Matched.
    pub matched: usize,
    /// Searched.
    pub searched: usize,
}

/// A joint's fitted width against the truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WidthError {
    /// The joint.
    pub joint: String,
    /// The error, percent.
    #[serde(deserialize_with = "number")]
    pub percent: f64,
}

/// An observation type's share of the fit's cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TypeCost {
    /// The type.
    #[serde(rename = "type")]
    pub name: String,
    /// Its residuals.
    pub count: usize,
    /// Its cost.
    #[serde(deserialize_with = "number")]
    pub cost: f64,
}

/// Where an outline started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutlineFrom {
    /// A sketch on the view.
    Sketch,
    /// The fitted model's projected outline.
    Model,
}

impl OutlineFrom {
    /// Its name in the panel's `data-outline-from`.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::Sketch => "sketch",
            Self::Model => "model",
        }
    }
}

/// One camera's refined outline: see [`Reply::Outline`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outline {
    /// The camera.
    pub camera: usize,
    /// Where it started.
    pub from: OutlineFrom,
    /// The outline, pixels (closed).
    #[serde(deserialize_with = "points")]
    pub points: Vec<[f64; 2]>,
    /// The snake's iterations.
    pub iterations: usize,
    /// Samples that saw an edge.
    pub observed: usize,
    /// Samples in all.
    pub samples: usize,
    /// The start's distance from the true outline.
    pub start_errors: Option<OutlineDistances>,
    /// The refined outline's distance from the true outline.
    pub errors: OutlineDistances,
    /// How long the refinement took, ms.
    #[serde(deserialize_with = "number")]
    pub refine_ms: f64,
}

/// An outline's distance from the true one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutlineDistances {
    /// Median, pixels.
    #[serde(deserialize_with = "number")]
    pub median_px: f64,
    /// 90th percentile, pixels.
    #[serde(deserialize_with = "number")]
    pub p90_px: f64,
    /// Share within a pixel, 0–1.
    #[serde(deserialize_with = "number")]
    pub within_1px: f64,
    /// Samples compared.
    pub count: usize,
}

/// Camera images to show and what to draw over them: see [`Reply::Set`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetMeta {
    /// The set's index.
    pub index: usize,
    /// Per payload image `[width, height]`, pixels.
    pub sizes: Vec<[u32; 2]>,
    /// Per camera its targets, pixels.
    #[serde(deserialize_with = "point_lists")]
    pub targets: Vec<Vec<[f64; 2]>>,
    /// The set's 3-D points (world frame, metres).
    #[serde(deserialize_with = "points")]
    pub points: Vec<[f64; 3]>,
    /// Per camera the body's outline, pixels (the markerless views').
    #[serde(default, deserialize_with = "point_lists")]
    pub outlines: Vec<Vec<[f64; 2]>>,
}

/// The benchmark's figures: see [`Reply::Bench`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bench {
    /// Sets timed.
    pub sets: usize,
    /// How long they took, seconds.
    #[serde(deserialize_with = "number")]
    pub seconds: f64,
    /// Sets (triplets of images) per second.
    #[serde(deserialize_with = "number")]
    pub triplets_per_s: f64,
    /// The fitted poses, per frame.
    #[serde(deserialize_with = "number_lists")]
    pub poses: Vec<Vec<f64>>,
    /// The 3-D points, per frame.
    #[serde(deserialize_with = "point_lists")]
    pub points: Vec<Vec<[f64; 3]>>,
}
