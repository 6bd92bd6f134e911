//! What both detectors share: the vectorised scan for candidate pixels,
//! Maas' region growing over any high-passed image, and the running sums of
//! a region.

use nalgebra::Point2;

/// Pixels above their limit, row-major, inside the search area (one pixel in
/// from the border): `limits` holds one row of per-column limits for each band
/// of `band_rows` image rows. Chunks are skipped by a vectorised test
/// (`OR` of the saturated differences), so the cost is one pass over the bytes
/// plus the hits.
pub(super) fn candidates_above(
    pixels: &[u8],
    width: usize,
    limits: &[u8],
    band_rows: usize,
    candidates: &mut Vec<usize>,
) {
    candidates.clear();
    let height = pixels.len() / width.max(1);
    for y in 1..height.saturating_sub(1) {
        let start = y * width;
        let row = &pixels[start..start + width];
        let band = y / band_rows.max(1);
        let limit_row = &limits[band * width..(band + 1) * width];
        let before = candidates.len();
        let chunks = row.chunks_exact(SCAN_CHUNK);
        let limit_chunks = limit_row.chunks_exact(SCAN_CHUNK);
        let (tail, limit_tail) = (chunks.remainder(), limit_chunks.remainder());
        for (chunk_index, (chunk, limit)) in chunks.zip(limit_chunks).enumerate() {
            if let (Ok(chunk), Ok(limit)) = (chunk.try_into(), limit.try_into()) {
                push_chunk_above(chunk, limit, start + chunk_index * SCAN_CHUNK, candidates);
            }
        }
        if !tail.is_empty() {
            // Padded with pixels that are never above their limit.
            let (mut chunk, mut limit) = ([0_u8; SCAN_CHUNK], [u8::MAX; SCAN_CHUNK]);
            chunk[..tail.len()].copy_from_slice(tail);
            limit[..tail.len()].copy_from_slice(limit_tail);
            push_chunk_above(&chunk, &limit, start + row.len() - tail.len(), candidates);
        }
        // Whole rows were scanned (so that rows of a multiple of 64 pixels
        // have no tail); the border columns leave the few hits here.
        if candidates.len() > before {
            let (first, last) = (start, start + width - 1);
            let mut kept = before;
            for k in before..candidates.len() {
                let index = candidates[k];
                if index != first && index != last {
                    candidates[kept] = index;
                    kept += 1;
                }
            }
            candidates.truncate(kept);
        }
    }
}

/// Pixels per chunk of the candidate scan, tested at once.
const SCAN_CHUNK: usize = 64;

/// Appends the index of every pixel of a chunk above its limit. Fixed-size
/// saturated subtractions and `OR`s test the chunk in a few vector
/// instructions; only chunks with a hit look at their nonzero bytes.
#[inline]
fn push_chunk_above(
    chunk: &[u8; SCAN_CHUNK],
    limit: &[u8; SCAN_CHUNK],
    first_index: usize,
    candidates: &mut Vec<usize>,
) {
    let mut excess = [0_u8; SCAN_CHUNK];
    for k in 0..SCAN_CHUNK {
        excess[k] = chunk[k].saturating_sub(limit[k]);
    }
    let mut any = [0_u8; 16];
    for k in 0..16 {
        any[k] = excess[k] | excess[k + 16] | excess[k + 32] | excess[k + 48];
    }
    if u128::from_ne_bytes(any) == 0 {
        return;
    }
    for piece in 0..SCAN_CHUNK / 16 {
        let mut bytes = [0_u8; 16];
        bytes.copy_from_slice(&excess[piece * 16..piece * 16 + 16]);
        let mut bits = u128::from_le_bytes(bytes);
        while bits != 0 {
            let byte = bits.trailing_zeros() / 8;
            candidates.push(first_index + piece * 16 + byte as usize);
            bits &= !(0xff_u128 << (byte * 8));
        }
    }
}

/// High-passed grey values, read by index (with the pixel's row `y`, which
/// callers know without a division).
pub(super) trait Highpass {
    fn at(&self, index: usize, y: usize) -> u8;
}

/// A high-passed image held in memory (OpenPTV mode).
impl Highpass for &[u8] {
    #[inline]
    fn at(&self, index: usize, _y: usize) -> u8 {
        self[index]
    }
}

/// Maas' region growing over a high-passed image (see the module
/// documentation). OpenPTV's working copy `M` is `hp` with taken pixels
/// zeroed; here a pixel is taken when its label is not 0, which reads the
/// same: `M(p) > thr` ⇔ untaken and `hp(p) > thr`.
pub(super) struct RegionGrower<H> {
    pub(super) highpass: H,
    pub(super) width: usize,
    pub(super) height: usize,
    pub(super) threshold: u8,
    pub(super) discontinuity: u32,
}

impl<H: Highpass> RegionGrower<H> {
    /// Grows a region from every candidate that is a peak when its turn
    /// comes, in the candidates' (row-major) order. Region `k` (0-based)
    /// labels its pixels `k + 1`; every labelled pixel is appended to
    /// `touched`.
    pub(super) fn grow(
        &self,
        candidates: &[usize],
        labels: &mut [u32],
        touched: &mut Vec<usize>,
    ) -> Vec<RegionStats> {
        let (width, height, hp) = (self.width, self.height, &self.highpass);
        let mut regions = Vec::new();
        let mut queue: Vec<(usize, usize)> = Vec::new();
        for &index in candidates {
            if labels[index] != 0 {
                continue;
            }
            let (x, y) = (index % width, index / width);
            let peak = hp.at(index, y);
            let seen = |n: usize, ny: usize| if labels[n] != 0 { 0 } else { hp.at(n, ny) };
            let is_peak = [
                (index - width - 1, y - 1),
                (index - width, y - 1),
                (index - width + 1, y - 1),
                (index - 1, y),
                (index + 1, y),
                (index + width - 1, y + 1),
                (index + width, y + 1),
                (index + width + 1, y + 1),
            ]
            .iter()
            .all(|&(n, ny)| peak >= seen(n, ny));
            if !is_peak {
                continue;
            }
            let id = regions.len() as u32 + 1;
            let mut region = RegionStats::new(x, y);
            region.add(x, y, peak, self.threshold);
            labels[index] = id;
            touched.push(index);
            queue.clear();
            queue.push((x, y));
            let mut next = 0;
            while next < queue.len() {
                let (qx, qy) = queue[next];
                next += 1;
                let reference = u32::from(hp.at(qy * width + qx, qy)) + self.discontinuity;
                for (nx, ny) in [(qx - 1, qy), (qx + 1, qy), (qx, qy - 1), (qx, qy + 1)] {
                    if nx < 1 || ny < 1 || nx > width - 2 || ny > height - 2 {
                        continue;
                    }
                    let n = ny * width + nx;
                    if labels[n] != 0 {
                        continue;
                    }
                    let value = hp.at(n, ny);
                    let grows = value > self.threshold
                        && u32::from(value) <= reference
                        && [
                            (n - width, ny - 1),
                            (n + width, ny + 1),
                            (n - 1, ny),
                            (n + 1, ny),
                        ]
                        .iter()
                        .all(|&(around, ay)| u32::from(hp.at(around, ay)) <= reference);
                    if grows {
                        region.add(nx, ny, value, self.threshold);
                        labels[n] = id;
                        touched.push(n);
                        queue.push((nx, ny));
                    }
                }
            }
            regions.push(region);
        }
        regions
    }
}

/// Running sums over a growing region.
pub(super) struct RegionStats {
    pub(super) pixel_count: u32,
    pub(super) sum_grey: u32,
    pub(super) weight: f64,
    weighted_x: f64,
    weighted_y: f64,
    pub(super) min: (usize, usize),
    pub(super) max: (usize, usize),
}

impl RegionStats {
    fn new(x: usize, y: usize) -> Self {
        Self {
            pixel_count: 0,
            sum_grey: 0,
            weight: 0.0,
            weighted_x: 0.0,
            weighted_y: 0.0,
            min: (x, y),
            max: (x, y),
        }
    }

    fn add(&mut self, x: usize, y: usize, value: u8, threshold: u8) {
        let weight = f64::from(value - threshold);
        self.pixel_count += 1;
        self.sum_grey += u32::from(value);
        self.weight += weight;
        self.weighted_x += x as f64 * weight;
        self.weighted_y += y as f64 * weight;
        self.min = (self.min.0.min(x), self.min.1.min(y));
        self.max = (self.max.0.max(x), self.max.1.max(y));
    }

    /// The thresholded, intensity-weighted centroid (OpenPTV's estimate).
    pub(super) fn centroid(&self) -> Point2<f64> {
        if self.weight > 0.0 {
            Point2::new(self.weighted_x / self.weight, self.weighted_y / self.weight)
        } else {
            Point2::new(self.min.0 as f64, self.min.1 as f64)
        }
    }
}
