//! What the bridge derives from a frame set for clients that ask: compressed
//! previews for viewers on slow links and the targets detected natively.
//!
//! Both are made on demand only. For the live stream a [`ProductCache`] makes
//! each product once per set, whoever asks first, and hands the same bytes to
//! every other client that wants it; a client watching a recording alone gets
//! them made for it.
//!
//! - A preview reduces each image by an integer factor `s` (the mean of each
//!   `s × s` block, as area sampling keeps the targets' grey mass) and
//!   encodes it as baseline JPEG at the quality the client asked for.
//! - Targets are [`solver::detect::Detector`]'s with its default settings, on
//!   the full images, so a viewer of a reduced preview still sees sub-pixel
//!   positions.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use bytes::Bytes;
use image::codecs::jpeg::JpegEncoder;
use solver::GrayImage;
use solver::detect::{DetectConfig, Detector};
use solver::wire::{
    CameraTargets, PreviewImage, PreviewSet, ServerMessage, TargetSet, WireError, WireTarget,
};
use tokio::sync::OnceCell;

/// The images of one frame set, each with its camera's index.
pub type SetImages = [(u8, GrayImage)];

/// A product of a frame set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Product {
    /// JPEG previews, reduced by `downscale`, at `jpeg_quality`.
    Preview {
        /// Reduction factor.
        downscale: u8,
        /// JPEG quality, 1 to 100.
        jpeg_quality: u8,
    },
    /// The detected targets.
    Targets,
}

/// Why a product could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ProductError {
    /// The JPEG encoder refused an image.
    #[error("cannot encode the preview of camera {camera}: {cause}")]
    Jpeg {
        /// Camera index.
        camera: u8,
        /// The encoder's message.
        cause: String,
    },
    /// The message could not be encoded.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// The worker making it stopped.
    #[error("the worker making it stopped: {0}")]
    Worker(String),
}

/// Makes `product` of the set (`sequence`, `capture_time_us`, `images`) as
/// an encoded server message.
pub fn make(
    product: Product,
    sequence: u64,
    capture_time_us: u64,
    images: &SetImages,
) -> Result<Bytes, ProductError> {
    let message = match product {
        Product::Preview {
            downscale,
            jpeg_quality,
        } => ServerMessage::PreviewSet(PreviewSet {
            sequence,
            capture_time_us,
            images: images
                .iter()
                .map(|(camera, image)| preview(*camera, image, downscale, jpeg_quality))
                .collect::<Result<_, _>>()?,
        }),
        Product::Targets => {
            let mut detector = Detector::new(DetectConfig::default());
            ServerMessage::TargetSet(TargetSet {
                sequence,
                capture_time_us,
                cameras: images
                    .iter()
                    .map(|(camera, image)| CameraTargets {
                        camera_index: *camera,
                        targets: detector
                            .detect(image)
                            .iter()
                            .take(solver::wire::MAX_TARGETS_PER_CAMERA)
                            .map(|t| WireTarget {
                                x_px: t.position_px.x,
                                y_px: t.position_px.y,
                                pixel_count: t.pixel_count,
                            })
                            .collect(),
                    })
                    .collect(),
            })
        }
    };
    Ok(message.encode()?.into())
}

/// One camera's preview.
fn preview(
    camera: u8,
    image: &GrayImage,
    downscale: u8,
    jpeg_quality: u8,
) -> Result<PreviewImage, ProductError> {
    let reduced = reduce(image, u32::from(downscale.max(1)));
    let mut jpeg = Vec::new();
    JpegEncoder::new_with_quality(&mut jpeg, jpeg_quality.clamp(1, 100))
        .encode(
            reduced.pixels(),
            reduced.width(),
            reduced.height(),
            image::ExtendedColorType::L8,
        )
        .map_err(|error| ProductError::Jpeg {
            camera,
            cause: error.to_string(),
        })?;
    Ok(PreviewImage {
        camera_index: camera,
        downscale,
        width_px: reduced.width(),
        height_px: reduced.height(),
        jpeg,
    })
}

/// `image` reduced by `factor`: each pixel the rounded mean of a
/// `factor × factor` block; a partial block at the right or bottom edge is
/// left out, so preview pixel (x, y) covers exactly image pixels
/// `factor·x … factor·x + factor − 1`.
#[must_use]
pub fn reduce(image: &GrayImage, factor: u32) -> GrayImage {
    if factor <= 1 {
        return image.clone();
    }
    let (width, height) = (
        (image.width() / factor).max(1),
        (image.height() / factor).max(1),
    );
    let f = factor as usize;
    let source_width = image.width() as usize;
    let rows = image.height() as usize;
    let columns = image.width() as usize;
    let mut sums = vec![0_u32; width as usize];
    let mut pixels = Vec::with_capacity(width as usize * height as usize);
    for block_row in 0..height as usize {
        sums.fill(0);
        let mut counted_rows = 0;
        for row in block_row * f..((block_row + 1) * f).min(rows) {
            counted_rows += 1;
            let line = &image.pixels()[row * source_width..(row + 1) * source_width];
            for (x, sum) in sums.iter_mut().enumerate() {
                let end = ((x + 1) * f).min(columns);
                *sum += line[(x * f).min(end)..end]
                    .iter()
                    .map(|&v| u32::from(v))
                    .sum::<u32>();
            }
        }
        let block = (counted_rows * f) as u32;
        pixels.extend(sums.iter().map(|&s| ((s + block / 2) / block.max(1)) as u8));
    }
    GrayImage::from_pixels(width, height, pixels).unwrap_or_else(|_| image.clone())
}

/// Sets a cache remembers products for: the broadcast queue's length and a
/// margin, so a client that lags to its queue's end still finds them.
const CACHED_SETS: usize = 16;

/// The live stream's products, each made once per set by whichever client
/// asks first.
#[derive(Default)]
pub struct ProductCache {
    entries: Mutex<VecDeque<CachedProduct>>,
}

/// A set's number, a product and the cell it is (being) made into.
type CachedProduct = (u64, Product, Arc<OnceCell<Bytes>>);

impl ProductCache {
    /// `product` of set `sequence`, made on a blocking thread from `images`
    /// unless another client made (or is making) it already.
    pub async fn get(
        &self,
        product: Product,
        sequence: u64,
        capture_time_us: u64,
        images: &Arc<Vec<(u8, GrayImage)>>,
    ) -> Result<Bytes, ProductError> {
        let cell = self.cell(sequence, product);
        let images = Arc::clone(images);
        cell.get_or_try_init(|| async move {
            tokio::task::spawn_blocking(move || make(product, sequence, capture_time_us, &images))
                .await
                .map_err(|error| ProductError::Worker(error.to_string()))?
        })
        .await
        .cloned()
    }

    fn cell(&self, sequence: u64, product: Product) -> Arc<OnceCell<Bytes>> {
        let Ok(mut entries) = self.entries.lock() else {
            // A poisoned cache only costs making the product again.
            return Arc::new(OnceCell::new());
        };
        if let Some((_, _, cell)) = entries
            .iter()
            .find(|(s, p, _)| *s == sequence && *p == product)
        {
            return Arc::clone(cell);
        }
        let cell = Arc::new(OnceCell::new());
        entries.push_back((sequence, product, Arc::clone(&cell)));
        // Drop the oldest sets' entries (any product).
        while let Some(&(oldest, _, _)) = entries.front() {
            if sequence.saturating_sub(oldest) < CACHED_SETS as u64 {
                break;
            }
            entries.pop_front();
        }
        cell
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use solver::synth::{SynthConfig, SyntheticScene};

    fn set() -> Vec<(u8, GrayImage)> {
        let mut scene = SyntheticScene::new(SynthConfig::default());
        scene
            .render_frame(3)
            .into_iter()
            .enumerate()
            .map(|(i, image)| (i as u8, image))
            .collect()
    }

    #[test]
    fn reducing_averages_blocks_and_drops_partial_ones() {
        let image = GrayImage::from_pixels(5, 3, (0..15).map(|v| v * 10).collect()).expect("5×3");
        let reduced = reduce(&image, 2);
        assert_eq!((reduced.width(), reduced.height()), (2, 1));
        // Blocks {0, 10, 50, 60} and {20, 30, 70, 80}.
        assert_eq!(reduced.pixels(), &[30, 50]);
        assert_eq!(reduce(&image, 1), image);
    }

    #[test]
    fn previews_decode_to_the_reduced_images() {
        let images = set();
        let bytes = make(
            Product::Preview {
                downscale: 2,
                jpeg_quality: 90,
            },
            3,
            120_000,
            &images,
        )
        .expect("encodes");
        let Ok(ServerMessage::PreviewSet(preview)) = ServerMessage::decode(&bytes) else {
            panic!("not a preview set");
        };
        assert_eq!(preview.images.len(), 3);
        for (sent, (_, image)) in preview.images.iter().zip(&images) {
            let decoded = image::load_from_memory(&sent.jpeg)
                .expect("a JPEG")
                .to_luma8();
            let reduced = reduce(image, 2);
            assert_eq!(
                (decoded.width(), decoded.height()),
                (reduced.width(), reduced.height())
            );
            assert_eq!((sent.width_px, sent.height_px), (384, 288));
            let mean_error = decoded
                .as_raw()
                .iter()
                .zip(reduced.pixels())
                .map(|(&a, &b)| f64::from(a.abs_diff(b)))
                .sum::<f64>()
                / reduced.pixels().len() as f64;
            assert!(mean_error < 2.0, "JPEG q90 mean error {mean_error} grey");
            // Far smaller than the raw image.
            assert!(
                sent.jpeg.len() * 4 < reduced.pixels().len(),
                "{}",
                sent.jpeg.len()
            );
        }
    }

    #[test]
    fn targets_are_the_detectors_on_the_full_images() {
        let images = set();
        let bytes = make(Product::Targets, 3, 120_000, &images).expect("encodes");
        let Ok(ServerMessage::TargetSet(targets)) = ServerMessage::decode(&bytes) else {
            panic!("not a target set");
        };
        assert_eq!(targets.cameras.len(), 3);
        for (sent, (_, image)) in targets.cameras.iter().zip(&images) {
            let native = solver::detect::detect(image, &DetectConfig::default());
            assert!(!native.is_empty());
            assert_eq!(sent.targets.len(), native.len());
            for (a, b) in sent.targets.iter().zip(&native) {
                assert_eq!((a.x_px, a.y_px), (b.position_px.x, b.position_px.y));
            }
        }
    }

    #[tokio::test]
    async fn a_cached_product_is_made_once_per_set() {
        let cache = ProductCache::default();
        let images = Arc::new(set());
        let first = cache
            .get(Product::Targets, 7, 0, &images)
            .await
            .expect("made");
        // Another "client" asking for the same set gets the same bytes (the
        // same allocation: not made again).
        let second = cache
            .get(Product::Targets, 7, 0, &images)
            .await
            .expect("cached");
        assert_eq!(first.as_ptr(), second.as_ptr());
        // Old sets are forgotten.
        let later = cache
            .get(Product::Targets, 7 + CACHED_SETS as u64, 0, &images)
            .await
            .expect("made");
        assert_ne!(later.as_ptr(), first.as_ptr());
        let again = cache
            .get(Product::Targets, 7, 0, &images)
            .await
            .expect("made again");
        assert_ne!(again.as_ptr(), first.as_ptr());
    }
}
