//! Rasterisation helpers: the supersampling pattern and a tiled, mip-mapped cache of a ground
//! texture.
//!
//! # The texture cache
//! A [`GroundTexture`] is an analytic albedo in world metres that can be evaluated at any
//! point through a given pixel footprint (band-limited, see [`crate::noise`]). Evaluating it per
//! sample is slow, so [`MipTextureCache`] stores it as a mip pyramid: level `L` holds texels
//! spaced `s_L = BASE_TEXEL_M * 2^L` metres apart, texel (i, j) being the texture at world
//! (i s_L, j s_L) through a footprint of `s_L` (so each level is band-limited at its own
//! Nyquist rate, as a mip map built by prefiltering should be). Levels are cut into tiles of
//! `TILE` x `TILE` texels plus a one-texel apron, so a bilinear lookup never crosses a tile.
//! A lookup through footprint `fp` blends bilinear samples of levels floor(l) and floor(l)+1
//! with l = log2(fp / BASE_TEXEL_M) (trilinear filtering, Williams, "Pyramidal Parametrics",
//! SIGGRAPH 1983). The ground renderer picks its levels itself ([`lod_of_ratio`]) and reads
//! whole tiles ([`MipTextureCache::tile_handle`]).
//!
//! Tiles are built on demand, a whole tile at once through [`GroundTexture::fill`] (which a
//! texture may override to share work between the texels of a tile, with the same values as
//! its per-point [`GroundTexture::albedo`]). Tile content is a pure function of (texture,
//! level, tile index),
//! so the rendered bytes never depend on which thread built a tile first or on what was
//! evicted. The cache is bounded: at most `capacity_tiles` tiles (default
//! [`DEFAULT_CAPACITY_TILES`], about 69 MB of `f32`), evicting the least recently used tile of
//! a shard when a shard is full. It is safe to use from many threads at once (sharded mutexes);
//! each rendering thread keeps a [`TileMemo`] (a direct map of the tiles of a 16 x 16 block, per
//! level parity) so most lookups take no lock.
//!
//! # Supersampling
//! [`sample_offsets`] gives `n` sub-pixel offsets in (-0.5, 0.5)^2: a regular k x k grid when
//! n = k^2, else the R2 low-discrepancy sequence (Roberts 2018), both box-filtered by averaging.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

pub use crate::noise::Grid;

/// An albedo defined in world metres (north, east), intensities 0..=255.
pub trait GroundTexture: Send + Sync {
    /// The albedo at world (north, east) metres as seen through a footprint of `footprint_m`
    /// metres: detail finer than about two footprints must be filtered out.
    fn albedo(&self, north: f64, east: f64, footprint_m: f64) -> f32;

    /// The albedo at every point of `grid` (row i at north `grid.x(i)`, column j at east
    /// `grid.y(j)`) through `footprint_m`, into `out` (row-major, `rows * cols`): the same
    /// values as [`GroundTexture::albedo`]. Textures override it to share work between the
    /// points of a tile.
    fn fill(&self, grid: &Grid, footprint_m: f64, out: &mut [f32]) {
        for (i, row) in out.chunks_exact_mut(grid.cols.max(1)).take(grid.rows).enumerate() {
            let north = grid.x(i);
            for (j, v) in row.iter_mut().enumerate() {
                *v = self.albedo(north, grid.y(j), footprint_m);
            }
        }
    }
}

/// Texels per tile side (the stored tile has one more texel on each axis, the apron).
pub const TILE: usize = 64;
/// Texel spacing of mip level 0, metres. 12.5 cm: a 640x360 pixel of the paper's view (100 m,
/// 60 deg) sees 18 cm and uses levels 0 and 1; a 1280x720 pixel sees 9 cm and reads level 0
/// magnified (by 1.4), so ground detail finer than about 25 cm is not drawn at that size. The
/// cost of building the texture grows as the inverse square of this spacing (6.25 cm cost four
/// times as much per frame of flight), which is what sets it.
pub const BASE_TEXEL_M: f64 = 1.0 / 8.0;
/// Number of mip levels; the coarsest texel is `BASE_TEXEL_M * 2^(LEVELS-1)` = 4 km.
pub const LEVELS: usize = 16;
/// Default bound of the cache in tiles: 4096 tiles x 65 x 65 x 4 bytes = 69 MB (a 1280x720
/// view at 100 m needs about 200 tiles of 8 m).
pub const DEFAULT_CAPACITY_TILES: usize = 4096;
const SHARDS: usize = 64;
const STRIDE: usize = TILE + 1;

/// Identifies a tile: mip level and tile indices along north and east.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TileKey {
    pub level: u8,
    pub tile_north: i64,
    pub tile_east: i64,
}

/// Texels of a stored tile (with its apron): `(TILE + 1)^2`.
pub const TILE_TEXELS: usize = STRIDE * STRIDE;

/// The texels of one tile, row-major with stride `TILE + 1` (a fixed size, so indexing with a
/// clamped index needs no bounds check).
pub type TileData = [f32; TILE_TEXELS];

type Tile = Arc<TileData>;

#[derive(Default)]
struct Shard {
    tiles: HashMap<TileKey, (Tile, u64)>,
    clock: u64,
}

/// A bounded, thread-safe, tiled mip-map cache of a [`GroundTexture`].
pub struct MipTextureCache {
    texture: Box<dyn GroundTexture>,
    shards: Vec<Mutex<Shard>>,
    capacity_per_shard: usize,
}

/// A per-thread memo of recently used tiles (lock-free fast path). It is direct-mapped on
/// (level mod 2, tile north mod 16, tile east mod 16): the two levels of a trilinear lookup
/// and any 16 x 16 block of tiles never evict each other, so a row of a 1280x720 view (about
/// 15 tiles across) finds the tiles the row above fetched, and a hit costs one compare. (With
/// only the parities, every tile change along a row went to the shared cache's lock.)
pub struct TileMemo {
    entries: Box<[Option<(TileKey, Tile)>]>,
}

/// Tiles per axis of the memo's direct map (a power of two).
const MEMO_SIDE: usize = 16;

impl Default for TileMemo {
    fn default() -> Self {
        Self {
            entries: (0..2 * MEMO_SIDE * MEMO_SIDE).map(|_| None).collect(),
        }
    }
}

impl TileMemo {
    /// The entry of `key` in the direct map.
    #[inline(always)]
    fn slot_of(key: &TileKey) -> usize {
        let mask = MEMO_SIDE as i64 - 1;
        usize::from(key.level & 1)
            | ((key.tile_east & mask) as usize) << 1
            | ((key.tile_north & mask) as usize) << (1 + MEMO_SIDE.trailing_zeros())
    }
}

impl MipTextureCache {
    /// A cache of `texture` holding at most [`DEFAULT_CAPACITY_TILES`] tiles.
    #[must_use]
    pub fn new(texture: Box<dyn GroundTexture>) -> Self {
        Self::with_capacity(texture, DEFAULT_CAPACITY_TILES)
    }

    /// A cache holding at most about `capacity_tiles` tiles (rounded up to a multiple of the
    /// shard count, at least one per shard).
    #[must_use]
    pub fn with_capacity(texture: Box<dyn GroundTexture>, capacity_tiles: usize) -> Self {
        Self {
            texture,
            shards: (0..SHARDS).map(|_| Mutex::new(Shard::default())).collect(),
            capacity_per_shard: capacity_tiles.div_ceil(SHARDS).max(1),
        }
    }

    /// The texture behind the cache.
    #[must_use]
    pub fn texture(&self) -> &dyn GroundTexture {
        self.texture.as_ref()
    }

    /// Number of tiles currently held.
    #[must_use]
    pub fn len(&self) -> usize {
        self.shards.iter().map(|s| lock(s).tiles.len()).sum()
    }

    /// Whether the cache holds no tile.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Texel spacing of a level, metres.
    #[must_use]
    #[inline]
    pub fn texel_size(level: usize) -> f64 {
        BASE_TEXEL_M * (1u64 << level) as f64
    }

    /// Builds a tile: a pure function of (texture, key).
    fn build_tile(&self, key: TileKey) -> Tile {
        let s = Self::texel_size(usize::from(key.level));
        // Texel positions are integers times a power of two: exact, however they are summed.
        let grid = Grid {
            x0: (key.tile_north * TILE as i64) as f64 * s,
            y0: (key.tile_east * TILE as i64) as f64 * s,
            step: s,
            rows: STRIDE,
            cols: STRIDE,
        };
        let mut data = Box::new([0.0f32; TILE_TEXELS]);
        self.texture.fill(&grid, s, &mut data[..]);
        Arc::from(data)
    }

    /// The tile for `key`, from the memo, the shared cache, or built now. The memo keeps the
    /// tile alive, so the slice is borrowed from it (no reference-count traffic per lookup).
    #[inline]
    fn tile<'m>(&self, key: TileKey, memo: &'m mut TileMemo) -> &'m [f32] {
        // In range: the slot is masked to the map's size.
        let entry = &mut memo.entries[TileMemo::slot_of(&key)];
        if !matches!(entry, Some((k, _)) if *k == key) {
            *entry = Some((key, self.shared_tile(key)));
        }
        match entry {
            Some((_, t)) => &t[..],
            None => &[],
        }
    }

    /// The tile for `key` as a shared handle (memo, shared cache, or built now), for callers
    /// that keep a tile across many lookups: texel (i, j) of the tile (i along north, j along
    /// east, both in 0..=TILE) is at index `i * (TILE + 1) + j`.
    #[must_use]
    pub fn tile_handle(&self, key: TileKey, memo: &mut TileMemo) -> Arc<TileData> {
        // In range: the slot is masked to the map's size.
        let entry = &mut memo.entries[TileMemo::slot_of(&key)];
        match entry {
            Some((k, t)) if *k == key => Arc::clone(t),
            _ => {
                let t = self.shared_tile(key);
                *entry = Some((key, Arc::clone(&t)));
                t
            }
        }
    }

    /// The tile for `key` from the shared cache, built and inserted when absent.
    fn shared_tile(&self, key: TileKey) -> Tile {
        let shard_index = shard_of(&key);
        let found = {
            let mut shard = lock(&self.shards[shard_index]);
            shard.clock += 1;
            let now = shard.clock;
            shard.tiles.get_mut(&key).map(|(t, used)| {
                *used = now;
                Arc::clone(t)
            })
        };
        if let Some(t) = found {
            return t;
        }
        // Built outside the lock; if another thread raced us, both built identical content,
        // and the first one inserted is kept.
        let built = self.build_tile(key);
        let mut shard = lock(&self.shards[shard_index]);
        shard.clock += 1;
        let now = shard.clock;
        if !shard.tiles.contains_key(&key) && shard.tiles.len() >= self.capacity_per_shard {
            let oldest = shard
                .tiles
                .iter()
                .min_by_key(|(_, (_, used))| *used)
                .map(|(k, _)| *k);
            if let Some(oldest) = oldest {
                shard.tiles.remove(&oldest);
            }
        }
        let entry = shard.tiles.entry(key).or_insert((built, now));
        entry.1 = now;
        Arc::clone(&entry.0)
    }

    /// Bilinear sample of one level at texel coordinates (u, v) of that level.
    #[inline]
    fn sample_level(&self, level: usize, u: f64, v: f64, memo: &mut TileMemo) -> f32 {
        let (i, j) = (crate::noise::floor_i64(u), crate::noise::floor_i64(v));
        let (fu, fv) = (i as f64, j as f64);
        let (wu, wv) = ((u - fu) as f32, (v - fv) as f32);
        // TILE is a power of two: the Euclidean quotient and remainder are a shift and a mask.
        const SHIFT: u32 = TILE.trailing_zeros();
        const MASK: i64 = TILE as i64 - 1;
        let key = TileKey {
            level: level as u8,
            tile_north: i >> SHIFT,
            tile_east: j >> SHIFT,
        };
        let (li, lj) = ((i & MASK) as usize, (j & MASK) as usize);
        let tile = self.tile(key, memo);
        let at = li * STRIDE + lj;
        let Some(quad) = tile.get(at..at + STRIDE + 2) else {
            return 0.0;
        };
        let (a, b) = (quad[0], quad[1]);
        let (c, d) = (quad[STRIDE], quad[STRIDE + 1]);
        let top = a + (b - a) * wv;
        let bottom = c + (d - c) * wv;
        top + (bottom - top) * wu
    }

    /// Bilinear sample of level `level` at world (north, east) metres (the plain reference of
    /// the renderer's per-sample lookup).
    #[must_use]
    pub fn sample_level_at(&self, level: usize, north: f64, east: f64, memo: &mut TileMemo) -> f32 {
        let inv = (1.0 / BASE_TEXEL_M) / (1u64 << level) as f64;
        self.sample_level(level, north * inv, east * inv, memo)
    }

    /// The mip level (integer part and blend fraction) for a footprint of `footprint_m`.
    #[must_use]
    #[inline]
    pub fn level_of(footprint_m: f64) -> Lod {
        let l = (footprint_m / BASE_TEXEL_M)
            .max(1.0)
            .log2()
            .min((LEVELS - 1) as f64);
        let level = l.floor() as usize;
        Lod {
            level,
            frac: (l - level as f64) as f32,
        }
    }

    /// Trilinear sample at world (north, east) at a precomputed level of detail.
    #[must_use]
    #[inline]
    pub fn sample_lod(&self, north: f64, east: f64, lod: Lod, memo: &mut TileMemo) -> f32 {
        // Texel coordinates of the level; the next level's are exactly half (powers of two).
        let inv = (1.0 / BASE_TEXEL_M) / (1u64 << lod.level) as f64;
        let (u, v) = (north * inv, east * inv);
        let a = self.sample_level(lod.level, u, v, memo);
        if lod.frac <= 1e-4 || lod.level + 1 >= LEVELS {
            return a;
        }
        let b = self.sample_level(lod.level + 1, u * 0.5, v * 0.5, memo);
        a + (b - a) * lod.frac
    }

    /// Trilinear sample at world (north, east) through a footprint of `footprint_m` metres.
    #[must_use]
    pub fn sample(&self, north: f64, east: f64, footprint_m: f64, memo: &mut TileMemo) -> f32 {
        self.sample_lod(north, east, Self::level_of(footprint_m), memo)
    }
}

/// The level of detail for a footprint of `ratio` level-0 texels, in `f32` without a libm
/// call: the level is floor(log2 ratio) (the float's exponent, exact), the blend fraction the
/// mantissa minus one, a piecewise-linear log2 that is continuous and monotone across levels
/// (it differs from the exact fraction by at most 0.086). Ratios below 1 give level 0, frac 0.
#[must_use]
#[inline]
pub fn lod_of_ratio(ratio: f32) -> (u32, f32) {
    let r = ratio.clamp(1.0, (1u32 << (LEVELS - 1)) as f32);
    let bits = r.to_bits();
    let level = (bits >> 23).saturating_sub(127);
    let mantissa = f32::from_bits((bits & 0x007F_FFFF) | 0x3F80_0000);
    (level, mantissa - 1.0)
}

/// A level of detail: blend `frac` of level `level + 1` into level `level`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lod {
    pub level: usize,
    pub frac: f32,
}

fn lock(m: &Mutex<Shard>) -> std::sync::MutexGuard<'_, Shard> {
    // A panic while holding the lock cannot leave a shard inconsistent (inserts are atomic
    // from the map's view), so a poisoned lock is still usable.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn shard_of(key: &TileKey) -> usize {
    let h = crate::noise::hash2(u64::from(key.level), key.tile_north, key.tile_east);
    (h % SHARDS as u64) as usize
}

/// `n` sub-pixel offsets in (-0.5, 0.5)^2 (see the module docs); `n = 0` is treated as 1.
#[must_use]
pub fn sample_offsets(n: usize) -> Vec<[f64; 2]> {
    let n = n.max(1);
    let k = (n as f64).sqrt().round() as usize;
    if k * k == n {
        let step = 1.0 / k as f64;
        (0..n)
            .map(|i| {
                let (a, b) = (i % k, i / k);
                [(a as f64 + 0.5) * step - 0.5, (b as f64 + 0.5) * step - 0.5]
            })
            .collect()
    } else {
        // R2: the plastic number's powers (Roberts, "The unreasonable effectiveness of
        // quasirandom sequences", 2018).
        let g = 1.324_717_957_244_746;
        let (a1, a2) = (1.0 / g, 1.0 / (g * g));
        (0..n)
            .map(|i| {
                let i = i as f64 + 0.5;
                [(i * a1).fract() - 0.5, (i * a2).fract() - 0.5]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plane texture: bilinear interpolation reproduces it exactly at every level.
    struct Ramp;
    impl GroundTexture for Ramp {
        fn albedo(&self, north: f64, east: f64, _fp: f64) -> f32 {
            (2.0 * north + 3.0 * east) as f32
        }
    }

    #[test]
    fn lookups_reproduce_a_linear_texture_across_tiles_and_levels() {
        let cache = MipTextureCache::new(Box::new(Ramp));
        let mut memo = TileMemo::default();
        for &(n, e, fp) in &[
            (0.01, 0.02, 0.01),
            (-3.7, 5.93, 0.2),
            (12.0, -8.1, 3.0),
            (4.0, 3.99, 0.7),
        ] {
            let got = cache.sample(n, e, fp, &mut memo);
            let want = (2.0 * n + 3.0 * e) as f32;
            assert!((got - want).abs() < 1e-3, "{got} vs {want} at ({n}, {e}) fp {fp}");
        }
    }

    #[test]
    fn fast_lod_matches_the_exact_level_and_is_continuous() {
        for k in 0..4000 {
            let ratio = 0.5 + k as f32 * 0.37;
            let (level, frac) = lod_of_ratio(ratio);
            let exact = MipTextureCache::level_of(f64::from(ratio) * BASE_TEXEL_M);
            assert_eq!(level as usize, exact.level, "ratio {ratio}");
            assert!(
                (frac - exact.frac).abs() < 0.09,
                "ratio {ratio}: {frac} vs {}",
                exact.frac
            );
        }
        // Approaching a power of two from below the blend reaches the next level.
        let (l, f) = lod_of_ratio(3.999_99);
        assert_eq!(l, 1);
        assert!(f > 0.999);
        assert_eq!(lod_of_ratio(4.0), (2, 0.0));
        assert_eq!(lod_of_ratio(0.2), (0, 0.0));
    }

    #[test]
    fn cache_stays_within_its_bound() {
        let cache = MipTextureCache::with_capacity(Box::new(Ramp), 64);
        let mut memo = TileMemo::default();
        for i in 0..400 {
            let _ = cache.sample(i as f64 * 5.0, 0.0, 0.01, &mut memo);
        }
        assert!(cache.len() <= 64, "{}", cache.len());
        assert!(!cache.is_empty());
    }

    #[test]
    fn sample_patterns_are_centred_and_inside_the_pixel() {
        for n in [1, 2, 3, 4, 5, 9, 16] {
            let s = sample_offsets(n);
            assert_eq!(s.len(), n);
            assert!(
                s.iter()
                    .all(|p| p[0] > -0.5 && p[0] < 0.5 && p[1] > -0.5 && p[1] < 0.5)
            );
        }
        assert_eq!(sample_offsets(1), vec![[0.0, 0.0]]);
        let mean: f64 = sample_offsets(16).iter().map(|p| p[0] + p[1]).sum();
        assert!(mean.abs() < 1e-12);
    }
}
