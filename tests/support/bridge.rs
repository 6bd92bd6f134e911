//! A bridge on a free loopback port, run in the test process.

use std::net::{Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};

use bridge::access::Access;
use bridge::{RunningServer, ServeConfig, SourceKind};

/// The web app built by `cargo xtask` (`BODYCAP_WEB_DIR` overrides).
#[must_use]
pub fn built_web_dir() -> PathBuf {
    std::env::var_os("BODYCAP_WEB_DIR").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/dist"),
        PathBuf::from,
    )
}

/// Starts a bridge with the synthetic source at `frame_rate_hz`, serving
/// `web_dir`, on 127.0.0.1 with a port the system picks.
pub async fn start(web_dir: &Path, frame_rate_hz: f64) -> anyhow::Result<RunningServer> {
    start_with_access(web_dir, frame_rate_hz, Access::open()).await
}

/// [`start`] requiring `access`'s tokens.
pub async fn start_with_access(
    web_dir: &Path,
    frame_rate_hz: f64,
    access: Access,
) -> anyhow::Result<RunningServer> {
    start_recording(web_dir, frame_rate_hz, access, None).await
}

/// [`start_with_access`], recording from the start into `recordings` (a
/// `rec-…` directory per recording) when given.
pub async fn start_recording(
    web_dir: &Path,
    frame_rate_hz: f64,
    access: Access,
    recordings: Option<PathBuf>,
) -> anyhow::Result<RunningServer> {
    let config = ServeConfig {
        listen: SocketAddr::from((Ipv4Addr::LOCALHOST, 0)),
        web_dir: web_dir.to_owned(),
        source: SourceKind::Synthetic,
        frame_rate_hz,
        access,
        recordings,
    };
    Ok(bridge::serve(config).await?)
}

/// Starts a bridge that replays the capture directory `capture` (at its
/// recorded speed, over and over), serving `web_dir`, on 127.0.0.1 with a
/// port the system picks.
pub async fn start_replay(web_dir: &Path, capture: &Path) -> anyhow::Result<RunningServer> {
    let config = ServeConfig {
        listen: SocketAddr::from((Ipv4Addr::LOCALHOST, 0)),
        web_dir: web_dir.to_owned(),
        source: SourceKind::Replay(capture.to_owned()),
        frame_rate_hz: 25.0,
        access: Access::open(),
        recordings: None,
    };
    Ok(bridge::serve(config).await?)
}

/// `bodycap synth`'s arguments with its defaults (one walk set of three
/// 768 × 576 cameras at 25 fps, seed 1) writing to `out`; tests change
/// what they need.
#[must_use]
pub fn synth_args(out: PathBuf) -> bridge::commands::synth::SynthArgs {
    bridge::commands::synth::SynthArgs {
        out,
        frames: 1,
        fps: 25.0,
        seed: 1,
        bar: false,
        bar_length: 0.5,
        interlaced: false,
        cameras: 3,
        width: 768,
        height: 576,
        k1: 0.0,
        field_wand: false,
        bvh: None,
        bvh_scale: solver::bvh::CMU_METRES_PER_UNIT,
    }
}

/// A directory holding a minimal `index.html`, for tests that only use the
/// stream; removed when dropped.
pub struct ScratchWebDir {
    path: PathBuf,
}

impl ScratchWebDir {
    /// Creates a fresh directory under the system's temporary directory.
    pub fn new(name: &str) -> anyhow::Result<Self> {
        let path = std::env::temp_dir().join(format!("bodycap-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&path)?;
        std::fs::write(
            path.join("index.html"),
            "<!doctype html><title>test</title>",
        )?;
        Ok(Self { path })
    }

    /// Its path.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for ScratchWebDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}
