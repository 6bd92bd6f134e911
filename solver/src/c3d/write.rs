//! The writer: Intel byte order, float data, millimetres.

use super::format::{BLOCK_BYTES, C3dError, ENTRIES_PER_PARAMETER, KEY, Processor};
use crate::trc::MarkerTrajectories;

/// The parameter section's block count is one byte.
const MAX_PARAMETER_BLOCKS: usize = 255;
/// Many readers take a record's offset word as `i16`: records stay shorter.
const MAX_RECORD_BYTES: usize = i16::MAX as usize;
/// A label list's width is one `u8` dimension.
const MAX_LABEL_BYTES: usize = 255;
/// Header word 150's value where events have 4-character labels.
const EVENT_LABELS_KEY: u16 = 12_345;
/// Millimetres per metre: the file's unit.
const MM_PER_M: f64 = 1e3;

/// The parameter groups written, with their ids.
#[derive(Clone, Copy)]
#[repr(i8)]
enum Group {
    Point = 1,
    Analog = 2,
    Trial = 3,
    ForcePlatform = 4,
}

impl Group {
    fn name(self) -> &'static str {
        match self {
            Self::Point => "POINT",
            Self::Analog => "ANALOG",
            Self::Trial => "TRIAL",
            Self::ForcePlatform => "FORCE_PLATFORM",
        }
    }
}

/// Parameter records, Intel byte order, each followed by an empty
/// description.
#[derive(Default)]
struct Records {
    bytes: Vec<u8>,
    /// Where the last record's offset word is, to end the section there.
    last_offset_at: usize,
}

impl Records {
    fn record(&mut self, name: &str, id: i8, body: &[u8]) {
        self.bytes.push(name.len() as u8);
        self.bytes.push(id as u8);
        self.bytes.extend_from_slice(name.as_bytes());
        self.last_offset_at = self.bytes.len();
        // From this word to the next record: itself, the body, the
        // description's length byte.
        let offset = (2 + body.len() + 1) as u16;
        self.bytes.extend_from_slice(&offset.to_le_bytes());
        self.bytes.extend_from_slice(body);
        self.bytes.push(0);
    }

    fn group(&mut self, group: Group) {
        self.record(group.name(), -(group as i8), &[]);
    }

    fn parameter(&mut self, group: Group, name: &str, kind: i8, dimensions: &[u8], data: &[u8]) {
        let mut body = vec![kind as u8, dimensions.len() as u8];
        body.extend_from_slice(dimensions);
        body.extend_from_slice(data);
        self.record(name, group as i8, &body);
    }

    fn int(&mut self, group: Group, name: &str, value: u16) {
        self.parameter(group, name, 2, &[], &value.to_le_bytes());
    }

    fn ints(&mut self, group: Group, name: &str, values: &[u16]) {
        let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.parameter(group, name, 2, &[values.len() as u8], &data);
    }

    fn float(&mut self, group: Group, name: &str, value: f32) {
        self.parameter(group, name, 4, &[], &value.to_le_bytes());
    }

    fn text(&mut self, group: Group, name: &str, value: &str) {
        self.parameter(group, name, -1, &[value.len() as u8], value.as_bytes());
    }

    /// `NAME`, `NAME2`, `NAME3`, …: lists of `width`-byte entries, space
    /// padded, each list within a record's size and 255 entries.
    fn lists(&mut self, group: Group, name: &str, width: usize, entries: &[&str]) {
        let per_list = ENTRIES_PER_PARAMETER.min((MAX_RECORD_BYTES - 64) / width);
        for (n, chunk) in entries.chunks(per_list).enumerate() {
            let mut data = Vec::with_capacity(width * chunk.len());
            for entry in chunk {
                let start = data.len();
                data.extend_from_slice(entry.as_bytes());
                data.resize(start + width, b' ');
            }
            let name = if n == 0 {
                name.to_owned()
            } else {
                format!("{name}{}", n + 1)
            };
            self.parameter(group, &name, -1, &[width as u8, chunk.len() as u8], &data);
        }
    }

    /// The section: its 4 bytes, the records (the last one's offset 0,
    /// zeros after), whole blocks.
    fn section(mut self) -> Vec<u8> {
        if let Some(word) = self
            .bytes
            .get_mut(self.last_offset_at..self.last_offset_at + 2)
        {
            word.copy_from_slice(&[0, 0]);
        }
        let blocks = section_blocks(self.bytes.len());
        let mut out = vec![
            1,
            KEY,
            blocks.min(MAX_PARAMETER_BLOCKS) as u8,
            Processor::Intel as u8,
        ];
        out.extend_from_slice(&self.bytes);
        out.resize(blocks * BLOCK_BYTES, 0);
        out
    }
}

/// Blocks for a parameter section of `record_bytes` (after its 4 bytes),
/// with room for a reader's look at the 2 bytes past the last record.
fn section_blocks(record_bytes: usize) -> usize {
    (4 + record_bytes + 2).div_ceil(BLOCK_BYTES)
}

/// The parameters a reader looks for, with the data section at
/// `data_block`.
fn records(labels: &[&str], width: usize, frames: usize, rate_hz: f32, data_block: u16) -> Records {
    let mut r = Records::default();
    r.group(Group::Point);
    // Counts past `i16::MAX` as their unsigned bits, as Vicon writes them.
    r.int(Group::Point, "USED", labels.len() as u16);
    r.float(Group::Point, "SCALE", -1.0);
    r.float(Group::Point, "RATE", rate_hz);
    r.int(Group::Point, "DATA_START", data_block);
    match u16::try_from(frames) {
        Ok(frames) => r.int(Group::Point, "FRAMES", frames),
        // Vicon's way past 16 bits.
        Err(_) => r.float(Group::Point, "FRAMES", frames as f32),
    }
    r.text(Group::Point, "UNITS", "mm");
    r.lists(Group::Point, "LABELS", width, labels);
    r.lists(Group::Point, "DESCRIPTIONS", 1, &vec![""; labels.len()]);
    r.group(Group::Analog);
    r.int(Group::Analog, "USED", 0);
    r.float(Group::Analog, "RATE", rate_hz);
    r.group(Group::ForcePlatform);
    r.int(Group::ForcePlatform, "USED", 0);
    r.group(Group::Trial);
    // 32-bit frame numbers as (low, high) words.
    let last = frames as u32;
    r.ints(Group::Trial, "ACTUAL_START_FIELD", &[1, 0]);
    r.ints(
        Group::Trial,
        "ACTUAL_END_FIELD",
        &[(last & 0xffff) as u16, (last >> 16) as u16],
    );
    r.float(Group::Trial, "CAMERA_RATE", rate_hz);
    r
}

/// Marker trajectories as a C3D file: Intel byte order, float data, in
/// millimetres in the trajectories' axes; a missing marker (or one not
/// finite) has a residual of −1. Past 255 markers the labels continue in
/// `POINT:LABELS2`, …; past 65 535 frames the count is in
/// `TRIAL:ACTUAL_END_FIELD` (and a float `POINT:FRAMES`).
///
/// # Errors
/// More than 65 535 markers, more frames than 32 bits count, a label over
/// 255 bytes or labels that overflow the parameter section (255 blocks),
/// or a frame rate that is not positive.
pub fn write_c3d(trajectories: &MarkerTrajectories) -> Result<Vec<u8>, C3dError> {
    let labels: Vec<&str> = trajectories.names.iter().map(String::as_str).collect();
    let points = labels.len();
    let frames = trajectories.frames.len();
    let Ok(header_points) = u16::try_from(points) else {
        return Err(C3dError::TooManyMarkers(points));
    };
    if u32::try_from(frames).is_err() {
        return Err(C3dError::TooManyFrames(frames));
    }
    if let Some(label) = labels.iter().find(|l| l.len() > MAX_LABEL_BYTES) {
        return Err(C3dError::LabelTooLong {
            label: (*label).to_owned(),
            bytes: label.len(),
        });
    }
    let rate_hz = trajectories.data_rate_hz as f32;
    if !(rate_hz > 0.0 && rate_hz.is_finite()) {
        return Err(C3dError::Rate(rate_hz));
    }
    let width = labels.iter().map(|l| l.len()).max().unwrap_or(1).max(1);
    // Records are the same size whatever DATA_START says: measure, then
    // write with the real block.
    let blocks = section_blocks(records(&labels, width, frames, rate_hz, 0).bytes.len());
    if blocks > MAX_PARAMETER_BLOCKS {
        return Err(C3dError::ParametersTooLarge {
            markers: points,
            blocks,
        });
    }
    // The header, then the parameters from block 2.
    let data_block = (2 + blocks) as u16;
    let parameters = records(&labels, width, frames, rate_hz, data_block).section();

    let mut header = [0_u16; 256];
    let mut words = |n: usize, values: &[u16]| {
        for (k, &value) in values.iter().enumerate() {
            if let Some(word) = header.get_mut(n - 1 + k) {
                *word = value;
            }
        }
    };
    let float_words = |value: f32| {
        let [a, b, c, d] = value.to_le_bytes();
        [u16::from_le_bytes([a, b]), u16::from_le_bytes([c, d])]
    };
    words(1, &[u16::from_le_bytes([2, KEY])]);
    words(2, &[header_points]);
    // Points from frame 1 to the last (saturated past 16 bits); no analog
    // values, one analog sample per frame (ANALOG:RATE is the frame rate).
    words(4, &[1, u16::try_from(frames).unwrap_or(u16::MAX)]);
    words(7, &float_words(-1.0));
    words(9, &[data_block]);
    words(10, &[1]);
    words(11, &float_words(rate_hz));
    words(150, &[EVENT_LABELS_KEY]);

    let data_bytes = frames.saturating_mul(points).saturating_mul(16);
    let mut out = Vec::with_capacity(
        (BLOCK_BYTES + parameters.len()).saturating_add(data_bytes.min(isize::MAX as usize / 2)),
    );
    out.extend(header.iter().flat_map(|w| w.to_le_bytes()));
    out.extend_from_slice(&parameters);
    for (_, markers) in &trajectories.frames {
        for m in 0..points {
            let xyz = markers
                .get(m)
                .copied()
                .flatten()
                .map(|p| [p.x, p.y, p.z].map(|v| (v * MM_PER_M) as f32))
                .filter(|xyz| xyz.iter().all(|v| v.is_finite()));
            let (xyz, residual) = xyz.map_or(([0.0; 3], -1.0_f32), |xyz| (xyz, 0.0));
            for value in xyz.into_iter().chain([residual]) {
                out.extend_from_slice(&value.to_le_bytes());
            }
        }
    }
    out.resize(out.len().div_ceil(BLOCK_BYTES) * BLOCK_BYTES, 0);
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use nalgebra::Point3;

    use super::*;
    use crate::c3d::read_c3d;

    fn trajectories(markers: usize, frames: usize) -> MarkerTrajectories {
        MarkerTrajectories {
            data_rate_hz: 120.0,
            names: (0..markers).map(|m| format!("M{m}")).collect(),
            frames: (0..frames)
                .map(|f| {
                    let markers = (0..markers)
                        .map(|m| {
                            ((f + m) % 7 != 0).then(|| {
                                Point3::new(m as f64 * 0.01, f as f64 * 0.001, 1.0 + 0.5e-3)
                            })
                        })
                        .collect();
                    (f as f64 / 120.0, markers)
                })
                .collect(),
        }
    }

    #[test]
    fn a_written_file_reads_back_in_metres_with_its_gaps() {
        let written = trajectories(3, 10);
        let read = read_c3d(&write_c3d(&written).expect("writes")).expect("reads");
        assert_eq!(read.names, written.names);
        assert!((read.data_rate_hz - 120.0).abs() < 1e-9);
        assert_eq!(read.frames.len(), 10);
        for ((t_read, read), (t, written)) in read.frames.iter().zip(&written.frames) {
            assert!((t_read - t).abs() < 1e-12);
            for (r, w) in read.iter().zip(written) {
                match (r, w) {
                    (Some(r), Some(w)) => assert!((r - w).norm() < 1e-6),
                    (None, None) => {}
                    _ => panic!("{r:?} read for {w:?}"),
                }
            }
        }
    }

    #[test]
    fn what_a_file_cannot_hold_is_an_error() {
        assert_eq!(
            write_c3d(&trajectories(70_000, 0)),
            Err(C3dError::TooManyMarkers(70_000))
        );
        let mut long = trajectories(1, 1);
        long.names[0] = "x".repeat(300);
        assert!(matches!(
            write_c3d(&long),
            Err(C3dError::LabelTooLong { bytes: 300, .. })
        ));
        let mut many = trajectories(20_000, 0);
        for name in &mut many.names {
            *name = format!("{name:>12}");
        }
        assert!(matches!(
            write_c3d(&many),
            Err(C3dError::ParametersTooLarge { .. })
        ));
        let mut no_rate = trajectories(1, 1);
        no_rate.data_rate_hz = 0.0;
        assert_eq!(write_c3d(&no_rate), Err(C3dError::Rate(0.0)));
    }
}
