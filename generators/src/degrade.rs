//! Image degradations applied after rendering, to ground and frontal scenes alike. They change
//! the images and never the truth.
//!
//! # Algorithm
//! The degradations of a scenario are applied in their listed order to the rendered float
//! image, which is rounded to 8 bits at the end (JPEG rounds where it sits in the chain):
//! - `noise`: additive Gaussian read noise of `sigma` gray levels (Box-Muller);
//! - `motion-blur`: not applied here: [`crate::scene::SceneSequence`] renders the frame at
//!   `samples` sub-frame times spread evenly over an exposure centred on the frame time and
//!   averages them (temporal supersampling; with vibration this is the flapping blur of Ryu
//!   et al.). It is a property of capture, so it comes first whatever its position in the list;
//! - `jpeg`: encode and decode at `quality` with the `image` crate's baseline JPEG codec;
//! - `low-res`: box-filter downscale by `factor` (each low-resolution pixel averages the
//!   pixels whose centres fall in its cell) and bilinear upscale back (pixel-centre aligned);
//! - `fpv`: analog video-link artefacts, drawn per frame: a dropped frame becomes snow
//!   (uniform noise, event `dropped`); a frozen frame repeats the previous output (event
//!   `frozen`); a torn frame shifts every row from a random row on by a random 2..w/16 pixels
//!   (horizontal sync loss, event `tear@ROW`);
//! - `flicker`: a per-frame gain 1 + amplitude * U(-1, 1) (mains or PWM flicker) times an
//!   auto-exposure gain that steps by a factor (1 +- step_size) with probability
//!   `step_probability` per frame and holds (event `exposure-step@GAIN`);
//! - `vignetting`: gain 1 - strength (r / r_corner)^2, so the corners lose `strength`.
//!
//! # Determinism
//! Each degradation of each frame draws from its own `Pcg64Mcg` seeded by a hash of the
//! scenario seed, the frame index and the degradation's position in the list; there is no
//! global generator, and the pixel loops are sequential, so results do not depend on threads.

use std::io::Cursor;

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use datasets::{Degradation, GrayImage, ImageF32};

use crate::error::GenError;
use crate::noise::hash2;

/// The random stream of degradation `position` for frame `frame`.
#[must_use]
pub fn degradation_rng(seed: u64, frame: usize, position: usize) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(hash2(seed ^ 0xDE6A_DA7E, frame as i64, position as i64))
}

/// A standard normal draw (Box-Muller, one of the pair).
fn standard_normal(rng: &mut Pcg64Mcg) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The first motion blur of a list, as (exposure_s, samples).
#[must_use]
pub fn motion_blur_of(degradations: &[Degradation]) -> Option<(f64, usize)> {
    degradations.iter().find_map(|d| match *d {
        Degradation::MotionBlur { exposure_s, samples } => Some((exposure_s, samples)),
        _ => None,
    })
}

/// Checks a list: every entry valid, at most one motion blur.
pub fn validate_all(degradations: &[Degradation]) -> Result<(), GenError> {
    let mut blurs = 0;
    for (i, d) in degradations.iter().enumerate() {
        d.validate(&format!("degradations[{i}]"))?;
        if matches!(d, Degradation::MotionBlur { .. }) {
            blurs += 1;
            if blurs > 1 {
                return Err(GenError::invalid(
                    format!("degradations[{i}]"),
                    "only one motion-blur (one exposure) per sequence",
                ));
            }
        }
    }
    Ok(())
}

/// Applies the (non-blur) degradations to frame `frame`'s rendered image. `previous` is the
/// previous frame's output (for frozen frames); per-frame events are appended to `events`.
pub fn apply_degradations(
    degradations: &[Degradation],
    seed: u64,
    frame: usize,
    mut image: ImageF32,
    previous: Option<&GrayImage>,
    events: &mut Vec<String>,
) -> Result<GrayImage, GenError> {
    for (position, d) in degradations.iter().enumerate() {
        let mut rng = degradation_rng(seed, frame, position);
        image = match *d {
            Degradation::Noise { sigma } => add_noise(image, sigma, &mut rng),
            Degradation::MotionBlur { .. } => image,
            Degradation::Jpeg { quality } => jpeg_round_trip(&image.to_gray(), quality)?.to_f32(),
            Degradation::LowRes { factor } => low_res(&image, factor),
            Degradation::Fpv { .. } => match fpv_event(d, seed, frame, position, image.dimensions()) {
                FpvEvent::Dropped => {
                    events.push("dropped".into());
                    snow(image.width(), image.height(), &mut rng)
                }
                FpvEvent::Frozen => match previous {
                    Some(prev) => {
                        events.push("frozen".into());
                        prev.to_f32()
                    }
                    None => image,
                },
                FpvEvent::Tear { row, shift } => {
                    events.push(format!("tear@{row}"));
                    tear(image, row, shift)
                }
                FpvEvent::None => image,
            },
            Degradation::Flicker {
                amplitude,
                step_probability,
                step_size,
            } => {
                let mut gain = 1.0 + amplitude * (2.0 * rng.random::<f64>() - 1.0);
                let (exposure, stepped) = exposure_gain(seed, frame, position, step_probability, step_size);
                if stepped {
                    events.push(format!("exposure-step@{exposure:.4}"));
                }
                gain *= exposure;
                scale(image, gain as f32)
            }
            Degradation::Vignetting { strength } => vignette(image, strength),
        };
    }
    Ok(image.to_gray())
}

/// What the analog link does to one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FpvEvent {
    None,
    Dropped,
    Frozen,
    /// Rows from `row` on shift right by `shift` pixels (left when negative).
    Tear {
        row: usize,
        shift: i64,
    },
}

/// The FPV event of degradation `position` (an `fpv` entry) at frame `frame`, decided from its
/// own stream (salt 1 << 21) before any pixel is touched, so a sequence can tell whether a frame
/// needs its predecessor. Any other degradation gives `FpvEvent::None`.
#[must_use]
pub fn fpv_event(
    d: &Degradation,
    seed: u64,
    frame: usize,
    position: usize,
    size: (usize, usize),
) -> FpvEvent {
    let Degradation::Fpv {
        tear_probability,
        drop_probability,
        freeze_probability,
    } = *d
    else {
        return FpvEvent::None;
    };
    let mut rng = degradation_rng(seed, frame, position + (1 << 21));
    let (drop, freeze, tear) = (rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>());
    if drop < drop_probability {
        FpvEvent::Dropped
    } else if freeze < freeze_probability && frame > 0 {
        FpvEvent::Frozen
    } else if tear < tear_probability && size.1 > 1 {
        let row = rng.random_range(size.1 / 4..size.1);
        let max_shift = (size.0 / 16).max(3);
        let mut shift = rng.random_range(2..max_shift) as i64;
        if rng.random::<bool>() {
            shift = -shift;
        }
        FpvEvent::Tear { row, shift }
    } else {
        FpvEvent::None
    }
}

/// Whether frame `frame` shows a frozen copy of its predecessor under these degradations.
#[must_use]
pub fn needs_previous(degradations: &[Degradation], seed: u64, frame: usize, size: (usize, usize)) -> bool {
    degradations
        .iter()
        .enumerate()
        .any(|(i, d)| fpv_event(d, seed, frame, i, size) == FpvEvent::Frozen)
}

/// The auto-exposure gain of frame `frame` (product of the steps of frames 1..=frame) and
/// whether it stepped at this frame.
fn exposure_gain(seed: u64, frame: usize, position: usize, probability: f64, size: f64) -> (f64, bool) {
    let mut gain = 1.0;
    let mut stepped = false;
    if probability <= 0.0 || size <= 0.0 {
        return (gain, false);
    }
    for k in 1..=frame {
        // A separate stream (position offset by 1 << 20) so the flicker draw stays independent.
        let mut rng = degradation_rng(seed, k, position + (1 << 20));
        stepped = rng.random::<f64>() < probability;
        if stepped {
            let up = rng.random::<bool>();
            gain *= if up { 1.0 + size } else { 1.0 / (1.0 + size) };
        }
    }
    (gain, stepped)
}

fn add_noise(mut image: ImageF32, sigma: f64, rng: &mut Pcg64Mcg) -> ImageF32 {
    if sigma > 0.0 {
        for p in image.as_mut_slice() {
            *p += (sigma * standard_normal(rng)) as f32;
        }
    }
    image
}

fn scale(mut image: ImageF32, gain: f32) -> ImageF32 {
    for p in image.as_mut_slice() {
        *p *= gain;
    }
    image
}

fn snow(w: usize, h: usize, rng: &mut Pcg64Mcg) -> ImageF32 {
    let data = (0..w * h).map(|_| rng.random_range(0.0f32..255.0)).collect();
    ImageF32::from_vec(w, h, data).expect("w * h pixels")
}

fn tear(mut image: ImageF32, from_row: usize, shift: i64) -> ImageF32 {
    let w = image.width() as i64;
    for y in from_row..image.height() {
        let row: Vec<f32> = image.row(y).to_vec();
        for (x, p) in image.row_mut(y).iter_mut().enumerate() {
            let src = (x as i64 - shift).clamp(0, w - 1) as usize;
            *p = row[src];
        }
    }
    image
}

fn vignette(mut image: ImageF32, strength: f64) -> ImageF32 {
    let (w, h) = image.dimensions();
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let corner2 = (cx * cx + cy * cy).max(1e-12);
    for y in 0..h {
        let dy = y as f64 - cy;
        for (x, p) in image.row_mut(y).iter_mut().enumerate() {
            let dx = x as f64 - cx;
            *p *= (1.0 - strength * (dx * dx + dy * dy) / corner2) as f32;
        }
    }
    image
}

/// Box-filter downscale by `factor`, then bilinear upscale to the original size.
#[must_use]
pub fn low_res(image: &ImageF32, factor: f64) -> ImageF32 {
    let (w, h) = image.dimensions();
    let (lw, lh) = (
        ((w as f64 / factor).round() as usize).max(1),
        ((h as f64 / factor).round() as usize).max(1),
    );
    let (sx, sy) = (w as f64 / lw as f64, h as f64 / lh as f64);
    let mut sum = vec![0.0f64; lw * lh];
    let mut count = vec![0u32; lw * lh];
    for y in 0..h {
        let ly = (((y as f64 + 0.5) / sy) as usize).min(lh - 1);
        for (x, &p) in image.row(y).iter().enumerate() {
            let lx = (((x as f64 + 0.5) / sx) as usize).min(lw - 1);
            sum[ly * lw + lx] += f64::from(p);
            count[ly * lw + lx] += 1;
        }
    }
    let small: Vec<f32> = sum
        .iter()
        .zip(&count)
        .map(|(&s, &c)| if c > 0 { (s / f64::from(c)) as f32 } else { 0.0 })
        .collect();
    let small = ImageF32::from_vec(lw, lh, small).expect("lw * lh pixels");
    ImageF32::from_fn(w, h, |x, y| {
        let u = ((x as f64 + 0.5) / sx - 0.5).clamp(0.0, (lw - 1) as f64);
        let v = ((y as f64 + 0.5) / sy - 0.5).clamp(0.0, (lh - 1) as f64);
        small.sample_bilinear(u as f32, v as f32).unwrap_or(0.0)
    })
}

/// JPEG encode and decode at `quality` (1..=100).
pub fn jpeg_round_trip(image: &GrayImage, quality: u8) -> Result<GrayImage, GenError> {
    if !(1..=100).contains(&quality) {
        return Err(GenError::invalid(
            "jpeg.quality",
            format!("{quality}: JPEG quality must be 1..=100"),
        ));
    }
    let (w, h) = image.dimensions();
    let mut bytes = Vec::new();
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality);
    image::ImageEncoder::write_image(
        encoder,
        image.as_slice(),
        w as u32,
        h as u32,
        image::ExtendedColorType::L8,
    )
    .map_err(|e| GenError::invalid("jpeg", format!("encoding failed: {e}")))?;
    let decoded = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Jpeg)
        .decode()
        .map_err(|e| GenError::invalid("jpeg", format!("decoding failed: {e}")))?
        .into_luma8();
    Ok(GrayImage::from_vec(w, h, decoded.into_raw())?)
}
