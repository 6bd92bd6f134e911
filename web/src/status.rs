//! The status line: what the page receives and how it keeps up, and its
//! `data-` attributes for tests and scripts. A leaf: the app gathers the
//! facts ([`PageFacts`]), this module words them.

use std::collections::VecDeque;

use solver::wire::StreamInfo;
use web_sys::HtmlElement;

/// Window over which the received frame rate is measured, milliseconds.
const RATE_WINDOW_MS: f64 = 2000.0;

/// Counts of what arrived.
#[derive(Default)]
pub(crate) struct ReceiveStats {
    received: u64,
    dropped: u64,
    /// The newest set's sequence number.
    pub last_sequence: Option<u64>,
    arrivals_ms: VecDeque<f64>,
    /// Messages from the bridge that did not decode.
    pub bad_messages: u64,
}

impl ReceiveStats {
    /// Counts a set `sequence` that arrived at `now_ms`.
    pub(crate) fn record(&mut self, sequence: u64, now_ms: f64) {
        self.received += 1;
        if let Some(last) = self.last_sequence
            && sequence > last
        {
            self.dropped += sequence - last - 1;
        }
        self.last_sequence = Some(sequence);
        self.arrivals_ms.push_back(now_ms);
        while self
            .arrivals_ms
            .front()
            .is_some_and(|&t| now_ms - t > RATE_WINDOW_MS)
        {
            self.arrivals_ms.pop_front();
        }
    }

    /// Frame sets per second over the last [`RATE_WINDOW_MS`].
    fn rate_hz(&self, now_ms: f64) -> f64 {
        let recent = self
            .arrivals_ms
            .iter()
            .filter(|&&t| now_ms - t <= RATE_WINDOW_MS)
            .count();
        match self.arrivals_ms.front() {
            Some(&first) if recent > 1 => {
                let span_ms = (now_ms - first).clamp(1.0, RATE_WINDOW_MS);
                (recent as f64 - 1.0) * 1000.0 / span_ms
            }
            _ => 0.0,
        }
    }
}

/// How the page stands with its bridge's stream.
pub(crate) enum Connection {
    /// Trying to connect.
    Connecting,
    /// Connected.
    Open,
    /// Gone, and why.
    Closed(String),
}

/// How the page stands with the bridge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum BridgeMode {
    /// Trying to reach the bridge of the page's host, which may not exist.
    Probing,
    /// A bridge answered, or the page named one (`?bridge=`): keep trying
    /// when it goes away.
    Bridged,
    /// No bridge: the synthetic capture runs in the page.
    Standalone,
}

/// Exponentially weighted mean and the maximum of the page's per-frame work.
#[derive(Default)]
pub(crate) struct FrameTimes {
    mean_ms: f64,
    max_ms: f64,
}

impl FrameTimes {
    /// Weight of the newest frame in the running mean.
    const SMOOTHING: f64 = 0.05;

    /// Counts one frame's work, ms.
    pub(crate) fn record(&mut self, work_ms: f64) {
        self.mean_ms = if self.mean_ms == 0.0 {
            work_ms
        } else {
            self.mean_ms + Self::SMOOTHING * (work_ms - self.mean_ms)
        };
        self.max_ms = self.max_ms.max(work_ms);
    }
}

/// The page's handlers that ran long: the last [`LongWork::KEPT`] over
/// [`LongWork::OVER_MS`], what they handled, for how long and when (in the
/// status line's `data-long-work`, for tests and scripts: which work holds
/// the page).
#[derive(Default)]
pub(crate) struct LongWork {
    /// What, how long (ms) and when it started (ms on the page's clock).
    recent: VecDeque<(&'static str, f64, f64)>,
}

impl LongWork {
    /// A handler over this long is noted, ms.
    const OVER_MS: f64 = 30.0;
    /// How many are kept.
    const KEPT: usize = 24;

    /// Notes `what`, which started at `started_ms` and took `work_ms`, if
    /// that is long.
    pub(crate) fn record(&mut self, what: &'static str, started_ms: f64, work_ms: f64) {
        if work_ms > Self::OVER_MS {
            if self.recent.len() == Self::KEPT {
                self.recent.pop_front();
            }
            self.recent.push_back((what, work_ms, started_ms));
        }
    }

    /// `what: MS ms at AT ms, …`, oldest first.
    fn summary(&self) -> String {
        self.recent
            .iter()
            .map(|(what, ms, at)| format!("{what}: {ms:.0} ms at {at:.0} ms"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// What the status line shows of the page, gathered by the app.
pub(crate) struct PageFacts<'a> {
    /// The 3-D view's backend, once it runs.
    pub backend: Option<&'static str>,
    /// Why the 3-D view does not run.
    pub scene_problem: Option<&'a str>,
    /// How the page stands with the bridge.
    pub connection: &'a Connection,
    /// Whether it has one.
    pub bridge_mode: BridgeMode,
    /// Where it is.
    pub bridge_url: &'a str,
    /// What the views show.
    pub stream_info: Option<&'a StreamInfo>,
    /// The page's playback's position, when it plays a recording.
    pub playback_position: Option<u64>,
    /// What arrived.
    pub stats: &'a ReceiveStats,
    /// The page's work per frame.
    pub frame_work: &'a FrameTimes,
    /// The handlers that ran long.
    pub long_work: &'a LongWork,
    /// The timeline's frame.
    pub timeline_frame: usize,
    /// Vertices of the shown skin that the contact and untangling moved.
    pub skin_pressed: usize,
    /// Frames of the skin with an untangling.
    pub skin_untangled: usize,
    /// Triangles of the skin drawn.
    pub skin_triangles: u32,
    /// Epipolar curves drawn in the views.
    pub epipolar_curves: usize,
    /// Targets drawn in the views.
    pub targets: usize,
}

/// Shows `facts` at `now_ms` in the status line `status`: its text and its
/// `data-` attributes.
pub(crate) fn show(status: &HtmlElement, now_ms: f64, facts: &PageFacts) {
    let backend = match (facts.backend, facts.scene_problem) {
        (Some(backend), None) => backend.to_owned(),
        (_, Some(problem)) => format!("3-D view unavailable ({problem})"),
        (None, None) => "starting graphics".to_owned(),
    };
    let connection = match facts.connection {
        _ if facts.bridge_mode == BridgeMode::Standalone => {
            "standalone: no bridge; the synthetic capture and the workflows run in this page"
                .to_owned()
        }
        Connection::Connecting => format!("connecting to {}", facts.bridge_url),
        Connection::Open => match (facts.stream_info, facts.playback_position) {
            (Some(info), Some(_)) => {
                format!("playback: {} · {} cameras", info.source, info.cameras.len())
            }
            (Some(info), None) => {
                format!("live: {} · {} cameras", info.source, info.cameras.len())
            }
            (None, _) => "connected".to_owned(),
        },
        Connection::Closed(why) => format!("disconnected ({why}); retrying"),
    };
    let rate_hz = facts.stats.rate_hz(now_ms);
    let text = format!(
        "{backend} · {connection} · {rate_hz:.1} frames/s received · {} dropped · {} total",
        facts.stats.dropped, facts.stats.received
    );
    status.set_text_content(Some(&text));
    for (name, value) in attributes(facts, rate_hz) {
        let _ = status.set_attribute(name, &value);
    }
}

/// The status line's `data-` attributes, for tests and scripts.
fn attributes(facts: &PageFacts, rate_hz: f64) -> [(&'static str, String); 19] {
    [
        ("data-backend", facts.backend.unwrap_or("").to_owned()),
        (
            "data-connected",
            matches!(facts.connection, Connection::Open).to_string(),
        ),
        ("data-received", facts.stats.received.to_string()),
        ("data-dropped", facts.stats.dropped.to_string()),
        ("data-fps", format!("{rate_hz:.2}")),
        ("data-bad-messages", facts.stats.bad_messages.to_string()),
        ("data-timeline-frame", facts.timeline_frame.to_string()),
        ("data-skin-pressed", facts.skin_pressed.to_string()),
        ("data-skin-untangled", facts.skin_untangled.to_string()),
        ("data-skin-triangles", facts.skin_triangles.to_string()),
        ("data-epipolar-curves", facts.epipolar_curves.to_string()),
        (
            "data-standalone",
            (facts.bridge_mode == BridgeMode::Standalone).to_string(),
        ),
        (
            "data-source",
            facts
                .stream_info
                .map_or(String::new(), |i| i.source.clone()),
        ),
        ("data-targets", facts.targets.to_string()),
        (
            "data-playback-position",
            facts
                .playback_position
                .map_or(String::new(), |p| p.to_string()),
        ),
        (
            "data-frame-work-ms",
            format!("{:.2}", facts.frame_work.mean_ms),
        ),
        (
            "data-frame-work-max-ms",
            format!("{:.2}", facts.frame_work.max_ms),
        ),
        ("data-long-work", facts.long_work.summary()),
        (
            "data-scene-ok",
            (facts.backend.is_some() && facts.scene_problem.is_none()).to_string(),
        ),
    ]
}
