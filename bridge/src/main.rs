//! `bodycap`: the bridge's command line.

use std::net::SocketAddr;
use std::path::PathBuf;

use std::io::Write as _;

use anyhow::Context as _;
use bridge::{ServeConfig, SourceKind};
use clap::{Parser, Subcommand};

/// bodycap — video-based human body capture.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the web app and stream frame sets to every browser that connects.
    Serve(ServeArgs),
    /// Detect targets in 8-bit grey images (TIFF, PNG, PGM); JSON or OpenPTV output.
    Detect(bridge::commands::detect::DetectArgs),
    /// Write the synthetic capture with its exact truth (rig.json, truth.json).
    Synth(bridge::commands::synth::SynthArgs),
    /// 3-D points and trajectories from a capture: detect, correspond, intersect, track.
    Reconstruct(bridge::commands::reconstruct::ReconstructArgs),
    /// Calibrate the cameras from a moving reference bar (capture or easyWand/Argus CSV).
    Calibrate(bridge::commands::calibrate::CalibrateArgs),
    /// A camera's intrinsics from photos of a checkerboard.
    #[command(name = "calibrate-board")]
    CalibrateBoard(bridge::commands::board::BoardArgs),
    /// Fit the body model to marker trajectories (TRC) and write BVH.
    Fit(bridge::commands::fit::FitArgs),
    /// Compare two motions of OpenSim coordinates (.mot): RMS, max, bias, correlation each.
    Compare(bridge::commands::compare::CompareArgs),
    /// Convert a calibration between bodycap JSON, Anipose/Pose2Sim TOML and OpenCV-style JSON, or from Qualisys, Vicon and EasyMocap.
    Convert(bridge::commands::convert::ConvertArgs),
    /// List the video (V4L2) cameras and their formats.
    Devices,
    /// Turn an image-folder sequence (OpenPTV camN.FRAME, or a folder per camera) into a capture.
    Import(bridge::commands::import::ImportArgs),
}

#[derive(clap::Args)]
struct ServeArgs {
    /// Address to listen on (port 0 picks a free port). Beyond loopback the
    /// stream needs a token, printed at start with the URLs to open.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    /// Port to listen on; overrides the port of --listen.
    #[arg(long)]
    port: Option<u16>,
    /// An origin (`scheme://host[:port]`) besides the bridge's own whose
    /// pages may connect to the stream; repeatable.
    #[arg(long = "allow-origin", value_name = "ORIGIN")]
    allow_origins: Vec<String>,
    /// Frame source: `synthetic` (the built-in virtual capture).
    #[arg(long, default_value = "synthetic")]
    source: SourceKind,
    /// Frame rate of the source, frames per second.
    #[arg(long, default_value_t = 25.0)]
    fps: f64,
    /// A V4L2 camera (repeat for each: `--camera /dev/video0 --camera
    /// /dev/video2 …`), instead of --source; `bodycap devices` lists them.
    #[arg(long = "camera", value_name = "DEVICE")]
    cameras: Vec<PathBuf>,
    /// Image width, pixels (cameras: 768 unless given; the synthetic
    /// capture: its own unless given).
    #[arg(long)]
    width: Option<u32>,
    /// Image height, pixels (as --width).
    #[arg(long)]
    height: Option<u32>,
    /// Replay a capture directory (a recording) at its recorded speed,
    /// looping, instead of --source.
    #[arg(long, value_name = "REC")]
    replay: Option<PathBuf>,
    /// Record every frame set under DIR (a capture directory `rec-…` per
    /// recording), from the start; operators can stop and restart it.
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
    /// Directory holding the built web app (index.html and pkg/).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../target/dist"))]
    web_dir: PathBuf,
}

fn main() -> std::process::ExitCode {
    // A panic is a bug: said in one line with where it happened.
    std::panic::set_hook(Box::new(|info| {
        let message = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        let place = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        eprintln!("bodycap: internal error{place}: {message} (a bug: please report it)");
    }));
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            // One line with the whole chain of causes, no backtrace: these
            // are messages for the person at the terminal.
            eprintln!("bodycap: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    // Logs go to standard error: standard output carries results (JSON from
    // `detect`, the address from `serve`).
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Serve(args) => serve(args),
        Command::Detect(args) => bridge::commands::detect::run(&args),
        Command::Synth(args) => bridge::commands::synth::run(&args),
        Command::Reconstruct(args) => bridge::commands::reconstruct::run(&args).map(|_| ()),
        Command::Calibrate(args) => bridge::commands::calibrate::run(&args).map(|_| ()),
        Command::Convert(args) => bridge::commands::convert::run(&args),
        Command::CalibrateBoard(args) => bridge::commands::board::run(&args).map(|_| ()),
        Command::Fit(args) => bridge::commands::fit::run(&args).map(|_| ()),
        Command::Compare(args) => bridge::commands::compare::run(&args).map(|_| ()),
        Command::Import(args) => bridge::commands::import::run(&args).map(|_| ()),
        Command::Devices => {
            print!(
                "{}",
                bridge::cameras::report(&bridge::cameras::list_devices())
            );
            Ok(())
        }
    }
}

/// glibc's allocator set for a stream of large, short-lived buffers (frame
/// sets of megabytes, encoded once per client kind, recorded, dropped).
///
/// By default glibc serves such buffers with `mmap` until one is freed, then
/// from its heaps, and hands the top of a heap back to the system whenever
/// more than twice that is free. Under a stream that churns: pages are
/// returned and faulted in again many times a second, the resident memory
/// swings by a tenth, and the page faults cost latency. Here buffers up to
/// 32 MiB come from the heaps (`M_MMAP_THRESHOLD`, glibc's largest) and a
/// heap is trimmed only past 1 GiB free (`M_TRIM_THRESHOLD`): the memory a
/// stream's peak took stays for the next one. Measured on the load
/// benchmark run for 600 s (`bridge/benches/stream_load.rs`): the resident
/// memory within −1.4…+1.2 % of its mean (107 MB) instead of −6.9…+8.6 %,
/// the fast clients' p99 latency 27 ms instead of 29–34 ms.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(
    unsafe_code,
    reason = "mallopt only sets two of glibc's allocator parameters"
)]
fn steady_allocator() {
    const MMAP_THRESHOLD_BYTES: libc::c_int = 32 << 20;
    const TRIM_THRESHOLD_BYTES: libc::c_int = 1 << 30;
    for (parameter, value, name) in [
        (
            libc::M_MMAP_THRESHOLD,
            MMAP_THRESHOLD_BYTES,
            "M_MMAP_THRESHOLD",
        ),
        (
            libc::M_TRIM_THRESHOLD,
            TRIM_THRESHOLD_BYTES,
            "M_TRIM_THRESHOLD",
        ),
    ] {
        // SAFETY: mallopt reads no memory of ours; glibc takes its arenas'
        // locks itself, and this runs before the server starts its threads.
        let applied = unsafe { libc::mallopt(parameter, value) };
        if applied == 0 {
            tracing::warn!(
                parameter = name,
                value,
                "glibc refused an allocator setting"
            );
        }
    }
}

/// Other C libraries keep their own allocator's behaviour.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn steady_allocator() {}

fn serve(args: ServeArgs) -> anyhow::Result<()> {
    steady_allocator();
    let mut listen = args.listen;
    if let Some(port) = args.port {
        listen.set_port(port);
    }
    let access = bridge::access::Access::for_address(&listen)
        .context("cannot draw the access tokens from the system's random source")?
        .allowing_origins(args.allow_origins);
    let config = ServeConfig {
        listen,
        web_dir: args.web_dir,
        source: match (args.replay, args.cameras.is_empty()) {
            (Some(_), false) => anyhow::bail!("--replay and --camera: one source at a time"),
            (Some(recording), true) => SourceKind::Replay(recording),
            (None, false) => SourceKind::Cameras {
                paths: args.cameras,
                width: args.width.unwrap_or(768),
                height: args.height.unwrap_or(576),
            },
            (None, true) => match (args.source, args.width, args.height) {
                (SourceKind::Synthetic, Some(width), Some(height)) => {
                    SourceKind::SyntheticSized { width, height }
                }
                (source, _, _) => source,
            },
        },
        frame_rate_hz: args.fps,
        access: access.clone(),
        recordings: args.record,
    };
    let runtime = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    let served = runtime.block_on(async {
        // Listen before announcing the address, so that a Ctrl-C right after
        // the announcement already shuts down cleanly.
        let stop = stop_signal()?;
        let server = bridge::serve(config).await?;
        tracing::info!("serving the app at http://{}/", server.local_addr);
        // A closed standard output (a pipe whose reader left) must not stop
        // the server, so the error is ignored rather than panicking.
        let _ = match access.tokens() {
            None => writeln!(
                std::io::stdout(),
                "bodycap: open http://{}/ in a browser (Ctrl-C stops)",
                server.local_addr
            ),
            Some((operator, viewer)) => writeln!(
                std::io::stdout(),
                "bodycap: open http://{0}/?token={operator} in a browser (Ctrl-C stops); \
                 viewers (watch only): http://{0}/?token={viewer}",
                server.local_addr
            ),
        };
        server.serve_until(stop).await.context("the server failed")
    });
    // Whatever still runs (a blocking read of a camera that stopped
    // delivering) does not hold the process.
    runtime.shutdown_timeout(std::time::Duration::from_millis(200));
    served
}

/// Completes on Ctrl-C (SIGINT) or SIGTERM; the handlers are installed when
/// this returns.
fn stop_signal() -> anyhow::Result<impl Future<Output = ()>> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut interrupt = signal(SignalKind::interrupt()).context("cannot listen for Ctrl-C")?;
    let mut terminate = signal(SignalKind::terminate()).context("cannot listen for SIGTERM")?;
    Ok(async move {
        tokio::select! {
            _ = interrupt.recv() => tracing::info!("Ctrl-C: shutting down"),
            _ = terminate.recv() => tracing::info!("SIGTERM: shutting down"),
        }
    })
}
