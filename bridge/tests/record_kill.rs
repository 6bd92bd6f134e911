//! A recording bridge killed outright (SIGKILL) keeps every frame set it
//! wrote more than a second before, readable as a capture, and replays.

use std::io::{BufRead as _, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bridge::SourceKind;
use bridge::recording::Capture;
use bridge::source::RunningSource;
use solver::wire::ServerMessage;

#[test]
fn a_recording_killed_with_sigkill_keeps_its_frames() -> anyhow::Result<()> {
    let scratch = std::env::temp_dir().join(format!("bodycap-record-kill-{}", std::process::id()));
    let (mut child, _, recordings) = recording_bridge(&scratch)?;
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs(2));
    let dir = recording_in(&recordings)?;
    // Everything on disk a second before the kill is kept (counted so,
    // rather than from the frame rate, which a busy machine does not keep).
    let promised = Capture::open(&dir)?.frames.len();
    std::thread::sleep(Duration::from_secs(1));
    let recorded_for = started.elapsed();
    child.kill()?; // SIGKILL on Unix: no chance to close anything.
    child.wait()?;
    let capture = Capture::open(&dir)?;
    println!(
        "killed after {:.1} s: {} frame sets kept ({} promised), {} torn lines skipped",
        recorded_for.as_secs_f64(),
        capture.frames.len(),
        promised,
        capture.skipped.len()
    );
    assert!(promised > 0, "nothing recorded in 2 s");
    assert!(
        capture.frames.len() >= promised,
        "{} < {promised}",
        capture.frames.len()
    );
    assert!(capture.skipped.len() <= 1, "only a last line can be torn");
    // Every set in order, none twice, and every image reads. The recorder's
    // queue holds more sets than this whole recording, so it loses none; a
    // gap in the numbers can only be slots the synthetic source skipped
    // when the machine held it back (it keeps to the clock, and its capture
    // times skip with its numbers).
    let period_us = 1e6 / 25.0;
    for (k, pair) in capture.frames.windows(2).enumerate() {
        assert!(
            pair[1].sequence > pair[0].sequence,
            "set {k} is {} and the next {}",
            pair[0].sequence,
            pair[1].sequence
        );
        let slots = (pair[1].sequence - pair[0].sequence) as f64;
        let elapsed_us = (pair[1].capture_time_us - pair[0].capture_time_us) as f64;
        assert!(
            (elapsed_us - slots * period_us).abs() < 0.5 * period_us,
            "sets {} and {}: {elapsed_us} µs apart",
            pair[0].sequence,
            pair[1].sequence
        );
    }
    for index in 0..capture.frames.len() {
        assert_eq!(capture.images(index)?.len(), 3);
    }
    // Replayed at its recorded speed, with its cameras' calibration.
    let replay = RunningSource::start(SourceKind::Replay(dir.clone()), 25.0)?;
    let ServerMessage::StreamInfo(info) = ServerMessage::decode(&replay.stream_info)? else {
        anyhow::bail!("no stream info");
    };
    assert_eq!(info.cameras.len(), 3);
    assert!(info.cameras[0].interior.principal_distance_px > 100.0);
    let mut frames = replay.frames.subscribe();
    let started = Instant::now();
    let mut last = None;
    for _ in 0..10 {
        let published = frames.blocking_recv()?;
        let ServerMessage::FrameSet(set) = ServerMessage::decode(&published.message)? else {
            anyhow::bail!("not a frame set");
        };
        assert_eq!(set.images.len(), 3);
        assert_eq!(set.images[0].image.width(), info.cameras[0].width_px);
        assert!(last.is_none_or(|l| set.sequence == l + 1));
        last = Some(set.sequence);
    }
    // Ten sets at 25 frames/s take a good part of 0.4 s.
    assert!(
        started.elapsed() >= Duration::from_millis(250),
        "{:?}",
        started.elapsed()
    );
    drop(replay);
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}

/// `bodycap serve` at 25 frames/s recording into `scratch/recordings`, once
/// it serves (it announces its address): the process, the address and the
/// recordings directory.
fn recording_bridge(
    scratch: &std::path::Path,
) -> anyhow::Result<(std::process::Child, String, std::path::PathBuf)> {
    let web = scratch.join("web");
    std::fs::create_dir_all(&web)?;
    std::fs::write(web.join("index.html"), "<!doctype html><title>test</title>")?;
    let recordings = scratch.join("recordings");
    let mut child = Command::new(env!("CARGO_BIN_EXE_bodycap"))
        .args([
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--fps",
            "25",
            "--record",
        ])
        .arg(&recordings)
        .arg("--web-dir")
        .arg(&web)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()?;
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow::anyhow!("no stdout"))?;
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line)?;
    let addr = line
        .split("http://")
        .nth(1)
        .and_then(|rest| rest.split('/').next())
        .ok_or_else(|| anyhow::anyhow!("no address in {line:?}"))?
        .to_owned();
    Ok((child, addr, recordings))
}

/// The recording under `recordings` (the first with a header).
fn recording_in(recordings: &std::path::Path) -> anyhow::Result<std::path::PathBuf> {
    std::fs::read_dir(recordings)?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.join("capture.json").is_file())
        .ok_or_else(|| anyhow::anyhow!("no recording in {}", recordings.display()))
}

/// Issue 24: SIGTERM ends a recording bridge within 2 s, even with
/// incomplete HTTP requests and a WebSocket client that never reads held
/// open, and the recording is closed cleanly (no torn line).
#[test]
fn sigterm_stops_a_busy_bridge_promptly_and_closes_its_recording() -> anyhow::Result<()> {
    use std::io::Write as _;
    let scratch = std::env::temp_dir().join(format!("bodycap-sigterm-{}", std::process::id()));
    let (mut child, addr, recordings) = recording_bridge(&scratch)?;
    let mut held = Vec::new();
    for _ in 0..10 {
        let mut stream = std::net::TcpStream::connect(&addr)?;
        stream.write_all(b"GET / HTTP/1.1\r\nHost: 127.0.0.1")?;
        held.push(stream);
    }
    // A WebSocket handshake, then never a read: its socket fills up.
    let mut silent = std::net::TcpStream::connect(&addr)?;
    write!(
        silent,
        "GET /ws HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"
    )?;
    held.push(silent);
    let dir = recording_in(&recordings)?;
    let deadline = Instant::now() + Duration::from_mins(1);
    while Capture::open(&dir)?.frames.len() < 10 {
        anyhow::ensure!(Instant::now() < deadline, "fewer than 10 sets in 60 s");
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()?;
    anyhow::ensure!(status.success(), "kill -TERM failed");
    let asked = Instant::now();
    let exit = loop {
        if let Some(exit) = child.try_wait()? {
            break exit;
        }
        if asked.elapsed() > Duration::from_secs(10) {
            child.kill()?;
            anyhow::bail!("still running 10 s after SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let took = asked.elapsed();
    println!("SIGTERM to exit: {:.0} ms", took.as_secs_f64() * 1e3);
    assert!(exit.success(), "{exit}");
    assert!(took < Duration::from_secs(2), "{took:?} after SIGTERM");
    let capture = Capture::open(&dir)?;
    assert!(capture.frames.len() >= 10 && capture.skipped.is_empty());
    drop(held);
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}
