//! Surface appearance of the frontal scenes, defined in metres on each surface.
//!
//! # Algorithm
//! Every material is a band-limited fractal sum from [`crate::noise::Fbm`], evaluated at the
//! hit's surface coordinates (a wall's east/up, a cylinder's arc length/up, the ground's
//! north/east) with the sample's footprint in metres, so octaves finer than two footprints are
//! dropped and the supersampled average does not alias (see `noise`'s module docs).
//! - wall: isotropic fBm of 1 m base wavelength, high contrast (a poster or brick-like surface);
//! - bark: anisotropic fBm stretched 3x along the trunk (vertical furrows) plus an isotropic
//!   layer of patches;
//! - painted: the same surface with about 2 gray levels of contrast, the low-texture case the
//!   frontal-obstacle paper names ("needs texture on the obstacle");
//! - ground: fBm of 2 m base wavelength, darker than the obstacles;
//! - sky: a smooth gradient of elevation only, so it carries no flow of its own.
//!
//! # Conventions
//! Intensities are gray levels in 0..=255 (f32). The footprint of a pixel is
//! `depth / f / max(|cos incidence|, 0.2)` metres (the pixel's size on a fronto-parallel plane
//! at that depth, stretched on oblique surfaces).

use crate::noise::{Fbm, sub_seed};

/// How a surface looks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Material {
    /// High-contrast wall (the TTC paper's textured wall).
    Wall,
    /// Nearly uniform painted wall.
    PaintedWall,
    /// Bark-like trunk.
    Bark,
    /// Nearly uniform painted trunk or pole.
    PaintedBark,
    /// A crate or panel obstacle (medium contrast).
    Crate,
}

/// Wall texture: 1 m base wavelength, 8 octaves down to about 8 mm; a gain of 0.75 keeps the
/// fine octaves strong, so corners for feature trackers exist at every distance.
const WALL_FBM: Fbm = Fbm {
    base_wavelength: 1.0,
    octaves: 8,
    lacunarity: 2.0,
    gain: 0.75,
};
/// Bark: wavelengths 0.5 m down to 8 mm.
const BARK_FBM: Fbm = Fbm {
    base_wavelength: 0.5,
    octaves: 6,
    lacunarity: 2.0,
    gain: 0.7,
};
/// Ground: 2 m down to 8 mm.
const GROUND_FBM: Fbm = Fbm {
    base_wavelength: 2.0,
    octaves: 8,
    lacunarity: 2.0,
    gain: 0.65,
};
/// Vertical stretch of the bark furrows.
const BARK_STRETCH: f64 = 3.0;

/// Seeded textures of one scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Textures {
    seed: u64,
}

impl Textures {
    /// Textures derived from a scene seed.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Self { seed }
    }

    /// Intensity of `material` at surface coordinates (a, b) in metres; `solid` decorrelates
    /// solids of the same material.
    #[must_use]
    #[inline]
    pub fn shade_solid(&self, material: Material, solid: u32, a: f64, b: f64, footprint: f64) -> f32 {
        let seed = sub_seed(self.seed, 1000 + u64::from(solid));
        match material {
            Material::Wall => 128.0 + 190.0 * WALL_FBM.sample(seed, a, b, footprint),
            Material::PaintedWall => 150.0 + 4.0 * WALL_FBM.sample(seed, a * 0.25, b * 0.25, footprint),
            Material::Bark => {
                // Furrows run along the trunk: coordinates across it are scaled up (and the
                // footprint with them, as the fBm filters isotropically).
                let furrows = BARK_FBM.sample(seed, a * BARK_STRETCH, b, footprint * BARK_STRETCH);
                let patches = BARK_FBM.sample(sub_seed(seed, 7), a, b, footprint);
                80.0 + 110.0 * furrows + 110.0 * patches
            }
            Material::PaintedBark => 110.0 + 4.0 * BARK_FBM.sample(seed, a * 0.25, b * 0.25, footprint),
            Material::Crate => 120.0 + 170.0 * WALL_FBM.sample(seed, a * 2.0, b * 2.0, footprint * 2.0),
        }
    }

    /// Ground intensity at (north, east).
    #[must_use]
    #[inline]
    pub fn shade_ground(&self, north: f64, east: f64, footprint: f64) -> f32 {
        95.0 + 90.0 * GROUND_FBM.sample(sub_seed(self.seed, 17), north, east, footprint)
    }

    /// Sky intensity for a world direction (north, east, down), from its elevation only.
    #[must_use]
    #[inline]
    pub fn shade_sky(dir_n: f64, dir_e: f64, dir_d: f64) -> f32 {
        let elevation_sin = -dir_d / (dir_n * dir_n + dir_e * dir_e + dir_d * dir_d).sqrt();
        (205.0 + 40.0 * elevation_sin.clamp(-1.0, 1.0)) as f32
    }
}
