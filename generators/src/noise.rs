//! Seeded 2-D gradient noise and band-limited fractal sums, in world units.
//!
//! # Algorithm
//! [`gradient`] is Perlin's improved gradient noise (Perlin, "Improving Noise", SIGGRAPH 2002):
//! each lattice point gets a pseudo-random unit gradient from a hash of `(seed, ix, iy)`, the
//! value at a point is the quintic-faded blend of the four corner dot products. It is zero at
//! every lattice point, has zero mean, lies within about [-1, 1] and has most of its energy
//! at wavelengths near one lattice period. [`value`] is the matching value noise (random
//! values at lattice points, same fade), for when a non-zero value at the lattice helps.
//! There is no global state: every function is a pure function of its arguments, so a texture
//! is reproducible from its seed on any thread.
//!
//! # Band limiting
//! A pixel that sees `footprint` metres of ground cannot show detail finer than about two
//! footprints (Nyquist). [`Fbm::sample`] sums octaves of wavelength `base_wavelength / 2^k`
//! and weights each octave by [`band_weight`]: 1 for wavelengths of at least 4 footprints, 0
//! below 2 footprints, and a smooth ramp in between. Dropped octaves are replaced by their mean,
//! which is zero, so distant ground turns smoothly to the local average instead of aliasing.
//! This is the "clamping" antialiasing of procedural textures (Ebert et al., *Texturing and
//! Modeling*, ch. 2, "Antialiasing procedural textures").
//!
//! # Grids
//! [`Fbm::sample_grid`] evaluates an fBm over a regular grid (a texture tile) with the same
//! values as [`Fbm::sample`] at each point, bit for bit: each octave's lattice gradients are
//! hashed once per lattice point and the per-axis cell, offset and fade once per row or
//! column, instead of four hashes per point. [`GradientCell`] does the same for a run of
//! scattered but nearby points (the sun glints' rays): it keeps the last cell's corners.
//!
//! # Conventions
//! Coordinates are in world metres (or any unit, as long as wavelengths and footprints use the
//! same one). Outputs are `f32`; inputs are `f64` so that positions kilometres from the origin
//! keep centimetre precision.

/// Mixes a seed and a lattice point into 64 well-distributed bits (SplitMix64 finaliser over a
/// combination with odd multipliers).
#[must_use]
#[inline]
pub fn hash2(seed: u64, ix: i64, iy: i64) -> u64 {
    let mut z = seed
        ^ (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F).rotate_left(31);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Derives an independent seed for a named sub-texture (so layers of one texture differ).
#[must_use]
#[inline]
pub fn sub_seed(seed: u64, salt: u64) -> u64 {
    hash2(seed, salt as i64, 0x5EED)
}

/// A uniform value in [0, 1) from a hash.
#[must_use]
#[inline]
pub fn unit_from_hash(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// floor(x) as an integer, without a libm call (`f64::floor` is not inlined on the baseline
/// x86-64 target). Values beyond the i64 range saturate.
#[must_use]
#[inline]
pub fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

/// Quintic fade 6t^5 - 15t^4 + 10t^3 (zero first and second derivative at 0 and 1).
#[must_use]
#[inline]
pub(crate) fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// The gradient of a lattice point: one of 8 unit directions 45 degrees apart (Perlin 2002
/// uses a small fixed set too; it avoids trigonometry in the inner loop).
#[must_use]
#[inline]
pub(crate) fn lattice_gradient(seed: u64, ix: i64, iy: i64) -> (f64, f64) {
    const D: f64 = std::f64::consts::FRAC_1_SQRT_2;
    const DIRS: [(f64, f64); 8] = [
        (1.0, 0.0),
        (D, D),
        (0.0, 1.0),
        (-D, D),
        (-1.0, 0.0),
        (-D, -D),
        (0.0, -1.0),
        (D, -D),
    ];
    DIRS[(hash2(seed, ix, iy) >> 61) as usize]
}

/// Single-octave gradient noise with a lattice period of 1 unit; about [-1, 1], mean 0.
#[must_use]
pub fn gradient(seed: u64, x: f64, y: f64) -> f32 {
    let (ix, iy) = (floor_i64(x), floor_i64(y));
    let (fx, fy) = (ix as f64, iy as f64);
    let (dx, dy) = (x - fx, y - fy);
    let corners = [
        lattice_gradient(seed, ix, iy),
        lattice_gradient(seed, ix + 1, iy),
        lattice_gradient(seed, ix, iy + 1),
        lattice_gradient(seed, ix + 1, iy + 1),
    ];
    perlin_blend(corners, dx, dy, fade(dx), fade(dy))
}

/// [`gradient`] for runs of nearby points: the corner gradients of the last lattice cell are
/// kept, so points that share a cell hash its corners once. The same values, bit for bit.
#[derive(Clone, Copy, Debug, Default)]
pub struct GradientCell {
    /// (seed, ix, iy) of the cell whose corners are held.
    key: Option<(u64, i64, i64)>,
    corners: [(f64, f64); 4],
}

impl GradientCell {
    /// [`gradient`]`(seed, x, y)`, reusing the held corners when (x, y) lies in their cell.
    #[inline]
    pub fn gradient(&mut self, seed: u64, x: f64, y: f64) -> f32 {
        let (ix, iy) = (floor_i64(x), floor_i64(y));
        if self.key != Some((seed, ix, iy)) {
            self.corners = [
                lattice_gradient(seed, ix, iy),
                lattice_gradient(seed, ix + 1, iy),
                lattice_gradient(seed, ix, iy + 1),
                lattice_gradient(seed, ix + 1, iy + 1),
            ];
            self.key = Some((seed, ix, iy));
        }
        let (dx, dy) = (x - ix as f64, y - iy as f64);
        perlin_blend(self.corners, dx, dy, fade(dx), fade(dy))
    }
}

/// Gradient noise inside one lattice cell from its corner gradients [(0, 0), (1, 0), (0, 1),
/// (1, 1)], the offsets (dx, dy) from its (0, 0) corner and their fades: the one blend that the
/// point, grid and row evaluations share, so that they agree bit for bit.
#[must_use]
#[inline]
pub(crate) fn perlin_blend(corners: [(f64, f64); 4], dx: f64, dy: f64, sx: f64, sy: f64) -> f32 {
    let [g00, g10, g01, g11] = corners;
    let n00 = g00.0 * dx + g00.1 * dy;
    let n10 = g10.0 * (dx - 1.0) + g10.1 * dy;
    let n01 = g01.0 * dx + g01.1 * (dy - 1.0);
    let n11 = g11.0 * (dx - 1.0) + g11.1 * (dy - 1.0);
    let a = n00 + (n10 - n00) * sx;
    let b = n01 + (n11 - n01) * sx;
    // Perlin 2-D noise peaks at sqrt(1/2); scale to about [-1, 1].
    ((a + (b - a) * sy) * std::f64::consts::SQRT_2) as f32
}

/// Single-octave value noise with a lattice period of 1 unit; in [-1, 1].
#[must_use]
pub fn value(seed: u64, x: f64, y: f64) -> f32 {
    let (ix, iy) = (floor_i64(x), floor_i64(y));
    let (fx, fy) = (ix as f64, iy as f64);
    let v = |cx: i64, cy: i64| unit_from_hash(hash2(seed, cx, cy)) * 2.0 - 1.0;
    let (sx, sy) = (fade(x - fx), fade(y - fy));
    let a = v(ix, iy) + (v(ix + 1, iy) - v(ix, iy)) * sx;
    let b = v(ix, iy + 1) + (v(ix + 1, iy + 1) - v(ix, iy + 1)) * sx;
    (a + (b - a) * sy) as f32
}

/// Weight of a detail of `wavelength` seen through a pixel footprint of `footprint` (same
/// units): 1 at >= 4 footprints, 0 at <= 2 footprints, smooth in between.
#[must_use]
#[inline]
pub fn band_weight(wavelength: f64, footprint: f64) -> f32 {
    if footprint <= 0.0 {
        return 1.0;
    }
    let t = ((wavelength / footprint - 2.0) / 2.0).clamp(0.0, 1.0);
    (t * t * (3.0 - 2.0 * t)) as f32
}

/// Coverage of a hard edge at signed distance `d` (positive inside) under a pixel of
/// `footprint`: a linear ramp one footprint wide, the box-filtered step.
#[must_use]
#[inline]
pub fn edge_coverage(d: f64, footprint: f64) -> f32 {
    if footprint <= 0.0 {
        return if d >= 0.0 { 1.0 } else { 0.0 };
    }
    (d / footprint + 0.5).clamp(0.0, 1.0) as f32
}

/// Fractal Brownian motion: a sum of gradient-noise octaves, band-limited by a footprint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fbm {
    /// Wavelength of the coarsest octave (world units).
    pub base_wavelength: f64,
    /// Number of octaves; octave k has wavelength `base_wavelength / lacunarity^k`.
    pub octaves: u32,
    /// Ratio of successive wavelengths.
    pub lacunarity: f64,
    /// Ratio of successive amplitudes (0.5 gives the classic 1/f spectrum).
    pub gain: f32,
}

impl Default for Fbm {
    /// Musgrave's common choice (Ebert et al., *Texturing and Modeling*, ch. 16): lacunarity 2,
    /// gain 0.5; five octaves from a 1-unit base wavelength.
    fn default() -> Self {
        Self {
            base_wavelength: 1.0,
            octaves: 5,
            lacunarity: 2.0,
            gain: 0.5,
        }
    }
}

impl Fbm {
    /// An fBm with the given coarsest wavelength and octave count (lacunarity 2, gain 0.5).
    #[must_use]
    pub fn new(base_wavelength: f64, octaves: u32) -> Self {
        Self {
            base_wavelength,
            octaves,
            ..Self::default()
        }
    }

    /// The sum of the octaves at (x, y) as seen through `footprint`, normalised so that the
    /// unfiltered sum lies in about [-1, 1]. Octaves finer than two footprints contribute
    /// nothing (see the module docs); a footprint of 0 keeps every octave.
    #[must_use]
    pub fn sample(&self, seed: u64, x: f64, y: f64, footprint: f64) -> f32 {
        let mut sum = 0.0f32;
        for o in self.octaves_through(footprint) {
            let k = f64::from(o.index);
            // A per-octave offset keeps lattice points of different octaves from coinciding.
            let inv = 1.0 / o.wavelength;
            sum += o.weight * gradient(o.seed(seed), x * inv + 0.31 * k, y * inv - 0.17 * k);
        }
        self.normalised(sum)
    }

    /// The octaves seen through `footprint`, coarsest first, each with its band-limited weight;
    /// the first octave whose band weight is 0 ends the list (every finer one is dropped too).
    /// Every evaluation of the sum (point, grid, row) follows this one schedule.
    pub fn octaves_through(&self, footprint: f64) -> impl Iterator<Item = Octave> + '_ {
        (0..self.octaves).scan(
            (1.0f32, self.base_wavelength),
            move |(amplitude, wavelength), index| {
                let band = band_weight(*wavelength, footprint);
                if band == 0.0 {
                    return None;
                }
                let octave = Octave {
                    index,
                    wavelength: *wavelength,
                    amplitude: *amplitude,
                    weight: band * *amplitude,
                };
                *amplitude *= self.gain;
                *wavelength /= self.lacunarity;
                Some(octave)
            },
        )
    }

    /// The normalisation of the full, unfiltered sum: the amplitudes of every octave, summed
    /// coarsest first, whatever the footprint dropped.
    #[must_use]
    #[inline]
    pub fn normalisation(&self) -> f32 {
        let (mut norm, mut amplitude) = (0.0f32, 1.0f32);
        for _ in 0..self.octaves {
            norm += amplitude;
            amplitude *= self.gain;
        }
        norm
    }

    /// `sum` divided by [`Fbm::normalisation`] (0 for an fBm without octaves).
    #[must_use]
    #[inline]
    pub fn normalised(&self, sum: f32) -> f32 {
        let norm = self.normalisation();
        if norm > 0.0 { sum / norm } else { 0.0 }
    }
}

/// One octave of an [`Fbm`] as seen through a footprint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Octave {
    /// Octave number k, 0 for the coarsest.
    pub index: u32,
    pub wavelength: f64,
    /// The amplitude gain^k.
    pub amplitude: f32,
    /// The amplitude times the octave's band weight at the footprint.
    pub weight: f32,
}

impl Octave {
    /// The seed of this octave's lattice.
    #[must_use]
    #[inline]
    pub fn seed(&self, seed: u64) -> u64 {
        sub_seed(seed, u64::from(self.index))
    }
}

/// A rectangular grid of sample points: x = `x0 + i * step` for i in 0..`rows`, y = `y0 + j *
/// step` for j in 0..`cols`, stored row-major (index `i * cols + j`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    pub x0: f64,
    pub y0: f64,
    pub step: f64,
    pub rows: usize,
    pub cols: usize,
}

impl Grid {
    /// The x coordinate of row `i` (computed as every caller of the grid must, so grid
    /// evaluations and point evaluations see the same numbers).
    #[must_use]
    #[inline]
    pub fn x(&self, i: usize) -> f64 {
        self.x0 + i as f64 * self.step
    }

    /// The y coordinate of column `j`.
    #[must_use]
    #[inline]
    pub fn y(&self, j: usize) -> f64 {
        self.y0 + j as f64 * self.step
    }
}

/// The lattice cell, offset and fade of one coordinate of [`gradient`] noise.
#[derive(Clone, Copy, Default)]
struct Axis {
    cell: i64,
    offset: f64,
    fade: f64,
}

impl Axis {
    fn of(t: f64) -> Self {
        let cell = floor_i64(t);
        let offset = t - cell as f64;
        Self {
            cell,
            offset,
            fade: fade(offset),
        }
    }
}

impl Fbm {
    /// [`Fbm::sample`] at every point of `grid`, into `out` (length `rows * cols`), with the
    /// same value at every point: the same octaves and arithmetic, but each octave's lattice
    /// gradients are hashed once per lattice point instead of four times per sample, and the
    /// per-axis cell, offset and fade once per row or column.
    pub fn sample_grid(&self, seed: u64, grid: &Grid, footprint: f64, out: &mut [f32]) {
        let (rows, cols) = (grid.rows, grid.cols);
        let out = &mut out[..rows * cols];
        out.fill(0.0);
        if rows == 0 || cols == 0 {
            return;
        }
        let mut xs = vec![Axis::default(); rows];
        let mut ys = vec![Axis::default(); cols];
        let (mut y_offsets, mut y_fades) = (vec![0.0f64; cols], vec![0.0f64; cols]);
        // Runs of columns in one lattice cell: (first column, end, cell index from cy0).
        let mut runs: Vec<(usize, usize, usize)> = Vec::new();
        let mut table: Vec<(f64, f64)> = Vec::new();
        for o in self.octaves_through(footprint) {
            let k = o.index;
            let octave_seed = o.seed(seed);
            let inv = 1.0 / o.wavelength;
            for (i, a) in xs.iter_mut().enumerate() {
                *a = Axis::of(grid.x(i) * inv + 0.31 * f64::from(k));
            }
            for (j, a) in ys.iter_mut().enumerate() {
                *a = Axis::of(grid.y(j) * inv - 0.17 * f64::from(k));
                y_offsets[j] = a.offset;
                y_fades[j] = a.fade;
            }
            // Lattice points from the first row's and column's cell to one past the last's
            // (coordinates grow along the grid, so these bound every cell).
            let (cx0, cy0) = (xs[0].cell, ys[0].cell);
            let nx = (xs[rows - 1].cell - cx0 + 2) as usize;
            let ny = (ys[cols - 1].cell - cy0 + 2) as usize;
            table.clear();
            for a in 0..nx {
                for b in 0..ny {
                    table.push(lattice_gradient(octave_seed, cx0 + a as i64, cy0 + b as i64));
                }
            }
            runs.clear();
            for (j, ay) in ys.iter().enumerate() {
                let cell = (ay.cell - cy0) as usize;
                match runs.last_mut() {
                    Some((_, end, c)) if *c == cell => *end = j + 1,
                    _ => runs.push((j, j + 1, cell)),
                }
            }
            for (ax, out_row) in xs.iter().zip(out.chunks_exact_mut(cols)) {
                let row_at = (ax.cell - cx0) as usize * ny;
                let (dx, sx) = (ax.offset, ax.fade);
                // Within a run the corners are fixed, so the blend is a loop over the columns'
                // offsets and fades that vectorises (the same arithmetic per point).
                for &(start, end, cell) in &runs {
                    let at = row_at + cell;
                    let corners = [table[at], table[at + ny], table[at + 1], table[at + ny + 1]];
                    let columns = out_row[start..end]
                        .iter_mut()
                        .zip(&y_offsets[start..end])
                        .zip(&y_fades[start..end]);
                    for ((v, &dy), &sy) in columns {
                        *v += o.weight * perlin_blend(corners, dx, dy, sx, sy);
                    }
                }
            }
        }
        let norm = self.normalisation();
        if norm > 0.0 {
            for v in out.iter_mut() {
                *v /= norm;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_fbm_equals_point_fbm_bit_for_bit() {
        let fbm = Fbm::new(4.0, 6);
        for (x0, y0, step, fp) in [
            (-3.0, 7.5, 0.125, 0.125),
            (1000.0, -250.25, 0.5, 0.5),
            (0.0, 0.0, 0.0625, 0.0),
        ] {
            let grid = Grid {
                x0,
                y0,
                step,
                rows: 37,
                cols: 29,
            };
            let mut out = vec![0.0; grid.rows * grid.cols];
            fbm.sample_grid(17, &grid, fp, &mut out);
            for i in 0..grid.rows {
                for j in 0..grid.cols {
                    let want = fbm.sample(17, grid.x(i), grid.y(j), fp);
                    assert_eq!(
                        out[i * grid.cols + j].to_bits(),
                        want.to_bits(),
                        "({i}, {j}) at {x0}, {y0}"
                    );
                }
            }
        }
    }

    #[test]
    fn gradient_cell_equals_gradient_bit_for_bit() {
        let mut cell = GradientCell::default();
        let mut changes = 0;
        let mut last = None;
        // A walk that stays in cells for a while, crosses them both ways, and changes seed.
        for i in 0..2000 {
            let (x, y) = (f64::from(i) * 0.013 - 7.0, (f64::from(i) * 0.0071).sin() * 3.0);
            let seed = if i < 1500 { 4 } else { 5 };
            let key = (seed, floor_i64(x), floor_i64(y));
            changes += usize::from(last != Some(key));
            last = Some(key);
            assert_eq!(
                cell.gradient(seed, x, y).to_bits(),
                gradient(seed, x, y).to_bits(),
                "{x} {y}"
            );
        }
        assert!(changes > 20 && changes < 1000, "{changes} cell changes");
    }

    #[test]
    fn gradient_noise_is_zero_on_the_lattice_and_bounded() {
        for (ix, iy) in [(0, 0), (3, -7), (-100, 42)] {
            assert!(gradient(5, ix as f64, iy as f64).abs() < 1e-6);
        }
        let mut max = 0.0f32;
        let mut mean = 0.0f64;
        let n = 200;
        for i in 0..n {
            for j in 0..n {
                let v = gradient(9, i as f64 * 0.137, j as f64 * 0.291);
                max = max.max(v.abs());
                mean += f64::from(v);
            }
        }
        mean /= f64::from(n * n);
        assert!(max <= 1.05 && max > 0.5, "max {max}");
        assert!(mean.abs() < 0.05, "mean {mean}");
    }

    #[test]
    fn noise_depends_on_the_seed_only_through_the_hash() {
        assert_eq!(gradient(1, 0.3, 0.7), gradient(1, 0.3, 0.7));
        assert_ne!(gradient(1, 0.3, 0.7), gradient(2, 0.3, 0.7));
        assert_ne!(value(1, 0.3, 0.7), value(2, 0.3, 0.7));
    }

    #[test]
    fn fast_floor_matches_floor() {
        for x in [
            -2.5,
            -2.0,
            -1e-12,
            0.0,
            0.3,
            1.0,
            7.999_999,
            -7.000_001,
            1e12 + 0.5,
        ] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
    }

    #[test]
    fn noise_is_continuous() {
        let a = gradient(3, 10.4999, 2.5);
        let b = gradient(3, 10.5001, 2.5);
        assert!((a - b).abs() < 1e-3);
        let a = value(3, 10.9999, 2.5);
        let b = value(3, 11.0001, 2.5);
        assert!((a - b).abs() < 1e-3);
    }

    #[test]
    fn band_limit_drops_fine_octaves_and_keeps_coarse_ones() {
        let fbm = Fbm::new(8.0, 6);
        // A huge footprint removes every octave: the field becomes its mean, 0.
        assert_eq!(fbm.sample(4, 12.3, 4.5, 100.0), 0.0);
        // Footprint 0 keeps all of them; a footprint of 1 (octaves 8,4,2 kept fully or partly)
        // differs from it only by the fine octaves, whose amplitude is at most 0.125 + ... .
        let full = fbm.sample(4, 12.3, 4.5, 0.0);
        let filtered = fbm.sample(4, 12.3, 4.5, 1.0);
        assert!((full - filtered).abs() < 0.3, "{full} {filtered}");
        assert_eq!(band_weight(4.0, 1.0), 1.0);
        assert_eq!(band_weight(2.0, 1.0), 0.0);
        assert!(band_weight(3.0, 1.0) > 0.0 && band_weight(3.0, 1.0) < 1.0);
    }

    #[test]
    fn band_limited_fbm_varies_little_within_a_footprint() {
        // The filtered field should change by a small fraction of its range across one footprint.
        let fbm = Fbm::new(16.0, 8);
        let fp = 0.5;
        let mut worst = 0.0f32;
        for i in 0..400 {
            let x = f64::from(i) * 0.731;
            let a = fbm.sample(11, x, 3.0, fp);
            let b = fbm.sample(11, x + fp, 3.0, fp);
            worst = worst.max((a - b).abs());
        }
        assert!(worst < 0.5, "{worst}");
    }

    #[test]
    fn edge_coverage_is_a_box_filtered_step() {
        assert_eq!(edge_coverage(0.0, 1.0), 0.5);
        assert_eq!(edge_coverage(1.0, 1.0), 1.0);
        assert_eq!(edge_coverage(-1.0, 1.0), 0.0);
        assert_eq!(edge_coverage(-0.1, 0.0), 0.0);
    }
}
