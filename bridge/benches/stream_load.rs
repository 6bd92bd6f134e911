//! Load benchmark of the bridge: `bodycap serve` (its own process) streaming
//! 3 × 1280 × 720 at 30 frames/s, recording every set, to 8 loopback clients
//! — 6 reading as fast as they can, 2 reading one set every 100 ms — for 60 s
//! (`BODYCAP_LOAD_SECONDS` to change).
//!
//! The source is a replay of a synthetic capture written first by `bodycap
//! synth` (3 s, looped): like cameras, whose frames arrive by DMA, it costs
//! the bridge only reading the images, not rendering them, so the figures are
//! the bridge's own. (`BODYCAP_LOAD_SOURCE=synthetic` renders live instead;
//! on two cores the renderer alone falls short of 30 frames/s at this size.)
//!
//! A ninth client, beside the eight, views as a slow link would: JPEG
//! previews reduced 4× (quality 70) and the targets the bridge detects; its
//! bytes per set and latency are reported too (`BODYCAP_LOAD_PREVIEW=0`
//! leaves it out).
//!
//! Prints per client the delivered frame rate, its share of the sets the
//! source produced, and its
//! latency p50 / p99 from capture (the stream's `started_unix_us` plus the
//! set's `capture_time_us`) to receipt; the bridge's CPU (its process's time
//! on CPU over the wall time, from `/proc/PID/stat`); and what the
//! recorder wrote and lost.
//!
//! The bridge's resident memory is sampled every [`RSS_INTERVAL`] and
//! printed as a curve, with its spread after the warm-up (the first sixth
//! of the run, at least 10 s): a soak is this benchmark run long,
//! `BODYCAP_LOAD_SECONDS=600`.
//!
//! `cargo bench -p bridge --bench stream_load`

use std::io::{BufRead as _, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context as _, bail};
use futures_util::{SinkExt as _, StreamExt as _};
use solver::wire::{ClientMessage, ImageDelivery, ServerMessage};
use tokio_tungstenite::tungstenite::Message;

const CLIENTS: usize = 8;
const SLOW_CLIENTS: usize = 2;
const SLOW_READ_INTERVAL: Duration = Duration::from_millis(100);
const FRAME_RATE_HZ: f64 = 30.0;

#[derive(Debug, Default)]
struct ClientResult {
    received: u64,
    latencies_us: Vec<u64>,
    bytes: u64,
}

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

async fn client(
    url: String,
    slow: bool,
    preview: bool,
    until: Instant,
) -> anyhow::Result<ClientResult> {
    let (mut socket, _) = tokio_tungstenite::connect_async(url).await?;
    if preview {
        let subscribe = ClientMessage::Subscribe {
            max_frame_rate_hz: 0.0,
            images: ImageDelivery::Preview {
                downscale: 4,
                jpeg_quality: 70,
            },
            targets: true,
        };
        socket
            .send(Message::Binary(subscribe.encode().into()))
            .await?;
    }
    let mut result = ClientResult::default();
    let mut started_unix_us = None;
    while Instant::now() < until {
        let Ok(Some(message)) = tokio::time::timeout(Duration::from_secs(2), socket.next()).await
        else {
            continue;
        };
        let Message::Binary(bytes) = message? else {
            continue;
        };
        let received_us = unix_us();
        result.bytes += bytes.len() as u64;
        if preview {
            match ServerMessage::decode(&bytes)? {
                ServerMessage::PreviewSet(set) => {
                    result.received += 1;
                    if let Some(started) = started_unix_us {
                        result
                            .latencies_us
                            .push(received_us.saturating_sub(started + set.capture_time_us));
                    }
                }
                ServerMessage::StreamInfo(info) => started_unix_us = Some(info.started_unix_us),
                _ => {}
            }
            continue;
        }
        // Only the header: a viewer's decoding is not the bridge's load.
        if let Some((_, capture_time_us)) = ServerMessage::peek_frame_set(&bytes)? {
            result.received += 1;
            if let Some(started) = started_unix_us {
                result
                    .latencies_us
                    .push(received_us.saturating_sub(started + capture_time_us));
            }
        } else if let ServerMessage::StreamInfo(info) = ServerMessage::decode(&bytes)? {
            started_unix_us = Some(info.started_unix_us);
        }
        if slow {
            tokio::time::sleep(SLOW_READ_INTERVAL).await;
        }
    }
    let _ = socket.close(None).await;
    Ok(result)
}

/// The recorder's final account (sets written, lost), from an operator's
/// `StopRecording`.
async fn recorder_account(addr: &str) -> anyhow::Result<(u64, u64)> {
    let (mut socket, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws")).await?;
    socket
        .send(Message::Binary(
            ClientMessage::StopRecording.encode().into(),
        ))
        .await?;
    while let Some(message) = socket.next().await {
        if let Message::Binary(bytes) = message?
            && let ServerMessage::RecordingStatus {
                frame_sets_written,
                frame_sets_lost,
                ..
            } = ServerMessage::decode(&bytes)?
        {
            return Ok((frame_sets_written, frame_sets_lost));
        }
    }
    bail!("no recording status")
}

/// How often the bridge's resident memory is sampled.
const RSS_INTERVAL: Duration = Duration::from_secs(10);

/// The resident set of process `pid`, bytes (`VmRSS` of `/proc/PID/status`).
fn rss_bytes(pid: u32) -> anyhow::Result<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let kib: u64 = text
        .lines()
        .find_map(|line| line.strip_prefix("VmRSS:"))
        .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse().ok())
        .context("no VmRSS")?;
    Ok(kib * 1024)
}

/// Samples the resident memory of `pid` every [`RSS_INTERVAL`] until
/// `until`: (seconds since the start, bytes).
fn sample_rss(pid: u32, until: Instant) -> Vec<(f64, u64)> {
    let started = Instant::now();
    let mut samples = Vec::new();
    while Instant::now() < until {
        if let Ok(bytes) = rss_bytes(pid) {
            samples.push((started.elapsed().as_secs_f64(), bytes));
        }
        std::thread::sleep(RSS_INTERVAL.min(until.saturating_duration_since(Instant::now())));
    }
    samples
}

/// CPU time of process `pid` so far, all its threads (`/proc/PID/stat`'s
/// user and system time, in the kernel's 100 Hz ticks), nanoseconds.
fn cpu_ns(pid: u32) -> anyhow::Result<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    // Fields after the command name in parentheses: state is the first,
    // utime the 12th, stime the 13th.
    let fields: Vec<&str> = text
        .rsplit_once(')')
        .context("stat")?
        .1
        .split_whitespace()
        .collect();
    let ticks = |k: usize| -> anyhow::Result<u64> {
        Ok(fields.get(k).context("stat field")?.parse::<u64>()?)
    };
    Ok((ticks(11)? + ticks(12)?) * 10_000_000)
}

fn percentile(values: &mut [u64], fraction: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_unstable();
    let index = ((values.len() - 1) as f64 * fraction).round() as usize;
    values[index] as f64 / 1e3
}

/// Starts `bodycap serve` (recording into `scratch` when `record`) on the
/// source the environment picks; the process and its address.
fn start_bridge(
    scratch: &std::path::Path,
    web: &std::path::Path,
    record: bool,
) -> anyhow::Result<(std::process::Child, String)> {
    let live = std::env::var("BODYCAP_LOAD_SOURCE").is_ok_and(|v| v == "synthetic");
    let mut command = Command::new(env!("CARGO_BIN_EXE_bodycap"));
    command.args(["serve", "--listen", "127.0.0.1:0", "--fps", "30"]);
    if live {
        command.args(["--width", "1280", "--height", "720"]);
    } else {
        let capture = scratch.join("source");
        let status = Command::new(env!("CARGO_BIN_EXE_bodycap"))
            .args(["synth", "--frames", "90", "--fps", "30"])
            .args(["--width", "1280", "--height", "720", "--out"])
            .arg(&capture)
            .stdout(Stdio::null())
            .status()?;
        if !status.success() {
            bail!("bodycap synth failed: {status}");
        }
        command.arg("--replay").arg(&capture);
    }
    if record {
        command.arg("--record").arg(scratch.join("recordings"));
    }
    let mut bridge = command
        .arg("--web-dir")
        .arg(web)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()?;
    let stdout = bridge.stdout.take().context("no stdout")?;
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line)?;
    let addr = line
        .split("http://")
        .nth(1)
        .and_then(|rest| rest.split('/').next())
        .context("no address announced")?
        .to_owned();
    Ok((bridge, addr))
}

#[allow(
    clippy::disallowed_methods,
    reason = "a benchmark reads the clock and the bridge's process statistics"
)]
fn main() -> anyhow::Result<()> {
    // `cargo bench` passes `--bench`; nothing else to parse.
    let seconds: u64 = std::env::var("BODYCAP_LOAD_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let scratch = std::env::temp_dir().join(format!("bodycap-load-{}", std::process::id()));
    let web = scratch.join("web");
    std::fs::create_dir_all(&web)?;
    std::fs::write(web.join("index.html"), "<!doctype html><title>load</title>")?;
    let record = std::env::var("BODYCAP_LOAD_RECORD").map_or(true, |v| v != "0");
    let with_preview = std::env::var("BODYCAP_LOAD_PREVIEW").map_or(true, |v| v != "0");
    let (mut bridge, addr) = start_bridge(&scratch, &web, record)?;
    let pid = bridge.id();
    println!(
        "bridge at {addr}: 3 × 1280 × 720 at {FRAME_RATE_HZ} frames/s, {CLIENTS} clients ({SLOW_CLIENTS} slow){}, {seconds} s",
        if with_preview {
            " and a slow-link one"
        } else {
            ""
        }
    );
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let (cpu_start, wall_start) = (cpu_ns(pid)?, Instant::now());
    let until = Instant::now() + Duration::from_secs(seconds);
    let rss = std::thread::spawn(move || sample_rss(pid, until));
    let mut results = runtime.block_on(async {
        let clients = if with_preview { CLIENTS + 1 } else { CLIENTS };
        let tasks: Vec<_> = (0..clients)
            .map(|k| {
                let (slow, preview) = (k < SLOW_CLIENTS, k == CLIENTS);
                tokio::spawn(client(format!("ws://{addr}/ws"), slow, preview, until))
            })
            .collect();
        let mut results = Vec::new();
        for task in tasks {
            results.push(task.await??);
        }
        Ok::<_, anyhow::Error>(results)
    })?;
    let cpu = (cpu_ns(pid)? - cpu_start) as f64 / wall_start.elapsed().as_nanos() as f64;
    let rss = rss
        .join()
        .map_err(|_| anyhow::anyhow!("the memory sampler panicked"))?;
    // The recorder's account, from an operator's StopRecording.
    let status = if record {
        runtime.block_on(recorder_account(&addr))?
    } else {
        (0, 0)
    };
    let _ = bridge.kill();
    let _ = bridge.wait();
    let expected = seconds as f64 * FRAME_RATE_HZ;
    // Every client sees the same sequence numbers: the most any received is
    // what the source produced (a set it skipped is missed by all).
    let preview = if with_preview { results.pop() } else { None };
    let produced = results.iter().map(|r| r.received).max().unwrap_or(0);
    println!(
        "source produced {produced} sets ({:.1} frames/s of {FRAME_RATE_HZ}); each client's share below is of those",
        produced as f64 / seconds as f64
    );
    for (k, mut result) in results.into_iter().enumerate() {
        let kind = if k < SLOW_CLIENTS { "slow" } else { "fast" };
        let share = result.received as f64 / produced.max(1) as f64;
        println!(
            "client {k} ({kind}): {:.1} frames/s, {:.2} % of the produced sets; latency p50 {:.1} ms, p99 {:.1} ms",
            result.received as f64 / seconds as f64,
            share * 100.0,
            percentile(&mut result.latencies_us, 0.5),
            percentile(&mut result.latencies_us, 0.99),
        );
    }
    if let Some(mut preview) = preview {
        println!(
            "slow-link client (4× JPEG previews q70 + targets): {:.1} sets/s, {:.0} kB per set \
             ({:.0} kB raw), latency p50 {:.1} ms, p99 {:.1} ms",
            preview.received as f64 / seconds as f64,
            preview.bytes as f64 / preview.received.max(1) as f64 / 1e3,
            3.0 * 1280.0 * 720.0 / 1e3,
            percentile(&mut preview.latencies_us, 0.5),
            percentile(&mut preview.latencies_us, 0.99),
        );
    }
    println!(
        "bridge CPU {:.0} % of one core; recorder{} wrote {} sets, lost {} ({expected:.0} slots in {seconds} s)",
        cpu * 100.0,
        if record { "" } else { " (off)" },
        status.0,
        status.1
    );
    report_rss(&rss, seconds);
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}

/// The memory curve, and its spread after the warm-up around its mean.
fn report_rss(samples: &[(f64, u64)], seconds: u64) {
    let curve: Vec<String> = samples
        .iter()
        .map(|(t, bytes)| format!("{t:.0} s {:.0} MB", *bytes as f64 / 1e6))
        .collect();
    println!(
        "bridge RSS every {} s: {}",
        RSS_INTERVAL.as_secs(),
        curve.join(", ")
    );
    let warm_up_s = (seconds as f64 / 6.0).max(10.0);
    let settled: Vec<f64> = samples
        .iter()
        .filter(|(t, _)| *t >= warm_up_s)
        .map(|&(_, bytes)| bytes as f64)
        .collect();
    if settled.len() >= 2 {
        let mean = settled.iter().sum::<f64>() / settled.len() as f64;
        let (low, high) = settled
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &v| (l.min(v), h.max(v)));
        println!(
            "after the {warm_up_s:.0} s warm-up: RSS {:.0} MB mean, {:+.1} % to {:+.1} % of it over {} samples",
            mean / 1e6,
            (low / mean - 1.0) * 100.0,
            (high / mean - 1.0) * 100.0,
            settled.len()
        );
    }
}
