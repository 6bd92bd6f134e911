//! What the workflow panel shows of the worker's results: the calibration's
//! report, plots and files, the fitted motion's, and the markerless jobs'
//! figures — as the panel's text and its `data-` attributes.

use std::fmt::Write as _;

use wasm_bindgen::JsValue;

use super::{WorkerEvent, Workflow};
use crate::motion_view::{MotionParts, MotionView};
use crate::plots;
use crate::worker_protocol::{
    self, AgainstStream, Calibrated, CalibrationSource, FITTED_TEXTS, Fitted, Markerless, Outline,
    SkinRefined, TruthAngles,
};

impl Workflow {
    /// Shows the skin refinement's report (the new skin follows in a
    /// [`crate::worker_protocol::Reply::Skin`]).
    pub(super) fn show_refined_skin(&mut self, refined: &SkinRefined) {
        let (before, after) = (refined.rms_before_mm, refined.rms_after_mm);
        self.set_data("data-skin-rms-before-mm", &format!("{before:.3}"));
        self.set_data("data-skin-rms-after-mm", &format!("{after:.3}"));
        self.progress.set_text_content(Some(&format!(
            "skin refined against {} stereo points ({} rejected) in {} iterations: \
             {before:.2} mm → {after:.2} mm RMS from the skin (refine {:.0} ms, skin {:.0} ms)",
            refined.points,
            refined.rejected,
            refined.iterations,
            refined.refine_ms,
            refined.skin_ms,
        )));
        self.set_state("refined");
    }

    /// Shows an outline job's outcome for one camera; the outline for its
    /// view.
    pub(super) fn show_outline(&mut self, outline: Outline) -> WorkerEvent {
        let from = outline.from.label();
        let (median, within) = (outline.errors.median_px, outline.errors.within_1px);
        self.outlines_refined += 1;
        self.set_data("data-outlines-refined", &self.outlines_refined.to_string());
        self.set_data("data-outline-from", from);
        self.set_data("data-outline-median-px", &format!("{median:.3}"));
        self.set_data("data-outline-within-1px", &format!("{within:.3}"));
        self.progress.set_text_content(Some(&format!(
            "camera {}: the {from}'s outline refined in {:.0} ms ({} iterations): \
             {median:.2} px median from the true outline ({:.0} % within 1 px), was {:.2} px; \
             fit again to use it",
            outline.camera,
            outline.refine_ms,
            outline.iterations,
            100.0 * within,
            outline.start_errors.map_or(f64::NAN, |e| e.median_px),
        )));
        self.set_state("outlined");
        WorkerEvent::Outline(outline.camera, outline.points)
    }

    /// Shows the markerless job's outcome; its stereo cloud for the 3-D view.
    pub(super) fn show_markerless(&self, markerless: Markerless) -> WorkerEvent {
        let (attractors, rms) = (markerless.attractors, markerless.angle_rms_deg);
        self.set_data("data-markerless-attractors", &format!("{attractors}"));
        self.set_data("data-markerless-rays", &format!("{}", markerless.rays));
        self.set_data("data-markerless-rms-deg", &format!("{rms:.3}"));
        self.progress.set_text_content(Some(&format!(
            "markerless, frame {}: {attractors} stereo attractors, {} silhouette rays; \
             joint angles {rms:.2}° RMS over the {} determined \
             (render {:.0} ms, observe {:.0} ms, fit {:.0} ms)",
            markerless.frame,
            markerless.rays,
            markerless.determined,
            markerless.render_ms,
            markerless.observe_ms,
            markerless.fit_ms,
        )));
        self.set_state("fitted");
        WorkerEvent::Cloud(markerless.cloud)
    }

    /// A calibration from the stream against the stream's own cameras:
    /// lines for the report, and the largest errors as `data-` attributes
    /// (against the stream's, or the opened files', own calibration).
    fn show_against_stream(&self, against: &AgainstStream, source: &str, report: &mut String) {
        let mut worst_percent: f64 = 0.0;
        for (camera, percent) in against.principal_distance_percent.iter().enumerate() {
            worst_percent = worst_percent.max(percent.abs());
            let _ = writeln!(
                report,
                "against {source} own calibration: camera {camera}: principal distance {percent:+.4} %"
            );
        }
        let mut worst_mm: f64 = 0.0;
        for baseline in &against.baselines {
            let [a, b] = baseline.cameras;
            worst_mm = worst_mm.max(baseline.error_mm.abs());
            let _ = writeln!(
                report,
                "against {source} own calibration: cameras [{a},{b}]: {:.4} m apart, {:+.2} mm off",
                baseline.found_m, baseline.error_mm
            );
        }
        self.set_data(
            "data-principal-distance-error-percent",
            &format!("{worst_percent:.5}"),
        );
        self.set_data("data-baseline-error-mm", &format!("{worst_mm:.3}"));
    }

    pub(super) fn show_calibration(&mut self, calibrated: &Calibrated) {
        let worst_rms = calibrated
            .cameras
            .iter()
            .map(|c| c.rms_px)
            .fold(0.0, f64::max);
        let spread = calibrated.bar_spread_percent;
        let mut report = calibrated.report.clone();
        for (camera, error) in calibrated.truth_errors.iter().enumerate() {
            let _ = writeln!(
                report,
                "against the synthetic truth: camera {camera}: principal distance {:.4} %, centre {:.2} mm",
                error.principal_distance_percent, error.centre_mm
            );
        }
        if let Some(against) = &calibrated.against_stream {
            let source = match calibrated.source {
                CalibrationSource::Files => "the files'",
                _ => "the stream's",
            };
            self.show_against_stream(against, source, &mut report);
        }
        self.set_data("data-calibration-source", calibrated.source.label());
        self.report.set_text_content(Some(&report));
        self.rig_json = Some(calibrated.rig_json.clone());
        self.set_data("data-calibration-rms-px", &format!("{worst_rms:.5}"));
        self.set_data("data-bar-spread-percent", &format!("{spread:.5}"));
        let wand_score = calibrated.wand_score_percent;
        let verdict = calibrated.verdict.label();
        self.set_data("data-wand-score-percent", &format!("{wand_score:.5}"));
        self.set_data("data-calibration-verdict", verdict);
        self.add_calibration_downloads(calibrated);
        self.set_plot(
            "plot-bar-lengths",
            &plots::histogram(
                "plot-bar-lengths",
                &format!(
                    "bar triangulated freely: wand score {wand_score:.3} % (adjusted: spread {spread:.4} %)"
                ),
                &calibrated.free_bar_lengths_mm,
                24,
                "mm",
            ),
        );
        self.set_plot(
            "plot-residuals",
            &plots::histogram(
                "plot-residuals",
                &format!("image residuals (worst camera RMS {worst_rms:.3} px)"),
                &calibrated.residuals_px,
                30,
                "px",
            ),
        );
        self.progress.set_text_content(Some(&format!(
            "calibrated: {} iterations, wand score {wand_score:.3} %, {verdict}",
            calibrated.iterations
        )));
        self.set_state("calibrated");
    }

    /// The calibration's downloads: the rig as JSON, TOML and (where
    /// defined) DLT coefficients, and its report file.
    fn add_calibration_downloads(&mut self, calibrated: &Calibrated) {
        self.downloads.add_text(
            "download-calibration-report",
            "report.json",
            "application/json",
            &calibrated.report_json,
        );
        self.downloads.add_text(
            "download-calibration-json",
            "calibration.json",
            "application/json",
            &calibrated.rig_json,
        );
        self.downloads.add_text(
            "download-calibration-toml",
            "calibration.toml",
            "application/toml",
            &calibrated.rig_toml,
        );
        if let Some(dlt) = &calibrated.rig_dlt_csv {
            self.downloads.add_text(
                "download-calibration-dlt",
                "calibration.dlt.csv",
                "text/csv",
                dlt,
            );
        }
    }

    /// The worker's fitted motion (see [`crate::worker_protocol::Reply::Fitted`]):
    /// the report and downloads shown, the motion for the 3-D view.
    pub(super) fn show_fitted(
        &mut self,
        fitted: &Fitted,
        payload: &JsValue,
    ) -> Option<WorkerEvent> {
        // The texts are downloads: blobs made of the strings as they came.
        for text in &FITTED_TEXTS {
            if let Ok(value) = worker_protocol::field::<js_sys::JsString>(payload, text.field) {
                self.downloads.add_blob(
                    text.link_id,
                    text.file_name,
                    text.mime,
                    &js_sys::Array::of1(&value),
                );
            }
        }
        self.show_motion(fitted);
        let floats = |name: &str| {
            worker_protocol::field::<js_sys::Float32Array>(payload, name).map(|a| a.to_vec())
        };
        let counts = |name: &str| {
            worker_protocol::field::<js_sys::Uint32Array>(payload, name).map(|a| a.to_vec())
        };
        let parts = (|| {
            Ok::<_, worker_protocol::ProtocolError>(MotionParts {
                frame_time_s: fitted.frame_time_s,
                limbs: fitted.limbs,
                body: floats("body")?,
                points: floats("points")?,
                point_counts: counts("point_counts")?,
                trajectories: floats("trajectories")?,
                trajectory_lengths: counts("trajectory_lengths")?,
            })
        })();
        match parts {
            Ok(parts) => MotionView::from_parts(&parts).map(WorkerEvent::Motion),
            Err(error) => {
                web_sys::console::warn_1(&format!("bodycap worker: fitted: {error}").into());
                None
            }
        }
    }

    /// The fitted motion's report and plots (its downloads are made by
    /// [`Self::show_fitted`]).
    fn show_motion(&mut self, fitted: &Fitted) {
        let series: Vec<(String, Vec<f64>)> = fitted
            .curves
            .iter()
            .map(|c| (c.name.clone(), c.degrees.clone()))
            .collect();
        self.set_plot(
            "plot-angles",
            &plots::curves(
                "plot-angles",
                "joint angles (flexion)",
                &series,
                fitted.frame_time_s,
                "s",
                "°",
            ),
        );
        self.set_plot(
            "plot-rays",
            &plots::histogram(
                "plot-rays",
                "ray residuals of the 3-D points",
                &fitted.ray_rms_mm,
                30,
                "mm",
            ),
        );
        let frames = fitted.frames;
        self.set_data("data-frames", &format!("{frames}"));
        self.set_data("data-rms-mm", &format!("{:.3}", fitted.rms_mm));
        let truth = self.show_truth_angles(fitted.truth_angles.as_ref());
        self.progress.set_text_content(Some(&format!(
            "fitted: {frames} frames, {} of {} trajectories named, marker RMS {:.2} mm (with {}){}",
            fitted.named, fitted.trajectories, fitted.rms_mm, fitted.cameras, truth
        )));
        self.set_state("fitted");
    }

    /// The fit against the built-in walker's own joint angles, when it was
    /// the source: `data-` attributes and a clause for the status line
    /// (empty, and the attributes removed, for any other source).
    fn show_truth_angles(&self, truth: Option<&TruthAngles>) -> String {
        let Some(truth) = truth else {
            for name in ["data-truth-angle-rms-deg", "data-truth-angle-dofs"] {
                let _ = self.panel.remove_attribute(name);
            }
            return String::new();
        };
        self.set_data("data-truth-angle-rms-deg", &format!("{:.3}", truth.rms_deg));
        self.set_data("data-truth-angle-dofs", &format!("{}", truth.dofs));
        format!(
            "; joint angles {:.2}° RMS from the walker's truth (worst {:.1}°) over the {} \
             rotations the markers determine",
            truth.rms_deg, truth.max_deg, truth.dofs
        )
    }
}
