//! C3D marker files — the binary format of Vicon, Qualisys, Motion Analysis
//! and most biomechanics labs — read through the `c3dio` crate: the `POINT`
//! group's labels, rate and units, and per frame every point's position.
//!
//! [`write_c3d`] writes them (millimetres, float data), for other tools.
//!
//! A point counts as missing where the format marks it so (a negative
//! residual word) or where it is exactly at the origin (how several
//! exporters write a gap). Positions come back in metres in the file's own
//! axes, as [`crate::trc::read_trc`] gives them; most C3D files are `z` up,
//! like this crate's world ([`MarkerTrajectories::to_world`] turns a `y`-up
//! file).

use nalgebra::Point3;
use thiserror::Error;

use crate::trc::MarkerTrajectories;

/// Why a C3D file could not be read.
#[derive(Debug, Error, PartialEq)]
pub enum C3dError {
    /// The parser refused the bytes.
    #[error("C3D: {0}")]
    Parse(String),
    /// Points in units other than mm, cm or m.
    #[error("C3D: POINT:UNITS {0:?}: expected mm, cm or m")]
    Units(String),
    /// No frame rate for the points.
    #[error("C3D: POINT:RATE {0} is not a positive frame rate")]
    Rate(f32),
    /// More markers or frames than one file of ours holds.
    #[error("C3D: {markers} markers and {frames} frames: at most 255 and 32767")]
    TooLarge {
        /// Markers.
        markers: usize,
        /// Frames.
        frames: usize,
    },
    /// Fewer labels than points.
    #[error("C3D: {points} points but {labels} POINT:LABELS")]
    Labels {
        /// Points per frame.
        points: usize,
        /// Labels given.
        labels: usize,
    },
}

/// Reads the marker trajectories of a C3D file's bytes.
///
/// # Errors
/// Bytes the parser refuses (not C3D, truncated), unknown units, no frame
/// rate, fewer labels than points.
pub fn read_c3d(bytes: &[u8]) -> Result<MarkerTrajectories, C3dError> {
    check_header(bytes)?;
    // The parser indexes into the bytes it is given; a file truncated in the
    // wrong place must be an error, not a panic of the caller (the header's
    // pointers it trusts are checked above, so this is a last resort).
    PANIC_IS_CAUGHT.with(|caught| caught.set(true));
    let parsed = std::panic::catch_unwind(|| {
        c3dio::C3d::from_bytes(bytes).map_err(|error| format!("{error:?}"))
    });
    PANIC_IS_CAUGHT.with(|caught| caught.set(false));
    let parsed = parsed
        .map_err(|_| C3dError::Parse("malformed file (the parser gave up)".into()))?
        .map_err(C3dError::Parse)?;
    let points = &parsed.points;
    let units: String = points
        .units
        .iter()
        .collect::<String>()
        .trim()
        .to_lowercase();
    let metres_per_unit = match units.as_str() {
        // The format's default when a writer leaves the units out.
        "mm" | "" => 1e-3,
        "cm" => 1e-2,
        "m" => 1.0,
        _ => return Err(C3dError::Units(units)),
    };
    if !(points.frame_rate > 0.0 && points.frame_rate.is_finite()) {
        return Err(C3dError::Rate(points.frame_rate));
    }
    let (frame_count, point_count) = (points.rows(), points.cols());
    if points.labels.len() < point_count {
        return Err(C3dError::Labels {
            points: point_count,
            labels: points.labels.len(),
        });
    }
    let data_rate_hz = f64::from(points.frame_rate);
    let frames = (0..frame_count)
        .map(|frame| {
            let markers = (0..point_count)
                .map(|column| {
                    let point = &points[(frame, column)];
                    let [x, y, z] = point.point.map(f64::from);
                    let seen = point.residual >= 0.0
                        && [x, y, z].iter().all(|v| v.is_finite())
                        && [x, y, z].iter().any(|&v| v != 0.0);
                    seen.then(|| Point3::new(x, y, z) * metres_per_unit)
                })
                .collect();
            (frame as f64 / data_rate_hz, markers)
        })
        .collect();
    Ok(MarkerTrajectories {
        data_rate_hz,
        names: points.labels[..point_count]
            .iter()
            .map(|label| label.trim().to_owned())
            .collect(),
        frames,
    })
}

std::thread_local! {
    static PANIC_IS_CAUGHT: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether this thread is inside the C3D parser, whose panics [`read_c3d`]
/// catches and returns as [`C3dError::Parse`]: a panic hook stays silent
/// then, since the caller reports the error in its own words.
#[must_use]
pub fn panic_is_caught() -> bool {
    PANIC_IS_CAUGHT.with(std::cell::Cell::get)
}

/// A C3D block, bytes.
const BLOCK_BYTES: usize = 512;
/// The parameter section's processor byte for big-endian (MIPS) files.
const PROCESSOR_MIPS: u8 = 86;

/// The header's pointers and counts that the parser trusts: the parameter
/// section's block (byte 1), the data section's block (word 9) after it and
/// inside the file, and analog samples per frame (word 10) where there are
/// analog measurements (word 3). Words are 16-bit, in the byte order of the
/// parameter section's processor byte.
fn check_header(bytes: &[u8]) -> Result<(), C3dError> {
    let bad = |reason: String| Err(C3dError::Parse(reason));
    if bytes.len() < BLOCK_BYTES {
        return bad(format!(
            "{} bytes, shorter than the 512-byte header",
            bytes.len()
        ));
    }
    let parameter_block = usize::from(bytes[0]);
    let parameter_start = parameter_block.saturating_sub(1) * BLOCK_BYTES;
    if parameter_block < 2 || bytes.len() < parameter_start + 4 {
        return bad(format!(
            "the parameter section's block {parameter_block} is not after the header and inside the file"
        ));
    }
    let big_endian = bytes[parameter_start + 3] == PROCESSOR_MIPS;
    let word = |n: usize| {
        let pair = [bytes[2 * (n - 1)], bytes[2 * n - 1]];
        usize::from(if big_endian {
            u16::from_be_bytes(pair)
        } else {
            u16::from_le_bytes(pair)
        })
    };
    let data_block = word(9);
    if data_block <= parameter_block || (data_block - 1) * BLOCK_BYTES > bytes.len() {
        return bad(format!(
            "the data section's block {data_block} is not after the parameters (block {parameter_block}) and inside the file ({} blocks)",
            bytes.len().div_ceil(BLOCK_BYTES)
        ));
    }
    if word(3) > 0 && word(10) == 0 {
        return bad(format!(
            "{} analog measurements per frame but 0 analog samples per frame",
            word(3)
        ));
    }
    Ok(())
}

/// Marker trajectories as a C3D file: positions in millimetres (the
/// format's usual unit), in the trajectories' axes, float data, a missing
/// marker marked by a negative residual word.
///
/// # Errors
/// More than 255 markers or 32 767 frames (the sizes one `POINT` group
/// holds).
pub fn write_c3d(trajectories: &MarkerTrajectories) -> Result<Vec<u8>, C3dError> {
    let (markers, frame_count) = (trajectories.names.len(), trajectories.frames.len());
    if markers > 255 || frame_count > 32_767 {
        return Err(C3dError::TooLarge {
            markers,
            frames: frame_count,
        });
    }
    let labels: Vec<&str> = trajectories.names.iter().map(String::as_str).collect();
    let frames: Vec<Vec<Option<[f32; 3]>>> = trajectories
        .frames
        .iter()
        .map(|(_, markers)| {
            markers
                .iter()
                .map(|p| p.map(|p| [p.x, p.y, p.z].map(|v| (v * 1e3) as f32)))
                .collect()
        })
        .collect();
    Ok(c3d_bytes(
        &labels,
        "mm",
        trajectories.data_rate_hz as f32,
        &frames,
    ))
}

/// A C3D file (Intel byte order, float data) of `frames` (per frame, per
/// label, a position in `units` or `None`), written after the format's
/// specification: a header block, one `POINT` group, the point data.
fn c3d_bytes(
    labels: &[&str],
    units: &str,
    rate_hz: f32,
    frames: &[Vec<Option<[f32; 3]>>],
) -> Vec<u8> {
    fn push_record(out: &mut Vec<u8>, name: &str, group_id: i8, body: &[u8]) {
        out.push(name.len() as u8);
        out.push(group_id as u8);
        out.extend_from_slice(name.as_bytes());
        // Offset from this word to the next record.
        out.extend_from_slice(&((body.len() + 2 + 1) as i16).to_le_bytes());
        out.extend_from_slice(body);
        out.push(0); // no description
    }
    fn parameter(element: i8, dimensions: &[u8], data: &[u8]) -> Vec<u8> {
        let mut body = vec![element as u8, dimensions.len() as u8];
        body.extend_from_slice(dimensions);
        body.extend_from_slice(data);
        body
    }
    let points = labels.len();
    let width = labels.iter().map(|l| l.len()).max().unwrap_or(1).max(1);
    let mut records = Vec::new();
    push_record(&mut records, "POINT", -1, &[]);
    let used = parameter(2, &[], &(points as i16).to_le_bytes());
    push_record(&mut records, "USED", 1, &used);
    let scale = parameter(4, &[], &(-1.0_f32).to_le_bytes());
    push_record(&mut records, "SCALE", 1, &scale);
    let rate = parameter(4, &[], &rate_hz.to_le_bytes());
    push_record(&mut records, "RATE", 1, &rate);
    let frame_count = parameter(2, &[], &(frames.len() as i16).to_le_bytes());
    push_record(&mut records, "FRAMES", 1, &frame_count);
    let mut unit_bytes = units.as_bytes().to_vec();
    unit_bytes.resize(4, b' ');
    let units_record = parameter(-1, &[4], &unit_bytes);
    push_record(&mut records, "UNITS", 1, &units_record);
    let mut label_bytes = Vec::new();
    for label in labels {
        let mut bytes = label.as_bytes().to_vec();
        bytes.resize(width, b' ');
        label_bytes.extend_from_slice(&bytes);
    }
    let labels_record = parameter(-1, &[width as u8, points as u8], &label_bytes);
    push_record(&mut records, "LABELS", 1, &labels_record);
    let descriptions = parameter(-1, &[1, points as u8], &vec![b' '; points]);
    push_record(&mut records, "DESCRIPTIONS", 1, &descriptions);
    // DATA_START closes the section: its offset to the next record is 0.
    let parameter_blocks = (4 + records.len() + 64).div_ceil(512);
    let data_start_block = 2 + parameter_blocks;
    let start = parameter(2, &[], &(data_start_block as i16).to_le_bytes());
    let offset_at = records.len() + 2 + "DATA_START".len();
    push_record(&mut records, "DATA_START", 1, &start);
    records[offset_at..offset_at + 2].copy_from_slice(&0_i16.to_le_bytes());
    let mut out = vec![0_u8; 512];
    out[0] = 2;
    out[1] = 0x50;
    out[2..4].copy_from_slice(&(points as u16).to_le_bytes());
    out[6..8].copy_from_slice(&1_u16.to_le_bytes());
    out[8..10].copy_from_slice(&(frames.len() as u16).to_le_bytes());
    out[12..16].copy_from_slice(&(-1.0_f32).to_le_bytes());
    out[16..18].copy_from_slice(&(data_start_block as u16).to_le_bytes());
    out[20..24].copy_from_slice(&rate_hz.to_le_bytes());
    let mut parameters = vec![1, 0x50, parameter_blocks as u8, 84];
    parameters.extend_from_slice(&records);
    parameters.resize(512 * parameter_blocks, 0);
    out.extend_from_slice(&parameters);
    for frame in frames {
        for point in frame {
            let (xyz, residual) = point.map_or(([0.0; 3], -1.0_f32), |p| (p, 0.0));
            for value in xyz {
                out.extend_from_slice(&value.to_le_bytes());
            }
            out.extend_from_slice(&residual.to_le_bytes());
        }
    }
    out.resize(out.len().div_ceil(512) * 512, 0);
    out
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    /// Issue 24, finding 5: header pointers the parser would trust (a
    /// data-start word of 0 or 1, analog measurements without samples per
    /// frame, a truncated file) are errors before the parser runs — no
    /// panic, no backtrace.
    #[test]
    fn header_pointers_are_checked_before_parsing() {
        let trajectories = MarkerTrajectories {
            data_rate_hz: 100.0,
            names: vec!["a".into(), "b".into()],
            frames: (0..10)
                .map(|k| {
                    (
                        f64::from(k) / 100.0,
                        vec![Some(Point3::new(1.0, 2.0, 3.0)), None],
                    )
                })
                .collect(),
        };
        let bytes = write_c3d(&trajectories).expect("writes");
        assert!(read_c3d(&bytes).is_ok());
        let with_word = |word: usize, value: u16| {
            let mut b = bytes.clone();
            b[2 * (word - 1)..2 * word].copy_from_slice(&value.to_le_bytes());
            b
        };
        for (word, value) in [(9, 0), (9, 1), (9, 2), (9, 60_000), (3, 5)] {
            let error = read_c3d(&with_word(word, value)).expect_err("refused");
            assert!(
                !error.to_string().contains("gave up"),
                "word {word} = {value} reached the parser: {error}"
            );
        }
        let mut no_parameters = bytes.clone();
        no_parameters[0] = 1;
        assert!(read_c3d(&no_parameters).is_err());
        assert!(read_c3d(&bytes[..300]).is_err());
        assert!(read_c3d(&[]).is_err());
    }

    #[test]
    fn a_written_file_reads_back_in_metres_with_its_gaps() {
        let frames = vec![
            vec![Some([100.0, 20.0, 1000.0]), Some([-5.0, 0.5, 900.0])],
            vec![Some([101.0, 21.0, 1001.0]), None],
            vec![Some([102.0, 22.0, 1002.0]), Some([0.0, 0.0, 0.0])],
        ];
        let bytes = c3d_bytes(&["LASI", "RTOE"], "mm", 120.0, &frames);
        let read = read_c3d(&bytes).expect("reads");
        assert_eq!(read.names, ["LASI", "RTOE"]);
        assert!((read.data_rate_hz - 120.0).abs() < 1e-9);
        assert_eq!(read.frames.len(), 3);
        let first = read.frames[0].1[0].expect("seen");
        assert!((first - Point3::new(0.1, 0.02, 1.0)).norm() < 1e-6);
        assert!((read.frames[2].0 - 2.0 / 120.0).abs() < 1e-12);
        assert!(read.frames[1].1[1].is_none(), "negative residual: missing");
        assert!(read.frames[2].1[1].is_none(), "at the origin: missing");
    }

    #[test]
    fn bad_files_are_errors() {
        assert!(matches!(
            read_c3d(b"not a c3d file"),
            Err(C3dError::Parse(_))
        ));
        let bytes = c3d_bytes(&["A"], "mm", 100.0, &[vec![Some([1.0, 2.0, 3.0])]]);
        for cut in [10, 600, bytes.len() - 1] {
            assert!(read_c3d(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        let inches = c3d_bytes(&["A"], "in", 100.0, &[vec![Some([1.0, 2.0, 3.0])]]);
        assert_eq!(read_c3d(&inches), Err(C3dError::Units("in".into())));
        let no_rate = c3d_bytes(&["A"], "mm", 0.0, &[vec![Some([1.0, 2.0, 3.0])]]);
        assert_eq!(read_c3d(&no_rate), Err(C3dError::Rate(0.0)));
    }
}
