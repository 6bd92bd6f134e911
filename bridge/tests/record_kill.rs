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
    // Serving (and recording) once the address is announced.
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow::anyhow!("no stdout"))?;
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line)?;
    anyhow::ensure!(line.contains("http://"), "unexpected first line {line:?}");
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs(3));
    let recorded_for = started.elapsed();
    child.kill()?; // SIGKILL on Unix: no chance to close anything.
    child.wait()?;
    let dir = std::fs::read_dir(&recordings)?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.join("capture.json").is_file())
        .ok_or_else(|| anyhow::anyhow!("no recording in {}", recordings.display()))?;
    let capture = Capture::open(&dir)?;
    // Everything written more than a second before the kill: 25 frames/s.
    let promised = ((recorded_for.as_secs_f64() - 1.0) * 25.0).floor() as usize;
    println!(
        "killed after {:.1} s: {} frame sets kept ({} promised), {} torn lines skipped",
        recorded_for.as_secs_f64(),
        capture.frames.len(),
        promised,
        capture.skipped.len()
    );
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
