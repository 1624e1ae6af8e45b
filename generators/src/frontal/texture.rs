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
//! The renderer does not evaluate the fBm per pixel: [`CachedTextures`] tabulates each
//! surface's texture into mip-mapped tiles on demand (texel (i, j) of level L is the direct
//! texture at (i, j) s_L with footprint s_L, paired with its value at footprint 2 s_L) and
//! blends the pair by the footprint between the levels (trilinear mip-mapping), caching the
//! tiles across frames. The direct functions remain the definition and the reference the
//! tiles are tested against.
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

    /// [`Self::shade_solid`] (or, for `material` `None`, [`Self::shade_ground`]) at every
    /// `(xs[i], b)`, bit for bit, with `footprint` into `out` and with twice that footprint into
    /// `coarse`, for increasing `xs` (see `fbm_row`).
    #[allow(clippy::too_many_arguments)]
    pub fn shade_row(
        &self,
        material: Option<Material>,
        solid: u32,
        xs: &[f64],
        b: f64,
        footprint: f64,
        out: &mut [f32],
        coarse: &mut [f32],
        scratch: &mut Vec<f64>,
    ) {
        let seed = sub_seed(self.seed, 1000 + u64::from(solid));
        let (out, coarse) = (&mut out[..xs.len()], &mut coarse[..xs.len()]);
        // (fBm, seed, x scale, y scale, footprint scale, offset, gain) of the main layer.
        let (fbm, layer_seed, scale, b_scale, footprint_scale, offset, gain) = match material {
            None => (&GROUND_FBM, sub_seed(self.seed, 17), 1.0, 1.0, 1.0, 95.0, 90.0),
            Some(Material::Wall) => (&WALL_FBM, seed, 1.0, 1.0, 1.0, 128.0, 190.0),
            Some(Material::PaintedWall) => (&WALL_FBM, seed, 0.25, 0.25, 1.0, 150.0, 4.0),
            Some(Material::Bark) => (&BARK_FBM, seed, BARK_STRETCH, 1.0, BARK_STRETCH, 80.0, 110.0),
            Some(Material::PaintedBark) => (&BARK_FBM, seed, 0.25, 0.25, 1.0, 110.0, 4.0),
            Some(Material::Crate) => (&WALL_FBM, seed, 2.0, 2.0, 2.0, 120.0, 170.0),
        };
        let row = if scale == 1.0 {
            xs
        } else {
            scaled(scratch, xs, scale)
        };
        let b_layer = if b_scale == 1.0 { b } else { b * b_scale };
        let footprint_layer = if footprint_scale == 1.0 {
            footprint
        } else {
            footprint * footprint_scale
        };
        fbm_row(fbm, layer_seed, row, b_layer, footprint_layer, out, coarse);
        if material == Some(Material::Bark) {
            // Bark adds an isotropic layer of patches (see `shade_solid`).
            let mut patches = vec![0.0f32; 2 * xs.len()];
            let (fine_patches, coarse_patches) = patches.split_at_mut(xs.len());
            fbm_row(
                &BARK_FBM,
                sub_seed(seed, 7),
                xs,
                b,
                footprint,
                fine_patches,
                coarse_patches,
            );
            for (v, p) in out
                .iter_mut()
                .zip(fine_patches.iter())
                .chain(coarse.iter_mut().zip(coarse_patches.iter()))
            {
                *v = offset + gain * *v + 110.0 * p;
            }
        } else {
            for v in out.iter_mut().chain(coarse.iter_mut()) {
                *v = offset + gain * *v;
            }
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

/// [`crate::noise::Fbm::sample`] at every `(xs[i], y)`, bit for bit, with `footprint` into
/// `out` and with twice that footprint into `coarse` (the octaves are shared), for a row of
/// points sharing y in increasing x (a tile's row): the per-octave constants are computed once and a
/// lattice cell's four corner gradients are hashed once for all the points inside it, instead
/// of once per point.
fn fbm_row(fbm: &Fbm, seed: u64, xs: &[f64], y: f64, footprint: f64, out: &mut [f32], coarse: &mut [f32]) {
    use crate::noise::{band_weight, fade, floor_i64, lattice_gradient, perlin_blend};
    let out = &mut out[..xs.len()];
    let coarse = &mut coarse[..xs.len()];
    out.fill(0.0);
    coarse.fill(0.0);
    for o in fbm.octaves_through(footprint) {
        let k = f64::from(o.index);
        let octave_seed = o.seed(seed);
        let inv = 1.0 / o.wavelength;
        let coarse_weight = band_weight(o.wavelength, 2.0 * footprint) * o.amplitude;
        let gy = y * inv - 0.17 * k;
        let iy = floor_i64(gy);
        let dy = gy - iy as f64;
        let sy = fade(dy);
        let mut cell = i64::MIN;
        let mut corners = [(0.0, 0.0); 4];
        for ((sum, coarse_sum), &x) in out.iter_mut().zip(coarse.iter_mut()).zip(xs) {
            let gx = x * inv + 0.31 * k;
            let ix = floor_i64(gx);
            if ix != cell {
                cell = ix;
                corners = [
                    lattice_gradient(octave_seed, ix, iy),
                    lattice_gradient(octave_seed, ix + 1, iy),
                    lattice_gradient(octave_seed, ix, iy + 1),
                    lattice_gradient(octave_seed, ix + 1, iy + 1),
                ];
            }
            let dx = gx - ix as f64;
            let g = perlin_blend(corners, dx, dy, fade(dx), sy);
            *sum += o.weight * g;
            // The coarse sum stops where its own weights reach 0, as `Fbm::sample` breaks.
            if coarse_weight != 0.0 {
                *coarse_sum += coarse_weight * g;
            }
        }
    }
    // Both sums share the normalisation (the amplitudes of every octave, summed in order).
    let norm = fbm.normalisation();
    for sum in out.iter_mut().chain(coarse.iter_mut()) {
        *sum = if norm > 0.0 { *sum / norm } else { 0.0 };
    }
}

/// `xs` times `scale`, in `scratch`.
fn scaled<'a>(scratch: &'a mut Vec<f64>, xs: &[f64], scale: f64) -> &'a [f64] {
    scratch.clear();
    scratch.extend(xs.iter().map(|&x| x * scale));
    scratch
}

/// Texel spacing of mip level 0, metres (about 2 mm: finer than half the finest octave, 7.8 mm,
/// so level 0 holds every octave at full weight).
pub const FINEST_TEXEL_M: f64 = 1.0 / 512.0;
/// Number of mip levels: level L has texels `FINEST_TEXEL_M * 2^L` apart (up to 16 m, beyond
/// the coarsest octave's band limit, where every texture is its mean).
pub const MIP_LEVELS: usize = 14;
/// Texels along a tile's side (a power of two), plus one apron texel shared with the next
/// tile so that every bilinear lookup reads one tile.
const TILE_TEXELS: usize = 32;
const TILE_SHIFT: u32 = TILE_TEXELS.trailing_zeros();
const TILE_STRIDE: usize = TILE_TEXELS + 1;
/// Bound on the cached tiles (about 8.7 kB each, 36 MB in all; a 640x480 trees frame uses about
/// 860 and each further frame of a flight about 35 more); the cache is emptied when it is
/// full.
const MAX_CACHED_TILES: usize = 4096;
/// 1 / texel spacing of each level.
const INV_TEXEL_SPACING: [f64; MIP_LEVELS] = {
    let mut inv = [0.0; MIP_LEVELS];
    let mut level = 0;
    while level < MIP_LEVELS {
        inv[level] = 1.0 / (FINEST_TEXEL_M * (1u64 << level) as f64);
        level += 1;
    }
    inv
};
/// The surface id of the ground in the cache (solids use their index).
pub const GROUND_SURFACE: u32 = u32::MAX;

/// One tile: `surface`'s texels (i, j) for i in [32 i0, 32 i0 + 32], likewise j, at `level`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct TileKey {
    surface: u32,
    level: u32,
    i: i32,
    j: i32,
}

impl TileKey {
    /// A cheap well-mixed hash (the key is trusted, so no DoS-resistant hashing is needed).
    #[inline]
    fn mix(&self) -> u64 {
        let a = (u64::from(self.surface) << 32 | u64::from(self.level)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let b = ((self.i as u32 as u64) << 32 | u64::from(self.j as u32)).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
        let z = a ^ b.rotate_left(29);
        z ^ (z >> 32)
    }
}

/// Hasher for [`TileKey`]: the key hashes itself with [`TileKey::mix`].
#[derive(Default)]
struct TileHasher(u64);

impl std::hash::Hasher for TileHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0100_0000_01B3);
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = v;
    }
}

impl std::hash::Hash for TileKeyHash {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        state.write_u64(self.0.mix());
    }
}

/// [`TileKey`] hashed by [`TileKey::mix`] alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct TileKeyHash(TileKey);

type TileMap =
    std::collections::HashMap<TileKeyHash, std::sync::Arc<[f32]>, std::hash::BuildHasherDefault<TileHasher>>;

/// Log2 of a positive finite `x`, piecewise linear between powers of two (exact at them,
/// continuous and increasing): enough to blend mip levels, without a libm call.
#[inline]
fn approx_log2(x: f64) -> f64 {
    let bits = x.to_bits();
    let exponent = ((bits >> 52) & 0x7FF) as i64 - 1023;
    let mantissa = (bits & ((1u64 << 52) - 1)) as f64 * (1.0 / (1u64 << 52) as f64);
    exponent as f64 + mantissa
}

/// The arithmetic half of a lookup ([`CachedTextures::shade`]) at surface coordinates (a, b)
/// with a footprint: the mip level and blend, the texel-grid coordinates and their floors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TexelCoords {
    pub level: u32,
    pub frac: f32,
    pub u: f64,
    pub v: f64,
    pub u_floor: f64,
    pub v_floor: f64,
}

/// [`TexelCoords`] of a lookup: `CachedTextures::shade`'s expressions, branch-free, with the
/// level's texel spacing as the power of two it is and `f64::floor` (equal to the integer floor
/// on the texel grid's range), so a loop of it vectorises.
#[must_use]
#[inline(always)]
pub fn texel_coords(a: f64, b: f64, footprint: f64) -> TexelCoords {
    let log2 = approx_log2(footprint / FINEST_TEXEL_M).min((MIP_LEVELS - 1) as f64);
    let lf = if footprint > FINEST_TEXEL_M { log2 } else { 0.0 };
    let level = lf as i32;
    let frac = (lf - f64::from(level)) as f32;
    // INV_TEXEL_SPACING[level] = 2^(9 - level) exactly (FINEST_TEXEL_M = 2^-9).
    let inv_spacing = f64::from_bits(((1023 + 9 - level) as u64) << 52);
    let (u, v) = (a * inv_spacing, b * inv_spacing);
    TexelCoords {
        level: level as u32,
        frac,
        u,
        v,
        u_floor: u.floor(),
        v_floor: v.floor(),
    }
}

/// The textures of one scene's surfaces, prefiltered into mip-mapped tiles built on demand.
///
/// # Algorithm
/// Texel (i, j) of mip level L of a surface is the direct texture ([`Textures::shade_solid`],
/// [`Textures::shade_ground`]) at surface coordinates (i s, j s) band-limited by a footprint of
/// s = [`FINEST_TEXEL_M`] 2^L: the octaves the level keeps are at least two texels long, so
/// the texels sample them above Nyquist. Each texel also holds the texture at footprint 2 s
/// (the next level's band limit) at the same point. A lookup with footprint F takes level
/// L = floor(log2(F / s_0)), blends each of the four texels around the point from its first to
/// its second value by the fraction log2(F / s_0) - L, and interpolates bilinearly: trilinear
/// mip-mapping (Williams, "Pyramidal parametrics", SIGGRAPH 1983) with the coarser level
/// sampled on the finer grid, so one tile is read. It is the tabulated equivalent of the direct
/// texture's octave weights. The direct texture costs one gradient noise per octave per
/// pixel; a lookup costs eight texel reads once its tiles exist. Tiles are built a row at a
/// time by [`Textures::shade_row`], which shares the lattice hashing between the texels.
///
/// # Determinism
/// A tile is a pure function of its key (surface, level, tile position), so the bytes do not
/// depend on which thread builds it first, on the order of lookups, or on eviction (the
/// bounded cache is emptied when full and tiles are rebuilt identically).
pub struct CachedTextures {
    textures: Textures,
    materials: Vec<Material>,
    tiles: std::sync::RwLock<TileMap>,
}

impl Clone for CachedTextures {
    /// The same textures with an empty cache (the tiles are rebuilt on demand, identically).
    fn clone(&self) -> Self {
        Self::new(self.textures, self.materials.clone())
    }
}

impl std::fmt::Debug for CachedTextures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CachedTextures")
            .field("textures", &self.textures)
            .field("materials", &self.materials)
            .field("cached_tiles", &self.cached_tiles())
            .finish()
    }
}

/// Per-thread memory of recently used tiles (direct-mapped by key), so most lookups skip the
/// shared map: consecutive pixels and rows read the same tiles.
pub struct TileCursor {
    slots: [Option<(TileKey, std::sync::Arc<[f32]>)>; CURSOR_SLOTS],
    /// The slot of the last lookup, checked before hashing (a pixel usually reads the tile its
    /// neighbour read).
    last: usize,
}

const CURSOR_SLOTS: usize = 256;

impl Default for TileCursor {
    fn default() -> Self {
        Self {
            slots: std::array::from_fn(|_| None),
            last: 0,
        }
    }
}

impl CachedTextures {
    /// Cached textures of `materials` (one per solid) under `textures`' seed.
    #[must_use]
    pub fn new(textures: Textures, materials: Vec<Material>) -> Self {
        Self {
            textures,
            materials,
            tiles: std::sync::RwLock::new(TileMap::default()),
        }
    }

    /// The direct (uncached) texture of `surface` (a solid index or [`GROUND_SURFACE`]).
    #[must_use]
    #[inline]
    pub fn shade_direct(&self, surface: u32, a: f64, b: f64, footprint: f64) -> f32 {
        match self.materials.get(surface as usize) {
            Some(&material) => self.textures.shade_solid(material, surface, a, b, footprint),
            None => self.textures.shade_ground(a, b, footprint),
        }
    }

    /// Number of tiles in the cache.
    #[must_use]
    pub fn cached_tiles(&self) -> usize {
        self.tiles.read().map_or(0, |t| t.len())
    }

    /// The prefiltered texture of `surface` at surface coordinates (a, b) metres seen through
    /// a footprint of `footprint` metres (see the type's docs).
    #[must_use]
    #[inline(always)]
    pub fn shade(&self, surface: u32, a: f64, b: f64, footprint: f64, cursor: &mut TileCursor) -> f32 {
        let lf = if footprint > FINEST_TEXEL_M {
            approx_log2(footprint / FINEST_TEXEL_M).min((MIP_LEVELS - 1) as f64)
        } else {
            0.0
        };
        // lf is in [0, MIP_LEVELS - 1]: the conversion through i32 is the same truncation, in
        // fewer instructions than a saturating conversion to usize.
        let level = lf as i32 as usize;
        let frac = (lf - level as f64) as f32;
        self.bilinear(surface, level, a, b, frac, cursor)
    }

    /// Bilinear sample of `level` with each texel blended `frac` of the way to its value at
    /// the next level's footprint (trilinear filtering with one tile read).
    #[inline(always)]
    fn bilinear(
        &self,
        surface: u32,
        level: usize,
        a: f64,
        b: f64,
        frac: f32,
        cursor: &mut TileCursor,
    ) -> f32 {
        let inv_spacing = INV_TEXEL_SPACING[level];
        let (u, v) = (a * inv_spacing, b * inv_spacing);
        let (iu, iv) = (crate::noise::floor_i64(u), crate::noise::floor_i64(v));
        let (fu, fv) = ((u - iu as f64) as f32, (v - iv as f64) as f32);
        self.bilinear_cell(surface, level, iu, iv, fu, fv, frac, cursor)
    }

    /// [`Self::shade`] from its arithmetic half done beforehand ([`texel_coords`], which
    /// vectorises): the same value.
    #[must_use]
    #[inline(always)]
    pub fn shade_at(&self, surface: u32, coords: &TexelCoords, cursor: &mut TileCursor) -> f32 {
        let (iu, iv) = (coords.u_floor as i64, coords.v_floor as i64);
        let (fu, fv) = (
            (coords.u - coords.u_floor) as f32,
            (coords.v - coords.v_floor) as f32,
        );
        self.bilinear_cell(
            surface,
            coords.level as usize,
            iu,
            iv,
            fu,
            fv,
            coords.frac,
            cursor,
        )
    }

    /// The bilinear blend of texel cell (iu, iv) of `level` at fractions (fu, fv), each texel
    /// blended `frac` of the way to its next-level value.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn bilinear_cell(
        &self,
        surface: u32,
        level: usize,
        iu: i64,
        iv: i64,
        fu: f32,
        fv: f32,
        frac: f32,
        cursor: &mut TileCursor,
    ) -> f32 {
        let key = TileKey {
            surface,
            level: level as u32,
            i: (iu >> TILE_SHIFT).clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
            j: (iv >> TILE_SHIFT).clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
        };
        let tile = self.tile(key, cursor);
        let (lu, lv) = (
            (iu & (TILE_TEXELS as i64 - 1)) as usize,
            (iv & (TILE_TEXELS as i64 - 1)) as usize,
        );
        // Texel pairs (this level's footprint, twice it), two neighbours per row.
        let at = |row: usize| {
            let start = 2 * (row * TILE_STRIDE + lu);
            let p = &tile[start..start + 4];
            (p[0] + (p[1] - p[0]) * frac, p[2] + (p[3] - p[2]) * frac)
        };
        let ((t0, t1), (b0, b1)) = (at(lv), at(lv + 1));
        let top = t0 + (t1 - t0) * fu;
        let bottom = b0 + (b1 - b0) * fu;
        top + (bottom - top) * fv
    }

    /// The tile of `key`, from the cursor, the shared map, or built.
    #[inline(always)]
    fn tile<'c>(&self, key: TileKey, cursor: &'c mut TileCursor) -> &'c [f32] {
        let last = cursor.last & (CURSOR_SLOTS - 1);
        let slot = if matches!(&cursor.slots[last], Some((k, _)) if *k == key) {
            last
        } else {
            let slot = (key.mix() as usize) & (CURSOR_SLOTS - 1);
            if !matches!(&cursor.slots[slot], Some((k, _)) if *k == key) {
                let tile = self.shared_tile(key);
                cursor.slots[slot] = Some((key, tile));
            }
            cursor.last = slot;
            slot
        };
        match &cursor.slots[slot] {
            Some((_, tile)) => tile,
            None => &[],
        }
    }

    fn shared_tile(&self, key: TileKey) -> std::sync::Arc<[f32]> {
        if let Ok(map) = self.tiles.read()
            && let Some(tile) = map.get(&TileKeyHash(key))
        {
            return tile.clone();
        }
        let tile: std::sync::Arc<[f32]> = self.build_tile(key).into();
        if let Ok(mut map) = self.tiles.write() {
            if map.len() >= MAX_CACHED_TILES {
                map.clear();
            }
            map.insert(TileKeyHash(key), tile.clone());
        }
        tile
    }

    /// The texels of one tile (row-major, `TILE_STRIDE` per row), each the pair of the direct
    /// texture at the level's footprint and at twice it.
    fn build_tile(&self, key: TileKey) -> Vec<f32> {
        let spacing = FINEST_TEXEL_M * f64::from(1u32 << key.level);
        let (i0, j0) = (i64::from(key.i) << TILE_SHIFT, i64::from(key.j) << TILE_SHIFT);
        let material = self.materials.get(key.surface as usize).copied();
        let xs: Vec<f64> = (0..TILE_STRIDE as i64)
            .map(|di| (i0 + di) as f64 * spacing)
            .collect();
        let mut texels = vec![0.0f32; 2 * TILE_STRIDE * TILE_STRIDE];
        let (mut fine, mut coarse) = (vec![0.0f32; TILE_STRIDE], vec![0.0f32; TILE_STRIDE]);
        let mut scratch = Vec::with_capacity(TILE_STRIDE);
        for (dj, row) in texels.chunks_exact_mut(2 * TILE_STRIDE).enumerate() {
            let b = (j0 + dj as i64) as f64 * spacing;
            self.textures.shade_row(
                material,
                key.surface,
                &xs,
                b,
                spacing,
                &mut fine,
                &mut coarse,
                &mut scratch,
            );
            for ((pair, &f), &c) in row.chunks_exact_mut(2).zip(&fine).zip(&coarse) {
                pair[0] = f;
                pair[1] = c;
            }
        }
        texels
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn textures() -> CachedTextures {
        CachedTextures::new(
            Textures::new(7),
            vec![
                Material::Wall,
                Material::Bark,
                Material::PaintedWall,
                Material::Crate,
            ],
        )
    }

    #[test]
    fn approx_log2_is_exact_at_powers_of_two_and_increasing() {
        for k in -20..20 {
            assert_eq!(approx_log2(2f64.powi(k)), f64::from(k));
        }
        let mut last = f64::NEG_INFINITY;
        for i in 1..10_000 {
            let l = approx_log2(f64::from(i) * 0.013);
            assert!(l > last && (l - (f64::from(i) * 0.013).log2()).abs() < 0.09);
            last = l;
        }
    }

    /// The row evaluation is the pointwise texture bit for bit, for every material.
    #[test]
    fn rows_equal_the_pointwise_texture() {
        let t = Textures::new(11);
        let (mut out, mut coarse) = (vec![0.0f32; 64], vec![0.0f32; 64]);
        let mut scratch = Vec::new();
        let materials = [
            None,
            Some(Material::Wall),
            Some(Material::PaintedWall),
            Some(Material::Bark),
            Some(Material::PaintedBark),
            Some(Material::Crate),
        ];
        for (m, material) in materials.into_iter().enumerate() {
            for (footprint, spacing, x0, b) in [
                (0.0, 0.003, -1.2, 0.7),
                (0.01, 0.01, 13.0, -2.2),
                (0.2, 0.09, -500.0, 3.3),
            ] {
                let xs: Vec<f64> = (0..64).map(|i| x0 + f64::from(i) * spacing).collect();
                t.shade_row(
                    material,
                    m as u32,
                    &xs,
                    b,
                    footprint,
                    &mut out,
                    &mut coarse,
                    &mut scratch,
                );
                for ((&x, &v), &c) in xs.iter().zip(&out).zip(&coarse) {
                    let direct = |f: f64| match material {
                        Some(mat) => t.shade_solid(mat, m as u32, x, b, f),
                        None => t.shade_ground(x, b, f),
                    };
                    let at = format!("{material:?} at ({x}, {b}) footprint {footprint}");
                    assert_eq!(v.to_bits(), direct(footprint).to_bits(), "{at}");
                    assert_eq!(c.to_bits(), direct(2.0 * footprint).to_bits(), "{at}, coarse");
                }
            }
        }
    }

    /// At a level's own footprint and on its lattice, a lookup is the direct texture exactly.
    #[test]
    fn tiles_hold_the_direct_texture_on_their_lattice() {
        let tex = textures();
        let mut cursor = TileCursor::default();
        for surface in [0, 1, 2, 3, GROUND_SURFACE] {
            for level in [0usize, 3, 7] {
                let spacing = FINEST_TEXEL_M * f64::from(1u32 << level);
                for (i, j) in [(0i64, 0i64), (5, -3), (-70, 41), (31, 32), (1000, -999)] {
                    let (a, b) = (i as f64 * spacing, j as f64 * spacing);
                    assert_eq!(
                        tex.shade(surface, a, b, spacing, &mut cursor),
                        tex.shade_direct(surface, a, b, spacing),
                        "surface {surface} level {level} texel ({i}, {j})"
                    );
                }
            }
        }
    }

    /// Between texels and levels the lookup stays well within the texture's own variation
    /// over one footprint, so it does not change the look.
    #[test]
    fn lookups_follow_the_direct_texture() {
        let tex = textures();
        let mut cursor = TileCursor::default();
        for surface in [0, 1, GROUND_SURFACE] {
            let (mut error, mut variation) = (0.0f64, 0.0f64);
            for k in 0..4000 {
                let kf = f64::from(k);
                let (a, b) = (
                    (kf * 0.618_034).fract() * 7.0 - 3.0,
                    (kf * 0.414_214).fract() * 5.0,
                );
                let footprint = 0.003 * 2f64.powf((kf * 0.302_775).fract() * 6.0);
                let direct = tex.shade_direct(surface, a, b, footprint);
                let neighbour = tex.shade_direct(surface, a + footprint, b, footprint);
                error += f64::from((tex.shade(surface, a, b, footprint, &mut cursor) - direct).abs());
                variation += f64::from((neighbour - direct).abs());
            }
            assert!(
                error < 0.5 * variation,
                "surface {surface}: error {error} vs variation {variation}"
            );
            assert!(variation > 4000.0, "surface {surface} is textured: {variation}");
        }
    }

    /// A lookup from [`texel_coords`] (plain and in a dispatched loop) is the lookup, bit for
    /// bit, at footprints below the finest texel, across the levels and beyond the coarsest,
    /// at negative coordinates and on texel and tile edges.
    #[test]
    fn prepared_lookups_equal_the_lookups() {
        struct Coords<'a>(&'a [(f64, f64, f64)], &'a mut Vec<TexelCoords>);
        impl pulp::WithSimd for Coords<'_> {
            type Output = ();
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, _simd: S) {
                for (c, &(a, b, f)) in self.1.iter_mut().zip(self.0) {
                    *c = texel_coords(a, b, f);
                }
            }
        }
        let tex = textures();
        let mut cursor = TileCursor::default();
        let mut points = Vec::new();
        for k in 0..6000 {
            let kf = f64::from(k);
            let footprint = 1e-4 * 2f64.powf((kf * 0.302_775).fract() * 20.0);
            let (a, b) = (
                (kf * 0.618_034).fract() * 40.0 - 20.0,
                (kf * 0.414_214).fract() * 30.0 - 9.0,
            );
            points.push((a, b, footprint));
        }
        // Exactly on texel and tile edges of level 0 and 3, and at the level bounds.
        for (i, f) in [FINEST_TEXEL_M, FINEST_TEXEL_M * 8.0, 0.5 * FINEST_TEXEL_M, 100.0]
            .into_iter()
            .enumerate()
        {
            for j in -40..40 {
                let edge = f64::from(j) * f.max(FINEST_TEXEL_M) * if i == 1 { 32.0 } else { 1.0 };
                points.push((edge, -edge, f));
            }
        }
        let mut dispatched = vec![TexelCoords::default(); points.len()];
        pulp::Arch::new().dispatch(Coords(&points, &mut dispatched));
        for (surface, (&(a, b, f), coords)) in [0, 1, GROUND_SURFACE]
            .iter()
            .cycle()
            .zip(points.iter().zip(&dispatched))
        {
            assert_eq!(*coords, texel_coords(a, b, f), "({a}, {b}, {f})");
            assert_eq!(
                tex.shade_at(*surface, coords, &mut cursor).to_bits(),
                tex.shade(*surface, a, b, f, &mut cursor).to_bits(),
                "surface {surface} at ({a}, {b}) footprint {f}"
            );
        }
    }

    /// Tiles are pure functions of their keys: the order of lookups, other threads' cursors
    /// and emptying the cache do not change a value.
    #[test]
    fn values_do_not_depend_on_lookup_order_or_eviction() {
        let points: Vec<(u32, f64, f64, f64)> = (0..500)
            .map(|k| {
                let kf = f64::from(k);
                (
                    [0, 1, GROUND_SURFACE][k as usize % 3],
                    (kf * 0.618_034).fract() * 40.0 - 20.0,
                    (kf * 0.414_214).fract() * 9.0,
                    0.002 * 2f64.powf((kf * 0.302_775).fract() * 9.0),
                )
            })
            .collect();
        let forward = textures();
        let mut cursor = TileCursor::default();
        let a: Vec<f32> = points
            .iter()
            .map(|&(s, x, y, f)| forward.shade(s, x, y, f, &mut cursor))
            .collect();
        let backward = textures();
        let mut cursor = TileCursor::default();
        let mut b: Vec<f32> = points
            .iter()
            .rev()
            .map(|&(s, x, y, f)| backward.shade(s, x, y, f, &mut cursor))
            .collect();
        b.reverse();
        assert_eq!(a, b);
        if let Ok(mut map) = backward.tiles.write() {
            map.clear();
        }
        let mut cursor = TileCursor::default();
        let c: Vec<f32> = points
            .iter()
            .map(|&(s, x, y, f)| backward.shade(s, x, y, f, &mut cursor))
            .collect();
        assert_eq!(a, c);
        assert!(backward.cached_tiles() > 0 && backward.cached_tiles() <= MAX_CACHED_TILES);
    }
}
