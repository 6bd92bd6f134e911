//! Fuzz targets: every parser of bodycap fed mutations of our own files.
//!
//! Each target starts from seed files that bodycap itself writes (a
//! synthetic capture, a field wand calibration, a rig in each format, a BVH,
//! TRC, C3D, marker set, trajectories, images, wire messages) and applies a
//! generated list of [`Mutation`]s: bit flips, inserted, deleted and copied
//! runs, truncation, repeated or dropped lines, and numbers (text or binary
//! words) replaced by extremes (0, −1, 1e18, inf, NaN, the integer limits).
//! A parser passes when every input ends in a value or an error, never a
//! panic, within [`MAX_SECONDS_PER_INPUT`], and no single allocation exceeds
//! [`MAX_ALLOCATION_BYTES`] (checked by a watching allocator: a count taken
//! from a file without a bound shows as one huge request).
//!
//! `cargo test --test fuzz` runs each target for [`DEFAULT_SECONDS`] with
//! random generated inputs (bolero's test engine, on stable);
//! `cargo xtask fuzz --seconds N` runs each for N seconds
//! (`BOLERO_RANDOM_TEST_TIME_MS`). Where a run dies outright (an abort the
//! harness cannot catch), the input it was on is in
//! `target/fuzz/<target>.current`. With nightly, `cargo bolero test
//! --package bodycap-tests --test fuzz TARGET` runs the same targets
//! coverage-guided under libFuzzer.
#![allow(unsafe_code)] // The allocator that watches request sizes.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use bolero::generator::TypeGenerator;

/// The longest any one input may take, seconds (inputs are at most a few
/// hundred kilobytes).
const MAX_SECONDS_PER_INPUT: f64 = 2.0;
/// The largest single allocation an input may cause, bytes: an 8192 × 8192
/// image and then some; every count a file states is bounded well below.
const MAX_ALLOCATION_BYTES: usize = 256 << 20;
/// Each target's run under `cargo test`, seconds.
const DEFAULT_SECONDS: u64 = 3;

// ---------------------------------------------------------------- allocator

/// The system allocator, noting on each thread the largest request since
/// the last [`take_largest_allocation`].
struct Watching;

thread_local! {
    static LARGEST_REQUEST: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    let _ = LARGEST_REQUEST.try_with(|largest| {
        if size > largest.get() {
            largest.set(size);
        }
    });
}

fn take_largest_allocation() -> usize {
    LARGEST_REQUEST.try_with(|l| l.replace(0)).unwrap_or(0)
}

// SAFETY: every call is forwarded unchanged to `System`; `note` touches
// only a const-initialised thread-local cell and never allocates.
unsafe impl GlobalAlloc for Watching {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Watching = Watching;

// ---------------------------------------------------------------- mutations

/// A value that breaks assumptions.
#[derive(Clone, Copy, Debug, TypeGenerator)]
enum Extreme {
    Zero,
    One,
    MinusOne,
    /// `10^(n % 40)`.
    Huge(u8),
    /// `-10^(n % 40)`.
    NegativeHuge(u8),
    /// `10^-(n % 40)`.
    Tiny(u8),
    Infinity,
    NotANumber,
    U16Max,
    U32Max,
    U64Max,
    I32Min,
    Empty,
    Word,
}

impl Extreme {
    fn text(self) -> String {
        match self {
            Self::Zero => "0".into(),
            Self::One => "1".into(),
            Self::MinusOne => "-1".into(),
            Self::Huge(n) => format!("1e{}", n % 40),
            Self::NegativeHuge(n) => format!("-1e{}", n % 40),
            Self::Tiny(n) => format!("1e-{}", n % 40),
            Self::Infinity => "inf".into(),
            Self::NotANumber => "NaN".into(),
            Self::U16Max => "65535".into(),
            Self::U32Max => "4294967295".into(),
            Self::U64Max => "18446744073709551615".into(),
            Self::I32Min => "-2147483648".into(),
            Self::Empty => String::new(),
            Self::Word => "x".into(),
        }
    }

    /// As a little-endian binary word of `width` bytes (1, 2, 4 or 8).
    fn word(self, width: usize) -> Vec<u8> {
        let value: u64 = match self {
            Self::Zero | Self::Empty => 0,
            Self::One => 1,
            Self::MinusOne | Self::U64Max => u64::MAX,
            Self::Huge(n) => 1_u64 << (n % 64),
            Self::NegativeHuge(n) => (1_u64 << (n % 64)).wrapping_neg(),
            Self::Tiny(n) => u64::from(n),
            Self::Infinity => f32::INFINITY.to_bits().into(),
            Self::NotANumber => f32::NAN.to_bits().into(),
            Self::U16Max => u16::MAX.into(),
            Self::U32Max => u32::MAX.into(),
            Self::I32Min => 0x8000_0000,
            Self::Word => 0x7fff,
        };
        value.to_le_bytes()[..width].to_vec()
    }
}

/// One change to a seed; positions wrap around its length.
#[derive(Clone, Debug, TypeGenerator)]
enum Mutation {
    Flip {
        at: u32,
        mask: u8,
    },
    Insert {
        at: u32,
        byte: u8,
        count: u8,
    },
    Delete {
        at: u32,
        len: u16,
    },
    Copy {
        from: u32,
        len: u16,
        to: u32,
    },
    Truncate {
        at: u32,
    },
    /// The `nth` number of the text (digits, sign, point, exponent).
    Number {
        nth: u16,
        value: Extreme,
    },
    /// A binary word of 1, 2, 4 or 8 bytes at `at`.
    Word {
        at: u32,
        width: u8,
        value: Extreme,
    },
    /// The `nth` line repeated `times` (up to 255).
    RepeatLine {
        nth: u16,
        times: u8,
    },
    DropLine {
        nth: u16,
    },
}

/// A seed and what is done to it.
#[derive(Clone, Debug, TypeGenerator)]
struct Case {
    seed: u8,
    #[generator(bolero::produce::<Vec<Mutation>>().with().len(0..8_usize))]
    mutations: Vec<Mutation>,
}

fn wrap(at: u32, len: usize) -> usize {
    if len == 0 { 0 } else { at as usize % len }
}

/// The byte ranges of the numbers in `bytes` (ASCII).
fn numbers(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut found = Vec::new();
    let mut index = 0;
    while index < bytes.len() {
        if bytes[index].is_ascii_digit() {
            let mut start = index;
            if start > 0 && matches!(bytes[start - 1], b'-' | b'+') {
                start -= 1;
            }
            while index < bytes.len()
                && (bytes[index].is_ascii_digit() || matches!(bytes[index], b'.' | b'e' | b'E'))
            {
                index += 1;
            }
            found.push((start, index));
        } else {
            index += 1;
        }
    }
    found
}

/// The byte ranges of the lines in `bytes`, each with its end of line.
fn lines(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut found = Vec::new();
    let mut start = 0;
    for (index, &byte) in bytes.iter().enumerate() {
        if byte == b'\n' {
            found.push((start, index + 1));
            start = index + 1;
        }
    }
    if start < bytes.len() {
        found.push((start, bytes.len()));
    }
    found
}

/// The largest input made from `seed`: four times it and 64 KiB (repeated
/// lines would otherwise grow without bound).
fn size_cap(seed: &[u8]) -> usize {
    4 * seed.len() + (64 << 10)
}

fn mutate(seed: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut bytes = seed.to_vec();
    for mutation in mutations {
        bytes.truncate(size_cap(seed));
        let len = bytes.len();
        match *mutation {
            Mutation::Flip { at, mask } => {
                if len > 0 {
                    bytes[wrap(at, len)] ^= mask;
                }
            }
            Mutation::Insert { at, byte, count } => {
                let at = wrap(at, len + 1);
                bytes.splice(at..at, std::iter::repeat_n(byte, usize::from(count)));
            }
            Mutation::Delete { at, len: run } => {
                let at = wrap(at, len);
                let end = (at + usize::from(run)).min(len);
                bytes.drain(at..end);
            }
            Mutation::Copy { from, len: run, to } => {
                let from = wrap(from, len);
                let end = (from + usize::from(run)).min(len);
                let copied = bytes[from..end].to_vec();
                let to = wrap(to, len + 1);
                bytes.splice(to..to, copied);
            }
            Mutation::Truncate { at } => bytes.truncate(wrap(at, len + 1)),
            Mutation::Number { nth, value } => {
                let found = numbers(&bytes);
                if !found.is_empty() {
                    let (start, end) = found[usize::from(nth) % found.len()];
                    bytes.splice(start..end, value.text().into_bytes());
                }
            }
            Mutation::Word { at, width, value } => {
                let width = [1, 2, 4, 8][usize::from(width % 4)];
                if len >= width {
                    let at = wrap(at, len - width + 1);
                    bytes[at..at + width].copy_from_slice(&value.word(width));
                }
            }
            Mutation::RepeatLine { nth, times } => {
                let found = lines(&bytes);
                if !found.is_empty() {
                    let (start, end) = found[usize::from(nth) % found.len()];
                    let line = bytes[start..end].to_vec();
                    let repeated: Vec<u8> = line.repeat(usize::from(times));
                    bytes.splice(end..end, repeated);
                }
            }
            Mutation::DropLine { nth } => {
                let found = lines(&bytes);
                if !found.is_empty() {
                    let (start, end) = found[usize::from(nth) % found.len()];
                    bytes.drain(start..end);
                }
            }
        }
    }
    bytes.truncate(size_cap(seed));
    bytes
}

// ---------------------------------------------------------------- harness

/// Runs `parse` on mutations of `seeds` for the configured time; counts the
/// inputs and how many parsed, and prints them.
fn fuzz(
    name: &str,
    seeds: &[Vec<u8>],
    parse: impl Fn(usize, &[u8]) -> bool + std::panic::RefUnwindSafe,
) {
    assert!(!seeds.is_empty(), "{name}: no seeds");
    // Unchanged, every seed parses: mutations start from valid files.
    for (which, seed) in seeds.iter().enumerate() {
        assert!(parse(which, seed), "{name}: seed {which} does not parse");
    }
    let current_path = fuzz_dir().join(format!("{name}.current"));
    let current = std::fs::File::create(&current_path)
        .unwrap_or_else(|e| panic!("{}: {e}", current_path.display()));
    let (inputs, accepted) = (AtomicU64::new(0), AtomicU64::new(0));
    let slowest_us = AtomicU64::new(0);
    let started = Instant::now();
    bolero::check!()
        .with_type::<Case>()
        .with_test_time(Duration::from_secs(DEFAULT_SECONDS))
        .for_each(|case| {
            let which = usize::from(case.seed) % seeds.len();
            let input = mutate(&seeds[which], &case.mutations);
            // Left behind only if this input kills the process.
            let _ = current
                .set_len(0)
                .and_then(|()| std::os::unix::fs::FileExt::write_all_at(&current, &input, 0));
            take_largest_allocation();
            let began = Instant::now();
            let ok = parse(which, &input);
            let seconds = began.elapsed().as_secs_f64();
            let largest = take_largest_allocation();
            inputs.fetch_add(1, Ordering::Relaxed);
            slowest_us.fetch_max((seconds * 1e6) as u64, Ordering::Relaxed);
            if ok {
                accepted.fetch_add(1, Ordering::Relaxed);
            }
            assert!(
                seconds <= MAX_SECONDS_PER_INPUT,
                "{name}: an input of {} bytes took {seconds:.1} s",
                input.len()
            );
            assert!(
                largest <= MAX_ALLOCATION_BYTES,
                "{name}: an input of {} bytes allocated {largest} bytes at once",
                input.len()
            );
        });
    drop(current);
    let _ = std::fs::remove_file(&current_path);
    println!(
        "fuzz {name}: {} inputs in {:.1} s, {} parsed, the rest refused with an error; no panic; \
         slowest {:.1} ms (limit {MAX_SECONDS_PER_INPUT} s), no allocation over {} MiB",
        inputs.load(Ordering::Relaxed),
        started.elapsed().as_secs_f64(),
        accepted.load(Ordering::Relaxed),
        slowest_us.load(Ordering::Relaxed) as f64 / 1e3,
        MAX_ALLOCATION_BYTES >> 20
    );
}

fn fuzz_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/fuzz");
    let _ = std::fs::create_dir_all(&dir);
    dir
}

fn text(bytes: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(bytes)
}

// ---------------------------------------------------------------- seeds

/// The files bodycap writes, made once per run.
struct Seeds {
    capture_dir: PathBuf,
    field_dir: PathBuf,
    rig_json: Vec<u8>,
}

fn seeds() -> &'static Seeds {
    static SEEDS: OnceLock<Seeds> = OnceLock::new();
    SEEDS.get_or_init(|| {
        // Seeds of runs that have ended go first.
        for entry in std::fs::read_dir(fuzz_dir())
            .into_iter()
            .flatten()
            .flatten()
        {
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(pid) = name.strip_prefix("seeds-")
                && !Path::new("/proc").join(pid).exists()
            {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
        let base = fuzz_dir().join(format!("seeds-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let capture_dir = base.join("walk");
        let mut walk = bodycap_tests::bridge::synth_args(capture_dir.clone());
        walk.frames = 2;
        walk.width = 96;
        walk.height = 72;
        bridge::commands::synth::run(&walk).unwrap_or_else(|e| panic!("synth walk: {e:#}"));
        let field_dir = base.join("field");
        let mut field = bodycap_tests::bridge::synth_args(field_dir.clone());
        field.field_wand = true;
        field.frames = 12;
        bridge::commands::synth::run(&field).unwrap_or_else(|e| panic!("synth field: {e:#}"));
        let rig_json = read(&capture_dir.join("rig.json"));
        Seeds {
            capture_dir,
            field_dir,
            rig_json,
        }
    })
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("seed {}: {e}", path.display()))
}

fn rig() -> solver::rig::Rig {
    solver::rig::Rig::from_json(&text(&seeds().rig_json)).unwrap_or_else(|e| panic!("rig: {e}"))
}

/// A CMU BVH cut to its hierarchy and three frames.
fn bvh_seed() -> Vec<u8> {
    let full = read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("data/cmu/131_01.bvh"));
    let full = String::from_utf8_lossy(&full);
    let mut out = String::new();
    let mut frames_left = None;
    for line in full.lines() {
        match frames_left {
            Some(0) => break,
            Some(n) => frames_left = Some(n - 1),
            None if line.trim_start().starts_with("Frames:") => {
                out.push_str("Frames: 3\n");
                continue;
            }
            None if line.trim_start().starts_with("Frame Time:") => frames_left = Some(3),
            None => {}
        }
        out.push_str(line);
        out.push('\n');
    }
    out.into_bytes()
}

/// Markers of the standard set over three frames.
fn trajectories() -> solver::trc::MarkerTrajectories {
    let model = solver::body::BodyModel::standard();
    let set = solver::fit::markers::MarkerSet::standard(&model);
    let state = solver::fit::BodyState::standard(&model);
    let positions = set
        .positions(&model, &state)
        .unwrap_or_else(|e| panic!("the standard state: {e}"));
    solver::trc::MarkerTrajectories {
        data_rate_hz: 100.0,
        names: set.markers.iter().map(|m| m.name.clone()).collect(),
        frames: (0..3)
            .map(|f| {
                let markers = positions
                    .iter()
                    .enumerate()
                    .map(|(m, p)| (m != f).then_some(*p))
                    .collect();
                (f64::from(f as u32) / 100.0, markers)
            })
            .collect(),
    }
}

fn trc_seed() -> Vec<u8> {
    use std::fmt::Write as _;
    let trajectories = trajectories();
    let mut out = String::from("PathFileType\t4\t(X/Y/Z)\tseed.trc\n");
    out.push_str(
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n",
    );
    let _ = writeln!(
        out,
        "100\t100\t3\t{}\tmm\t100\t1\t3",
        trajectories.names.len()
    );
    out.push_str("Frame#\tTime");
    for name in &trajectories.names {
        let _ = write!(out, "\t{name}\t\t");
    }
    out.push_str("\n\t");
    for m in 1..=trajectories.names.len() {
        let _ = write!(out, "\tX{m}\tY{m}\tZ{m}");
    }
    out.push_str("\n\n");
    for (f, (time, markers)) in trajectories.frames.iter().enumerate() {
        let _ = write!(out, "{}\t{time}", f + 1);
        for marker in markers {
            match marker {
                Some(p) => {
                    let _ = write!(
                        out,
                        "\t{:.3}\t{:.3}\t{:.3}",
                        p.x * 1e3,
                        p.y * 1e3,
                        p.z * 1e3
                    );
                }
                None => out.push_str("\t\t\t"),
            }
        }
        out.push('\n');
    }
    out.into_bytes()
}

fn trajectories_json_seed() -> Vec<u8> {
    br#"{"format":"bodycap-trajectories","version":1,"frame_rate_hz":25.0,"frames":4,
"trajectories":[{"start_frame":0,"points_m":[[0.1,0.2,1.0],[0.11,0.2,1.0],null,[0.12,0.2,1.0]]},
{"start_frame":2,"points_m":[[0.5,0.3,0.9],[0.5,0.31,0.9]]}]}"#
        .to_vec()
}

fn wire_client_seeds() -> Vec<Vec<u8>> {
    use solver::wire::{ClientMessage, ImageDelivery, PlaybackCommand};
    [
        ClientMessage::Ping { nonce: 7 },
        ClientMessage::subscribe_all(5.0),
        ClientMessage::Subscribe {
            max_frame_rate_hz: 0.0,
            images: ImageDelivery::Preview {
                downscale: 4,
                jpeg_quality: 70,
            },
            targets: true,
        },
        ClientMessage::OpenRecording {
            name: "rec-1".into(),
        },
        ClientMessage::Playback(PlaybackCommand::Step(-3)),
        ClientMessage::Playback(PlaybackCommand::Seek(12)),
        ClientMessage::ChangeSource {
            recording: Some("rec-2".into()),
        },
        ClientMessage::ListRecordings,
    ]
    .iter()
    .map(ClientMessage::encode)
    .collect()
}

fn wire_server_seeds() -> Vec<Vec<u8>> {
    use solver::wire::{CameraImage, FrameSet, ServerMessage, StreamInfo};
    let rig = rig();
    let image = solver::image::GrayImage::from_pixels(6, 4, (0..24).collect())
        .unwrap_or_else(|e| panic!("{e}"));
    [
        ServerMessage::StreamInfo(StreamInfo {
            source: "synthetic".into(),
            frame_rate_hz: 25.0,
            started_unix_us: 1,
            cameras: rig.cameras,
        }),
        ServerMessage::FrameSet(FrameSet {
            sequence: 3,
            capture_time_us: 120_000,
            images: (0..3)
                .map(|camera_index| CameraImage {
                    camera_index,
                    image: image.clone(),
                })
                .collect(),
        }),
        ServerMessage::Pong { nonce: 9 },
    ]
    .iter()
    .filter_map(|m| m.encode().ok())
    .collect()
}

fn image_seeds() -> Vec<Vec<u8>> {
    let walk = &seeds().capture_dir;
    let png = read(&walk.join("cam1/000000.png"));
    let decoded = bridge::image_io::decode_gray8(&png, Path::new("seed.png"))
        .unwrap_or_else(|e| panic!("{e}"));
    let mut pgm = format!("P5\n{} {}\n255\n", decoded.width(), decoded.height()).into_bytes();
    pgm.extend_from_slice(decoded.pixels());
    let mut tiff = std::io::Cursor::new(Vec::new());
    let mut jpeg = std::io::Cursor::new(Vec::new());
    let luma =
        image::GrayImage::from_raw(decoded.width(), decoded.height(), decoded.pixels().to_vec())
            .unwrap_or_else(|| panic!("image size"));
    luma.write_to(&mut tiff, image::ImageFormat::Tiff)
        .unwrap_or_else(|e| panic!("{e}"));
    luma.write_to(&mut jpeg, image::ImageFormat::Jpeg)
        .unwrap_or_else(|e| panic!("{e}"));
    vec![png, pgm, tiff.into_inner(), jpeg.into_inner()]
}

// ---------------------------------------------------------------- targets

#[test]
fn wire_client_messages() {
    fuzz("wire-client", &wire_client_seeds(), |_, bytes| {
        solver::wire::ClientMessage::decode(bytes).is_ok()
    });
}

#[test]
fn wire_server_messages() {
    fuzz("wire-server", &wire_server_seeds(), |_, bytes| {
        solver::wire::ServerMessage::decode(bytes).is_ok()
    });
}

#[test]
fn rig_json() {
    fuzz("rig-json", &[seeds().rig_json.clone()], |_, bytes| {
        solver::rig::Rig::from_json(&text(bytes)).is_ok()
    });
}

#[test]
fn rig_toml() {
    let seed = solver::rig_formats::to_anipose_toml(&rig()).unwrap_or_else(|e| panic!("{e}"));
    fuzz("rig-toml", &[seed.into_bytes()], |_, bytes| {
        solver::rig_formats::from_anipose_toml(&text(bytes), 0.001).is_ok()
    });
}

#[test]
fn rig_opencv_json() {
    let seed = solver::rig_formats::to_opencv_json(&rig()).unwrap_or_else(|e| panic!("{e}"));
    fuzz("rig-opencv", &[seed.into_bytes()], |_, bytes| {
        solver::rig_formats::from_opencv_json(&text(bytes)).is_ok()
    });
}

#[test]
fn wand_and_tie_point_csv() {
    let field = &seeds().field_dir;
    let wand = read(&field.join("wandPts.csv"));
    let background = read(&field.join("bkgdPts.csv"));
    let profile = read(&field.join("profile.txt"));
    let seeds = [wand.clone(), background.clone(), profile.clone()];
    fuzz("wand-csv", &seeds, |which, bytes| {
        use solver::wand_files::{CsvOrigin, read_wand_input};
        let mutated = text(bytes);
        let (wand_text, background_text, profile_text) =
            (text(&wand), text(&background), text(&profile));
        // The mutated file in its place, the others as written.
        let read = match which {
            0 => read_wand_input(
                &mutated,
                Some(&background_text),
                Some(&profile_text),
                &[],
                CsvOrigin::BottomLeft,
            ),
            1 => read_wand_input(
                &wand_text,
                Some(&mutated),
                None,
                &[(2560, 1600); 4],
                CsvOrigin::BottomLeft,
            ),
            _ => read_wand_input(&wand_text, None, Some(&mutated), &[], CsvOrigin::TopLeft),
        };
        read.is_ok()
    });
}

#[test]
fn trc() {
    fuzz("trc", &[trc_seed()], |_, bytes| {
        solver::trc::read_trc(&text(bytes)).is_ok()
    });
}

#[test]
fn c3d() {
    let seed = solver::c3d::write_c3d(&trajectories()).unwrap_or_else(|e| panic!("{e}"));
    fuzz("c3d", &[seed], |_, bytes| {
        solver::c3d::read_c3d(bytes).is_ok()
    });
}

#[test]
fn bvh() {
    fuzz("bvh", &[bvh_seed()], |_, bytes| {
        solver::bvh::Motion::parse(&text(bytes), solver::bvh::CMU_METRES_PER_UNIT).is_ok()
    });
}

#[test]
fn marker_set() {
    let model = solver::body::BodyModel::standard();
    let seed = solver::fit::markers::MarkerSet::standard(&model).to_json(&model);
    fuzz("marker-set", &[seed.into_bytes()], |_, bytes| {
        solver::fit::markers::MarkerSet::from_json(&text(bytes), &model).is_ok()
    });
}

#[test]
fn reconstruction_trajectories() {
    fuzz("trajectories", &[trajectories_json_seed()], |_, bytes| {
        solver::formats::trajectories::TrajectoriesFile::from_json(&text(bytes)).is_ok()
    });
}

#[test]
fn openptv_targets() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/openptv_cavity/optv_targets");
    let seeds = vec![read(&dir.join("cam1.10001_targets"))];
    fuzz("openptv-targets", &seeds, |_, bytes| {
        solver::detect::read_openptv_targets(&text(bytes)).is_ok()
    });
}

/// The capture header and the frame index, each mutated in a copy of the
/// synthetic capture; the capture is opened and its first and last sets read.
#[test]
fn capture_metadata() {
    let walk = &seeds().capture_dir;
    let header = read(&walk.join("capture.json"));
    let index = read(&walk.join("frames.jsonl"));
    let scratch = fuzz_dir().join(format!("capture-{}", std::process::id()));
    let copy = scratch.join("capture");
    let _ = std::fs::remove_dir_all(&scratch);
    copy_dir(walk, &copy);
    // A file outside the capture, which no index may reach.
    std::fs::write(
        scratch.join("secret.png"),
        read(&walk.join("cam1/000000.png")),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let seeds = [header.clone(), index.clone()];
    fuzz("capture", &seeds, |which, bytes| {
        let (header_bytes, index_bytes) = if which == 0 {
            (bytes, index.as_slice())
        } else {
            (header.as_slice(), bytes)
        };
        let written = std::fs::write(copy.join("capture.json"), header_bytes)
            .and_then(|()| std::fs::write(copy.join("frames.jsonl"), index_bytes));
        if written.is_err() {
            return false;
        }
        match bridge::recording::Capture::open(&copy) {
            Ok(capture) => {
                for index in 0..capture.frames.len() {
                    if let Ok(images) = capture.images(index) {
                        assert_eq!(images.len(), capture.header.cameras.len());
                    }
                }
                capture.verify().is_ok()
            }
            Err(_) => false,
        }
    });
    let _ = std::fs::remove_dir_all(&scratch);
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap_or_else(|e| panic!("{e}"));
    for entry in std::fs::read_dir(from)
        .unwrap_or_else(|e| panic!("{e}"))
        .flatten()
    {
        let target = to.join(entry.file_name());
        if entry.path().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

/// A calibration's `report.json` (`solver::formats::calibration_report`).
#[test]
fn calibration_report() {
    use solver::formats::calibration_report::{
        CalibrationReportFile, CameraReportFile, FORMAT, VERSION,
    };
    let seed = CalibrationReportFile {
        format: FORMAT.into(),
        version: VERSION,
        initialisation: "relative orientation of left and right".into(),
        frames_used: 480,
        frames_skipped: 20,
        iterations: 6,
        termination: "Converged".into(),
        sigma0: 1.01,
        bar_mean_m: 0.5,
        bar_spread_m: 3e-4,
        cameras: vec![CameraReportFile {
            name: "left".into(),
            frames: 470,
            rms_px: 0.07,
            coverage: 0.62,
            rejected: 2,
            sigmas: [("rx".to_owned(), 1e-4), ("c".to_owned(), 0.3)].into(),
        }],
        rejected_observations: vec![17],
        dropped_bars: Vec::new(),
        warnings: vec!["weak coverage".into()],
    }
    .to_json()
    .unwrap_or_else(|e| panic!("{e}"));
    fuzz("calibration-report", &[seed.into_bytes()], |_, bytes| {
        CalibrationReportFile::parse(&text(bytes)).is_ok()
    });
}

#[test]
fn images() {
    fuzz("images", &image_seeds(), |_, bytes| {
        bridge::image_io::decode_gray8(bytes, Path::new("fuzzed")).is_ok()
    });
}

/// One file of each 2-D keypoint format: an OpenPose frame (`BODY_25`, two
/// people), MMPose's predictions (two frames of COCO-17), a multi-animal
/// DeepLabCut CSV, a MediaPipe frame.
fn keypoint_seeds() -> Vec<Vec<u8>> {
    let values = |count: usize, per: usize| -> Vec<String> {
        (0..count)
            .map(|k| {
                let (x, y) = (640.0 + 9.5 * k as f64, 180.0 + 27.25 * k as f64);
                match per {
                    3 => format!("{x:.3},{y:.3},{:.4}", 0.95 - 0.01 * k as f64),
                    _ => format!("[{x:.3},{y:.3}]"),
                }
            })
            .collect()
    };
    let openpose = format!(
        r#"{{"version":1.3,"people":[{{"person_id":[-1],"pose_keypoints_2d":[{}],"face_keypoints_2d":[]}},{{"person_id":[-1],"pose_keypoints_2d":[{}]}}]}}"#,
        values(25, 3).join(","),
        values(25, 3)
            .join(",")
            .replacen("640.000,180.000,0.9500", "0,0,0", 1)
    );
    let instance = format!(
        r#"{{"keypoints":[{}],"keypoint_scores":[{}],"bbox":[[600.0,150.0,820.0,650.0]],"bbox_score":0.98}}"#,
        values(17, 2).join(","),
        (0..17)
            .map(|k| format!("{:.3}", 0.9 - 0.01 * f64::from(k)))
            .collect::<Vec<_>>()
            .join(",")
    );
    let mmpose =
        format!(r#"[{{"instances":[{instance}]}},{{"instances":[{instance},{instance}]}}]"#);
    let mut dlc = String::from("scorer");
    let mut rows = [
        String::from("individuals"),
        String::from("bodyparts"),
        String::from("coords"),
    ];
    let mut data = [String::from("0"), String::from("1")];
    for individual in ["person1", "person2"] {
        for part in ["nose", "neck", "LeftShoulder"] {
            for coord in ["x", "y", "likelihood"] {
                dlc.push_str(",DLC_dlcrnetms5_pairsMar3shuffle1_50000");
                rows[0].push(',');
                rows[0].push_str(individual);
                rows[1].push(',');
                rows[1].push_str(part);
                rows[2].push(',');
                rows[2].push_str(coord);
                data[0].push_str(if coord == "likelihood" {
                    ",0.97"
                } else {
                    ",412.25"
                });
                // The second frame sees none of them.
                data[1].push(',');
            }
        }
    }
    for row in rows.iter().chain(&data) {
        dlc.push('\n');
        dlc.push_str(row);
    }
    dlc.push('\n');
    let landmarks: Vec<String> = (0..33)
        .map(|k| {
            format!(
                r#"{{"x":{:.5},"y":{:.5},"z":-0.1,"visibility":{:.4}}}"#,
                0.4 + 0.005 * f64::from(k),
                0.15 + 0.02 * f64::from(k),
                0.99 - 0.02 * f64::from(k)
            )
        })
        .collect();
    let mediapipe = format!(r#"{{"landmarks":[[{}]]}}"#, landmarks.join(","));
    [openpose, mmpose, dlc, mediapipe]
        .into_iter()
        .map(String::into_bytes)
        .collect()
}

#[test]
fn keypoints() {
    use solver::formats::keypoints::{
        read_deeplabcut_csv, read_mediapipe_json, read_mmpose_json, read_openpose_json,
    };
    fuzz("keypoints", &keypoint_seeds(), |which, bytes| {
        let text = text(bytes);
        match which {
            0 => read_openpose_json(&text, "fuzzed.json").is_ok(),
            1 => read_mmpose_json(&text, "fuzzed.json").is_ok(),
            2 => read_deeplabcut_csv(&text, "fuzzed.csv").is_ok(),
            _ => read_mediapipe_json(&text, "fuzzed.json", (1920, 1080)).is_ok(),
        }
    });
}
