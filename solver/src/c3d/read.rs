//! The reader: header, parameter records, point data (see the module
//! documentation for the layout).

use nalgebra::Point3;

use super::format::{BLOCK_BYTES, C3dError, Processor};
use crate::trc::MarkerTrajectories;

/// The header's frame words are 16-bit: a last frame of 65 535 may stand
/// for more.
const HEADER_FRAMES_SATURATED: u16 = u16::MAX;

/// A file's bytes with their number format; every read is checked and
/// gives `None` past the end.
#[derive(Clone, Copy)]
struct Bytes<'a> {
    bytes: &'a [u8],
    processor: Processor,
}

impl Bytes<'_> {
    fn u8(&self, at: usize) -> Option<u8> {
        self.bytes.get(at).copied()
    }

    fn array<const N: usize>(&self, at: usize) -> Option<[u8; N]> {
        self.bytes.get(at..at.checked_add(N)?)?.try_into().ok()
    }

    fn u16(&self, at: usize) -> Option<u16> {
        let pair = self.array(at)?;
        Some(match self.processor {
            Processor::Mips => u16::from_be_bytes(pair),
            Processor::Intel | Processor::Dec => u16::from_le_bytes(pair),
        })
    }

    fn i16(&self, at: usize) -> Option<i16> {
        self.u16(at).map(|word| word as i16)
    }

    fn f32(&self, at: usize) -> Option<f32> {
        let quad = self.array(at)?;
        Some(match self.processor {
            Processor::Intel => f32::from_le_bytes(quad),
            Processor::Mips => f32::from_be_bytes(quad),
            Processor::Dec => vax_f_float(quad),
        })
    }

    /// Header word `n` (1-based), as the specification numbers them.
    fn word(&self, n: usize) -> Option<u16> {
        self.u16(2 * n.checked_sub(1)?)
    }

    /// The float in header words `n` and `n + 1`.
    fn word_f32(&self, n: usize) -> Option<f32> {
        self.f32(2 * n.checked_sub(1)?)
    }
}

/// A VAX F-float as stored by DEC processors: the first 16-bit word (little
/// endian) holds the sign, an excess-128 exponent and the fraction's top 7
/// bits, the second its low 16; the value is `0.1f × 2^(e − 128)` with a
/// hidden leading bit. That is IEEE's bit layout with the words swapped and
/// an exponent bias 2 higher: a quarter of the IEEE value.
pub(super) fn vax_f_float(bytes: [u8; 4]) -> f32 {
    let [b0, b1, b2, b3] = bytes;
    let bits = u32::from_le_bytes([b2, b3, b0, b1]);
    let exponent = (bits >> 23) & 0xff;
    let negative = bits >> 31 == 1;
    if exponent == 0 {
        // Zero, or with the sign set the VAX's "reserved operand".
        return if negative { f32::NAN } else { 0.0 };
    }
    let mantissa = 1.0 + f64::from(bits & 0x7f_ffff) / f64::from(1_u32 << 23);
    // Exact in f64 for every exponent; the smallest become f32 subnormals.
    let magnitude = mantissa * 2_f64.powi(exponent as i32 - 129);
    (if negative { -magnitude } else { magnitude }) as f32
}

/// A parameter's type and data.
#[derive(Debug)]
struct Value<'a> {
    /// `−1` char, `1` byte, `2` `i16`, `4` float.
    kind: i8,
    dimensions: Vec<usize>,
    data: &'a [u8],
}

/// One parameter record: its group's id, its name (trimmed, upper case)
/// and its value, or why the value could not be read (kept rather than
/// refused: a broken parameter the reader does not need is no error).
#[derive(Debug)]
struct Parameter<'a> {
    group: u8,
    name: String,
    value: Result<Value<'a>, String>,
}

/// The parameter section: group names by id, and the parameters.
#[derive(Debug)]
struct Parameters<'a> {
    groups: Vec<(u8, String)>,
    entries: Vec<Parameter<'a>>,
    processor: Processor,
}

/// A record's name: writers use odd characters and pad with spaces or NULs.
fn record_name(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes)
        .trim_matches(|c: char| c.is_whitespace() || c == '\0')
        .to_uppercase()
}

impl<'a> Parameters<'a> {
    /// The records from `start` (past the section's 4 bytes) up to `end`.
    /// A record ends the section where its name's length is 0, its offset
    /// is 0 or it runs past `end`; the block count in the section's header
    /// is not trusted (writers get it wrong). Each record starts after the
    /// last one's name, so this ends within `end − start` steps.
    fn parse(file: Bytes<'a>, start: usize, end: usize) -> Self {
        let mut section = Self {
            groups: Vec::new(),
            entries: Vec::new(),
            processor: file.processor,
        };
        let mut at = start;
        while at < end {
            let (Some(name_length), Some(id)) = (file.u8(at), file.u8(at + 1)) else {
                break;
            };
            // Negative: the parameter is locked, which changes nothing here.
            let name_length = usize::from((name_length as i8).unsigned_abs());
            let id = id as i8;
            let name_end = at + 2 + name_length;
            if name_length == 0 || name_end + 2 > end {
                break;
            }
            let Some(name) = file.bytes.get(at + 2..name_end).map(record_name) else {
                break;
            };
            let Some(offset) = file.u16(name_end) else {
                break;
            };
            let next = (offset != 0).then(|| name_end + usize::from(offset));
            let body_end = next.unwrap_or(end).min(end);
            let body = name_end + 2;
            match id.cmp(&0) {
                std::cmp::Ordering::Less => section.groups.push((id.unsigned_abs(), name)),
                std::cmp::Ordering::Greater => section.entries.push(Parameter {
                    group: id.unsigned_abs(),
                    name,
                    value: parse_value(file, body, body_end),
                }),
                // Neither a group nor a parameter: skipped.
                std::cmp::Ordering::Equal => {}
            }
            match next {
                Some(next) => at = next,
                None => break,
            }
        }
        section
    }

    /// The first parameter `group:name` (names upper case).
    fn get(&self, group: &str, name: &str) -> Option<&Parameter<'a>> {
        let (id, _) = self.groups.iter().find(|(_, g)| g == group)?;
        self.entries
            .iter()
            .find(|p| p.group == *id && p.name == name)
    }

    /// The value of `group:name`, `None` where absent or empty (Vicon
    /// writes many zero-length parameters; such a one says nothing).
    fn value(&self, group: &str, name: &str) -> Result<Option<&Value<'a>>, C3dError> {
        let Some(parameter) = self.get(group, name) else {
            return Ok(None);
        };
        match &parameter.value {
            Ok(value) if value.data.is_empty() => Ok(None),
            Ok(value) => Ok(Some(value)),
            Err(reason) => Err(parameter_error(group, name, reason.clone())),
        }
    }

    /// The numbers of `group:name` (bytes and integers unsigned where
    /// `unsigned`: counts and block numbers that outgrow `i16`).
    fn numbers(&self, group: &str, name: &str, unsigned: bool) -> Result<Vec<f64>, C3dError> {
        let Some(value) = self.value(group, name)? else {
            return Ok(Vec::new());
        };
        let file = Bytes {
            bytes: value.data,
            processor: self.processor,
        };
        let count = value.data.len() / usize::from(value.kind.unsigned_abs());
        let number = |k: usize| -> Option<f64> {
            match value.kind {
                1 => file.u8(k).map(|b| {
                    f64::from(if unsigned {
                        i16::from(b)
                    } else {
                        i16::from(b as i8)
                    })
                }),
                2 => {
                    let word = file.u16(2 * k)?;
                    Some(if unsigned {
                        f64::from(word)
                    } else {
                        f64::from(word as i16)
                    })
                }
                4 => file.f32(4 * k).map(f64::from),
                _ => None,
            }
        };
        (0..count)
            .map(|k| {
                number(k).ok_or_else(|| {
                    parameter_error(group, name, "characters where numbers belong".into())
                })
            })
            .collect()
    }

    /// The first number of `group:name`.
    fn number(&self, group: &str, name: &str, unsigned: bool) -> Result<Option<f64>, C3dError> {
        Ok(self.numbers(group, name, unsigned)?.first().copied())
    }

    /// The strings of `group:name`: a char array's first dimension is the
    /// width, the others count the entries. Trailing spaces and NULs go.
    fn strings(&self, group: &str, name: &str) -> Result<Vec<String>, C3dError> {
        let Some(value) = self.value(group, name)? else {
            return Ok(Vec::new());
        };
        if value.kind != -1 {
            return Err(parameter_error(
                group,
                name,
                format!("type {} where characters belong", value.kind),
            ));
        }
        let width = value.dimensions.first().copied().unwrap_or(1).max(1);
        Ok(value
            .data
            .chunks(width)
            .map(|chunk| {
                String::from_utf8_lossy(chunk)
                    .trim_matches(|c: char| c.is_whitespace() || c == '\0')
                    .to_owned()
            })
            .collect())
    }
}

fn parameter_error(group: &str, name: &str, reason: String) -> C3dError {
    C3dError::Parameter {
        name: format!("{group}:{name}"),
        reason,
    }
}

/// A parameter's type, dimensions and data, which must end by `end` (the
/// next record or the section's end).
fn parse_value(file: Bytes<'_>, at: usize, end: usize) -> Result<Value<'_>, String> {
    let past_end = || "its record runs past the next record or the file's end".to_owned();
    let (Some(kind), Some(count)) = (file.u8(at), file.u8(at + 1)) else {
        return Err(past_end());
    };
    let kind = kind as i8;
    if !matches!(kind, -1 | 1 | 2 | 4) {
        return Err(format!(
            "type {kind}: expected -1 (char), 1 (byte), 2 (integer) or 4 (float)"
        ));
    }
    let data_start = at + 2 + usize::from(count);
    let dimensions: Vec<usize> = file
        .bytes
        .get(at + 2..data_start)
        .filter(|_| data_start <= end)
        .ok_or_else(|| format!("{count} dimensions run past the next record or the file's end"))?
        .iter()
        .map(|&d| usize::from(d))
        .collect();
    // At most 255 dimensions of at most 255: checked, since that overflows.
    let length = dimensions
        .iter()
        .try_fold(usize::from(kind.unsigned_abs()), |n, &d| n.checked_mul(d))
        .ok_or_else(|| format!("dimensions {dimensions:?} overflow a length"))?;
    let data = data_start
        .checked_add(length)
        .filter(|&data_end| data_end <= end)
        .and_then(|data_end| file.bytes.get(data_start..data_end))
        .ok_or_else(|| {
            format!(
                "{length} bytes of data (dimensions {dimensions:?}) run past the next record or the file's end"
            )
        })?;
    Ok(Value {
        kind,
        dimensions,
        data,
    })
}

/// What the header says (its words in the file's number format).
struct Header {
    parameter_block: usize,
    points: u16,
    analog_values: u16,
    first_frame: u16,
    last_frame: u16,
    scale: f32,
    data_block: u16,
    analog_samples: u16,
    rate_hz: f32,
}

/// The header, and the file with its processor type.
fn read_header(bytes: &[u8]) -> Result<(Header, Bytes<'_>), C3dError> {
    if bytes.len() < BLOCK_BYTES {
        return Err(C3dError::TooShort { bytes: bytes.len() });
    }
    let blocks = bytes.len().div_ceil(BLOCK_BYTES);
    let block = bytes.first().copied().unwrap_or(0);
    let parameter_start = usize::from(block).saturating_sub(1) * BLOCK_BYTES;
    let processor = match bytes.get(parameter_start + 3) {
        _ if block < 2 => None,
        Some(&code) => Some(Processor::from_code(code).ok_or(C3dError::Processor(code))?),
        None => None,
    };
    let Some(processor) = processor else {
        return Err(C3dError::ParameterBlock { block, blocks });
    };
    let file = Bytes { bytes, processor };
    let word = |n| file.word(n).unwrap_or(0);
    let header = Header {
        parameter_block: usize::from(block),
        points: word(2),
        analog_values: word(3),
        first_frame: word(4),
        last_frame: word(5),
        scale: file.word_f32(7).unwrap_or(0.0),
        data_block: word(9),
        analog_samples: word(10),
        rate_hz: file.word_f32(11).unwrap_or(0.0),
    };
    Ok((header, file))
}

/// A count from a parameter's number: finite, whole and not negative.
fn count(value: f64) -> Option<usize> {
    (value.is_finite() && value >= 0.0 && value.fract() == 0.0 && value <= u32::MAX.into())
        .then_some(value as usize)
}

/// A 32-bit frame number stored as one or two 16-bit words (low, high) or
/// as a float, as `TRIAL:ACTUAL_START_FIELD` and `ACTUAL_END_FIELD` are.
fn field_number(numbers: &[f64]) -> Option<usize> {
    match *numbers {
        [low, high, ..] => count(high)?.checked_mul(65_536)?.checked_add(count(low)?),
        [single] => count(single),
        [] => None,
    }
}

/// The frame count. The header's words hold at most 65 535 frames (writers
/// saturate or wrap them beyond); `TRIAL:ACTUAL_START_FIELD`..`END_FIELD`
/// (32 bits) and `POINT:FRAMES` (16 bits, or a float past them) say more,
/// and are taken where the header's count is unusable, saturated, or the
/// same modulo 65 536.
fn frame_count(header: &Header, parameters: &Parameters<'_>) -> Result<usize, C3dError> {
    let (first, last) = (
        usize::from(header.first_frame),
        usize::from(header.last_frame),
    );
    let from_header = (last + 1).checked_sub(first);
    let saturated = header.last_frame == HEADER_FRAMES_SATURATED;
    let better = |count: Option<usize>| {
        count.filter(|&c| match from_header {
            None => c > 0,
            Some(h) => c == h || (c > h && (saturated || c % 65_536 == h % 65_536)),
        })
    };
    let trial = match (
        field_number(&parameters.numbers("TRIAL", "ACTUAL_START_FIELD", true)?),
        field_number(&parameters.numbers("TRIAL", "ACTUAL_END_FIELD", true)?),
    ) {
        (Some(start), Some(end)) => end.checked_add(1).and_then(|e| e.checked_sub(start)),
        _ => None,
    };
    let point_frames = parameters.number("POINT", "FRAMES", true)?.and_then(count);
    better(trial)
        .or_else(|| better(point_frames))
        .or(from_header)
        .ok_or(C3dError::FrameCount {
            first: header.first_frame,
            last: header.last_frame,
        })
}

/// The labels of the first `points` points: `POINT:LABELS`, then `LABELS2`,
/// `LABELS3`, … while more are needed.
fn labels(parameters: &Parameters<'_>, points: usize) -> Result<Vec<String>, C3dError> {
    let mut labels = parameters.strings("POINT", "LABELS")?;
    // Each further list holds at least one label, so this ends by `points`.
    for n in 2.. {
        if labels.len() >= points {
            break;
        }
        let more = parameters.strings("POINT", &format!("LABELS{n}"))?;
        if more.is_empty() {
            break;
        }
        labels.extend(more);
    }
    if labels.len() < points {
        return Err(C3dError::Labels {
            points,
            labels: labels.len(),
        });
    }
    labels.truncate(points);
    Ok(labels)
}

/// Analog values per frame, stored after the points: `ANALOG:USED` channels
/// times `ANALOG:RATE / POINT:RATE` samples (the header's word 10 where the
/// rate is absent); without `ANALOG:USED`, the header's word 3 (the total).
fn analog_values(
    header: &Header,
    parameters: &Parameters<'_>,
    rate_hz: f64,
) -> Result<usize, C3dError> {
    let Some(channels) = parameters.number("ANALOG", "USED", true)? else {
        return Ok(usize::from(header.analog_values));
    };
    let channels = count(channels).ok_or_else(|| {
        parameter_error(
            "ANALOG",
            "USED",
            format!("{channels} is not a channel count"),
        )
    })?;
    if channels == 0 {
        return Ok(0);
    }
    let samples = match parameters.number("ANALOG", "RATE", false)? {
        Some(analog_hz) if analog_hz.is_finite() && analog_hz > 0.0 => {
            count((analog_hz / rate_hz).round()).unwrap_or(0)
        }
        _ => usize::from(header.analog_samples),
    };
    if samples == 0 {
        return Err(parameter_error(
            "ANALOG",
            "RATE",
            format!(
                "{channels} analog channels but no samples per frame (ANALOG:RATE and header word 10)"
            ),
        ));
    }
    channels.checked_mul(samples).ok_or_else(|| {
        parameter_error(
            "ANALOG",
            "USED",
            format!("{channels} channels of {samples} samples per frame"),
        )
    })
}

/// The data section's start, bytes: the header's word 9, or where that is
/// unusable `POINT:DATA_START`.
fn data_start(
    header: &Header,
    parameters: &Parameters<'_>,
    length: usize,
) -> Result<usize, C3dError> {
    let usable = |block: usize| {
        block
            .checked_sub(1)?
            .checked_mul(BLOCK_BYTES)
            .filter(|&start| block > header.parameter_block && start <= length)
    };
    let from_header = usize::from(header.data_block);
    if let Some(start) = usable(from_header) {
        return Ok(start);
    }
    let from_parameter = parameters
        .number("POINT", "DATA_START", true)?
        .and_then(count);
    from_parameter.and_then(usable).ok_or(C3dError::DataStart {
        block: from_parameter.unwrap_or(from_header),
        parameter_block: header.parameter_block,
        blocks: length.div_ceil(BLOCK_BYTES),
    })
}

/// Reads the marker trajectories of a C3D file's bytes (see the module
/// documentation).
///
/// # Errors
/// A header or data section that is not where the file says, an unknown
/// processor type, a parameter the reader needs that is malformed, no
/// points or frame count, a scale of 0, units other than mm, cm or m, no
/// frame rate, fewer labels than points, or a file that ends before its
/// last frame.
pub fn read_c3d(bytes: &[u8]) -> Result<MarkerTrajectories, C3dError> {
    let (header, file) = read_header(bytes)?;
    let parameter_start = (header.parameter_block - 1) * BLOCK_BYTES;
    // The parameters end where the data begin (if the header says where),
    // whatever the section's own block count says.
    let header_data =
        (usize::from(header.data_block).saturating_sub(1) * BLOCK_BYTES).min(bytes.len());
    let parameters_end = if header_data > parameter_start {
        header_data
    } else {
        bytes.len()
    };
    let parameters = Parameters::parse(file, parameter_start + 4, parameters_end);

    let points = match parameters.number("POINT", "USED", true)? {
        Some(used) => count(used).ok_or_else(|| {
            parameter_error("POINT", "USED", format!("{used} is not a point count"))
        })?,
        None => usize::from(header.points),
    };
    if points == 0 {
        return Err(C3dError::NoPoints);
    }
    let scale = parameters
        .number("POINT", "SCALE", false)?
        .map_or(header.scale, |s| s as f32);
    if scale == 0.0 || !scale.is_finite() {
        return Err(C3dError::Scale(scale));
    }
    let rate = parameters
        .number("POINT", "RATE", false)?
        .map_or(header.rate_hz, |r| r as f32);
    if !(rate > 0.0 && rate.is_finite()) {
        return Err(C3dError::Rate(rate));
    }
    let data_rate_hz = f64::from(rate);
    let units = parameters
        .strings("POINT", "UNITS")?
        .concat()
        .trim()
        .to_lowercase();
    let metres_per_unit = match units.as_str() {
        // The format's default when a writer leaves the units out.
        "mm" | "" => 1e-3,
        "cm" => 1e-2,
        "m" => 1.0,
        _ => return Err(C3dError::Units(units)),
    };
    let names = labels(&parameters, points)?;
    let analog = analog_values(&header, &parameters, data_rate_hz)?;
    let frames = frame_count(&header, &parameters)?;
    let start = data_start(&header, &parameters, bytes.len())?;

    let float = scale < 0.0;
    let word_bytes = if float { 4 } else { 2 };
    let available = bytes.len() - start;
    // Checked: hostile counts overflow. Each point takes at least 8 bytes,
    // so what is allocated below is bounded by the file's length.
    let frame_bytes = points
        .checked_mul(4)
        .and_then(|n| n.checked_add(analog))
        .and_then(|n| n.checked_mul(word_bytes));
    let fits = frame_bytes
        .and_then(|f| f.checked_mul(frames))
        .is_some_and(|total| total <= available);
    let truncated = || C3dError::Truncated {
        frame: frame_bytes.map_or(1, |f| available / f + 1),
        frames,
        frame_bytes: frame_bytes.unwrap_or(usize::MAX),
        available,
    };
    let Some(frame_bytes) = frame_bytes.filter(|_| fits) else {
        return Err(truncated());
    };

    let read_point = |at: usize| -> Option<Option<Point3<f64>>> {
        let (xyz, residual_negative) = if float {
            let [x, y, z, w] = [0, 4, 8, 12].map(|o| file.f32(at + o));
            let w = w?;
            ([x?, y?, z?].map(f64::from), w.is_nan() || w < 0.0)
        } else {
            let [x, y, z, w] = [0, 2, 4, 6].map(|o| file.i16(at + o));
            let scale = f64::from(scale);
            ([x?, y?, z?].map(|v| f64::from(v) * scale), w? < 0)
        };
        let seen = !residual_negative
            && xyz.iter().all(|v| v.is_finite())
            && xyz.iter().any(|&v| v != 0.0);
        let [x, y, z] = xyz;
        Some(seen.then(|| Point3::new(x, y, z) * metres_per_unit))
    };
    let point_bytes = 4 * word_bytes;
    let mut out = Vec::with_capacity(frames);
    for frame in 0..frames {
        let frame_start = start + frame * frame_bytes;
        let markers = (0..points)
            .map(|point| read_point(frame_start + point * point_bytes))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(truncated)?;
        out.push((frame as f64 / data_rate_hz, markers));
    }
    Ok(MarkerTrajectories {
        data_rate_hz,
        names,
        frames: out,
    })
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use super::*;

    fn vax(value: f32) -> [u8; 4] {
        if value == 0.0 {
            return [0; 4];
        }
        let [b0, b1, b2, b3] = (value * 4.0).to_le_bytes();
        [b2, b3, b0, b1]
    }

    #[test]
    fn vax_f_floats_are_a_quarter_of_ieee_with_words_swapped() {
        // 1.0 in VAX F is 0x4080 0000: words (little endian) 80 40, 00 00.
        // Exact: compared bit for bit.
        let bits = |bytes| vax_f_float(bytes).to_bits();
        assert_eq!(bits([0x80, 0x40, 0, 0]), 1.0_f32.to_bits());
        assert_eq!(bits([0; 4]), 0.0_f32.to_bits());
        assert!(vax_f_float([0, 0x80, 0, 0]).is_nan());
        for value in [1.5_f32, -2.25, 1234.567, -1e-30, 1e30, 0.1] {
            assert_eq!(bits(vax(value)), value.to_bits(), "{value}");
        }
        // The smallest exponents, beyond IEEE's normal range once divided.
        assert_eq!(bits([0x80, 0x00, 0, 0]), 2_f32.powi(-128).to_bits());
    }

    fn record(name: &str, id: i8, body: &[u8], last: bool) -> Vec<u8> {
        let mut out = vec![name.len() as u8, id as u8];
        out.extend_from_slice(name.as_bytes());
        let offset = if last { 0 } else { body.len() as u16 + 2 };
        out.extend_from_slice(&offset.to_le_bytes());
        out.extend_from_slice(body);
        out
    }

    #[test]
    fn records_end_at_a_zero_offset_a_zero_name_or_the_end() {
        let intel = |bytes| Bytes {
            bytes,
            processor: Processor::Intel,
        };
        let mut section = record("POINT", -1, &[0], false);
        section.extend(record("USED", 1, &[2, 0, 7, 0, 0], false));
        section.extend(record("BAD", 1, &[3, 0, 0], false));
        section.extend(record("RATE", 1, &[4, 0, 0, 0, 0x48, 0x42, 0], true));
        section.extend(record("AFTER", 1, &[2, 0, 1, 0, 0], false));
        let parsed = Parameters::parse(intel(&section), 0, section.len());
        assert_eq!(parsed.number("POINT", "USED", true), Ok(Some(7.0)));
        assert_eq!(parsed.number("POINT", "RATE", false), Ok(Some(50.0)));
        assert!(parsed.get("POINT", "AFTER").is_none(), "after offset 0");
        assert!(matches!(
            parsed.number("POINT", "BAD", true),
            Err(C3dError::Parameter { .. })
        ));
        // Every cut: what is left is read or skipped, never a panic.
        for cut in 0..section.len() {
            let parsed = Parameters::parse(intel(&section[..cut]), 0, cut);
            let _ = parsed.number("POINT", "RATE", false);
        }
        let mut zero_name = record("POINT", -1, &[0], false);
        zero_name.extend([0, 1, 0, 0]);
        zero_name.extend(record("USED", 1, &[2, 0, 7, 0, 0], false));
        let parsed = Parameters::parse(intel(&zero_name), 0, zero_name.len());
        assert!(parsed.get("POINT", "USED").is_none(), "after a 0 name");
    }

    #[test]
    fn short_and_misplaced_headers_are_errors() {
        assert_eq!(read_c3d(&[]), Err(C3dError::TooShort { bytes: 0 }));
        let mut bytes = vec![0_u8; 1024];
        bytes[0] = 1;
        assert!(matches!(
            read_c3d(&bytes),
            Err(C3dError::ParameterBlock { block: 1, .. })
        ));
        bytes[0] = 2;
        bytes[512 + 3] = 83;
        assert_eq!(read_c3d(&bytes), Err(C3dError::Processor(83)));
        bytes[0] = 3;
        assert!(matches!(
            read_c3d(&bytes),
            Err(C3dError::ParameterBlock { block: 3, .. })
        ));
    }
}
