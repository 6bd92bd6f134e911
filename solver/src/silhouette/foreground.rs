//! Background subtraction: the foreground of an image against an image of
//! the empty scene (a clean plate, recorded before the performer steps in).
//!
//! A pixel is foreground where `|I − B| > t` ([`ForegroundConfig::threshold_grey`],
//! a few times the read noise). Clothing whose grey level happens to match
//! the background leaves holes, closed by a morphological closing (dilate,
//! then erode, by [`ForegroundConfig::closing_radius_px`]); isolated noise
//! pixels are removed by an opening first ([`ForegroundConfig::opening_radius_px`]).

use thiserror::Error;

use crate::image::{GrayImage, Mask};

/// Settings of the background subtraction. Every field carries its unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ForegroundConfig {
    /// Smallest grey-level difference from the background of a foreground
    /// pixel.
    pub threshold_grey: u8,
    /// Radius of the opening that removes specks of noise, pixels (0: none).
    pub opening_radius_px: u32,
    /// Radius of the closing that fills holes, pixels (0: none).
    pub closing_radius_px: u32,
}

impl Default for ForegroundConfig {
    fn default() -> Self {
        Self {
            threshold_grey: 10,
            opening_radius_px: 1,
            closing_radius_px: 3,
        }
    }
}

/// Why a foreground could not be computed.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum SilhouetteError {
    /// The image and the background differ in size.
    #[error("the image is {image:?} pixels but the background {background:?}")]
    SizeMismatch {
        /// The image's size.
        image: (u32, u32),
        /// The background's.
        background: (u32, u32),
    },
    /// An outline too short for a snake.
    #[error("an outline of {length_px:.1} px is too short for a snake of four control points")]
    TooShort {
        /// Its length, pixels.
        length_px: f64,
    },
    /// The snake's normal equations are singular.
    #[error("the snake's normal equations are singular (an outline folded onto itself?)")]
    Degenerate,
    /// Nothing differs from the background.
    #[error("no pixel differs from the background: is anyone in the picture?")]
    NoForeground,
    /// No edge near the snake.
    #[error("no edge within reach of the snake: is the outline on the image?")]
    NoEdges,
}

/// The foreground of `image` against `background` (see the module doc).
///
/// # Errors
/// Images of different sizes.
pub fn foreground(
    image: &GrayImage,
    background: &GrayImage,
    config: &ForegroundConfig,
) -> Result<Mask, SilhouetteError> {
    let (size, background_size) = (
        (image.width(), image.height()),
        (background.width(), background.height()),
    );
    if size != background_size {
        return Err(SilhouetteError::SizeMismatch {
            image: size,
            background: background_size,
        });
    }
    let bits = image
        .pixels()
        .iter()
        .zip(background.pixels())
        .map(|(i, b)| i.abs_diff(*b) > config.threshold_grey)
        .collect();
    let differs =
        Mask::from_bits(size.0, size.1, bits).map_err(|_| SilhouetteError::SizeMismatch {
            image: size,
            background: background_size,
        })?;
    let opened = differs
        .eroded(config.opening_radius_px)
        .dilated(config.opening_radius_px);
    Ok(opened
        .dilated(config.closing_radius_px)
        .eroded(config.closing_radius_px))
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use nalgebra::Point2;

    use super::*;
    use crate::body::BodyModel;
    use crate::synth::surface::{BodySurface, SurfaceRendering};
    use crate::synth::{SynthConfig, SyntheticScene};

    #[test]
    fn the_foreground_is_the_rendered_body() {
        let model = BodyModel::standard();
        let mut pose = model.rest_pose();
        pose[model.dof_index("Hips.z").expect("z")] = 0.95;
        let surface = BodySurface::new(&model, &model.standard_shape, &pose).unwrap();
        let empty = BodySurface::empty();
        let scene = SyntheticScene::new(SynthConfig::default());
        let camera = &scene.cameras()[1];
        let settings = SurfaceRendering::default();
        let image = surface.render(camera, &settings);
        let background = empty.render(
            camera,
            &SurfaceRendering {
                seed: settings.seed + 1,
                ..settings
            },
        );
        let mask = foreground(&image, &background, &ForegroundConfig::default()).expect("mask");
        let centre = camera.world_from_camera.centre_in_world();
        let (mut agree, mut total) = (0, 0);
        let mut on_body = 0;
        for v in 0..camera.height_px {
            for u in 0..camera.width_px {
                let direction = camera
                    .ray_direction_in_world(&Point2::new(f64::from(u), f64::from(v)))
                    .expect("ray");
                let body = surface.first_hit(&centre, &direction).is_some();
                on_body += usize::from(body);
                total += 1;
                agree += usize::from(body == mask.get(u, v));
            }
        }
        // Wrong only along the outline (a pixel or so wide).
        let wrong = total - agree;
        eprintln!("foreground: {wrong} wrong of {on_body}");
        assert!(
            wrong < on_body / 10,
            "{wrong} wrong of {on_body} body pixels"
        );
        let small = GrayImage::new(10, 10);
        assert!(matches!(
            foreground(&small, &background, &ForegroundConfig::default()),
            Err(SilhouetteError::SizeMismatch { .. })
        ));
    }
}
