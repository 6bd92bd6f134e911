//! A recording bridge killed outright (SIGKILL) keeps every frame set it
//! wrote more than a second before, readable as a capture.

use std::io::{BufRead as _, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bridge::recording::Capture;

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
    // No set missing in between, and every image reads.
    for (k, pair) in capture.frames.windows(2).enumerate() {
        assert_eq!(pair[1].sequence, pair[0].sequence + 1, "gap after set {k}");
    }
    for index in 0..capture.frames.len() {
        assert_eq!(capture.images(index)?.len(), 3);
    }
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}
