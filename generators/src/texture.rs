//! Procedural ground albedo in world metres: forest, city and water, each seeded.
//!
//! Every texture is an analytic function of world (north, east) metres and of the pixel
//! footprint, band-limited in two ways (see [`crate::noise`]): noise octaves finer than two
//! footprints are dropped, and hard edges (crown rims, roof edges, cars, lane marks) are
//! box-filtered over the footprint with [`edge_coverage`]. Objects smaller than about two
//! footprints fade to their area-weighted mean instead of flickering.
//!
//! - [`Forest`] (rich texture): three layers of crowns on jittered grids (10, 5.5 and 3 m
//!   cells), each crown a sun-lit dome with leafy noise and its cast shadow, over a dark
//!   understory; low-frequency clearings of grass where crowns are absent.
//! - [`City`] (moderate texture): a street grid of 100 x 80 m blocks with 14 m streets, lane
//!   marks and parked or moving cars; blocks split into lots with uniform roofs, parapets,
//!   roof units and cast shadows; parks and paved plazas give large uniform areas. A fine grain
//!   (0.4-1.6 m, about +-6 gray levels) lies over everything, as asphalt aggregate, roof
//!   gravel and paving do: the uniform areas keep their tone but are not blank, so dense flow
//!   (Farneback) is not zero over most of a 640x360 view.
//!
//! Each texture's [`GroundTexture::fill`] gives the same values as its `albedo` for a whole
//! tile at once: noise through [`Fbm::sample_grid`] and, for the forest, each crown computed
//! once per tile rather than once for each of the nine cells around every texel.
//! - [`Water`] (poor texture): a faint swell; the sun glints are view-dependent and live in
//!   [`Glints`], applied by the renderer per ray, not in the cached albedo.
//!
//! Intensities are in 0..=255. The sun for shadows is at azimuth 135 deg (south-east) and
//! elevation 65 deg, so shadows fall to the north-west.

use nalgebra::Vector3;

use crate::noise::{
    Fbm, GradientCell, Grid, band_weight, edge_coverage, floor_i64, hash2, sub_seed, unit_from_hash, value,
};
use crate::raster::GroundTexture;

/// Sun azimuth for cast shadows, degrees from north toward east.
const SUN_AZIMUTH_DEG: f64 = 135.0;
/// Sun elevation for cast shadows, degrees.
const SUN_ELEVATION_DEG: f64 = 65.0;

/// Horizontal (north, east) displacement of a shadow per metre of height.
fn shadow_per_height() -> (f64, f64) {
    let az = SUN_AZIMUTH_DEG.to_radians();
    let k = 1.0 / SUN_ELEVATION_DEG.to_radians().tan();
    (-az.cos() * k, -az.sin() * k)
}

/// Unit vector toward the sun in NED (up is -down).
fn sun_direction(azimuth_deg: f64, elevation_deg: f64) -> Vector3<f64> {
    let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin())
}

#[inline]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

#[inline]
fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Box-filtered coverage of an axis-aligned rectangle [n0, n1] x [e0, e1].
#[inline]
fn rect_coverage(n: f64, e: f64, n0: f64, n1: f64, e0: f64, e1: f64, fp: f64) -> f32 {
    edge_coverage((n - n0).min(n1 - n), fp) * edge_coverage((e - e0).min(e1 - e), fp)
}

/// One layer of tree crowns on a jittered grid.
#[derive(Clone, Copy, Debug)]
struct CrownLayer {
    cell_m: f64,
    radius_min: f64,
    radius_max: f64,
    presence: f64,
    salt: u64,
}

impl CrownLayer {
    fn mean_radius(&self) -> f64 {
        0.5 * (self.radius_min + self.radius_max)
    }
}

/// Forest canopy (see the module docs).
#[derive(Clone, Debug)]
pub struct Forest {
    seed: u64,
    layers: [CrownLayer; 3],
    understory: Fbm,
    grass: Fbm,
    leaves: Fbm,
    shadow: (f64, f64),
    sun: Vector3<f64>,
}

impl Forest {
    /// A forest from a seed.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        let layer = |cell_m, presence, salt| CrownLayer {
            cell_m,
            radius_min: 0.32 * cell_m,
            radius_max: 0.5 * cell_m,
            presence,
            salt,
        };
        Self {
            seed,
            // Drawn small to large: the tall, large crowns cover the small ones.
            layers: [layer(3.0, 0.7, 11), layer(5.5, 0.75, 12), layer(10.0, 0.6, 13)],
            understory: Fbm::new(4.0, 6),
            grass: Fbm::new(5.0, 6),
            leaves: Fbm::new(1.6, 4),
            shadow: shadow_per_height(),
            sun: sun_direction(SUN_AZIMUTH_DEG, SUN_ELEVATION_DEG),
        }
    }

    /// Clearing amount 0 (forest) ..= 1 (open grass): single-octave value noise with a
    /// 70 m lattice, so clearings are some tens of metres across and cover about a tenth of
    /// the ground.
    fn clearing(&self, n: f64, e: f64) -> f64 {
        let v = f64::from(value(sub_seed(self.seed, 1), n / 70.0 + 0.5, e / 70.0 + 0.5));
        smoothstep(0.55, 0.7, v)
    }

    /// The crown of cell (i, j) of a layer: a pure function of the seed, the layer and the
    /// cell, shared by point evaluation and the tile fill.
    fn crown(&self, layer: &CrownLayer, i: i64, j: i64) -> Crown {
        let seed = sub_seed(self.seed, layer.salt);
        let c = layer.cell_m;
        let h = hash2(seed, i, j);
        let cn = (i as f64 + 0.1 + 0.8 * unit_from_hash(h)) * c;
        let ce = (j as f64 + 0.1 + 0.8 * unit_from_hash(h.rotate_left(21))) * c;
        let h2 = hash2(seed ^ 0xC0FFEE, i, j);
        let r = layer.radius_min + (layer.radius_max - layer.radius_min) * unit_from_hash(h2);
        // Height grows with the crown; its shadow is the crown disc moved along the sun's
        // horizontal direction.
        let height = 1.8 * r;
        let presence = layer.presence * (1.0 - self.clearing(cn, ce));
        Crown {
            cn,
            ce,
            r,
            sn: cn + self.shadow.0 * height,
            se: ce + self.shadow.1 * height,
            present: unit_from_hash(h.rotate_left(42)) < presence,
            base: 75.0 + 60.0 * unit_from_hash(h2.rotate_left(17)) as f32,
        }
    }

    /// The weight of a layer's crown detail at footprint `fp` (0 where the crowns are too
    /// small to draw, see [`band_weight`]).
    fn layer_detail(layer: &CrownLayer, fp: f64) -> f32 {
        band_weight(2.0 * layer.mean_radius(), fp)
    }

    /// The share of the ground a layer's crowns cover on average where the clearing amount
    /// is `clearing_here`. Poisson-like overlap: the covered share of crowns of density rho
    /// and area a is 1 - exp(-rho a).
    fn layer_cover(layer: &CrownLayer, clearing_here: f64) -> f32 {
        let (c, r_mean) = (layer.cell_m, layer.mean_radius());
        let density = layer.presence * (1.0 - clearing_here) / (c * c);
        (1.0 - (-density * std::f64::consts::PI * r_mean * r_mean).exp()) as f32
    }

    /// The crowns that can reach (n, e), in the order [`Forest::composite_layer`] takes them:
    /// those of the point's cell and the eight around it, row by row.
    fn crowns_around(&self, layer: &CrownLayer, n: f64, e: f64) -> impl Iterator<Item = Crown> + '_ {
        let c = layer.cell_m;
        let (ci, cj) = (floor_i64(n / c), floor_i64(e / c));
        let layer = *layer;
        (-1..=1).flat_map(move |di| (-1..=1).map(move |dj| self.crown(&layer, ci + di, cj + dj)))
    }

    /// Colour of a layer over `below` at (n, e): crowns, their shadows, or the mean. `detail`
    /// is [`Forest::layer_detail`] and `cover` [`Forest::layer_cover`] at (n, e) (the tile
    /// fill computes them once for many points); `crowns` are [`Forest::crowns_around`] the
    /// point, in that order, or any part of them that keeps every crown that reaches it (the
    /// tile fill drops, per run of points, those that reach none); `leaves` is the leaf noise
    /// at (n, e) (asked for only under a crown).
    fn composite_layer(
        &self,
        (n, e): (f64, f64),
        fp: f64,
        below: f32,
        (detail, cover): (f32, f32),
        crowns: impl IntoIterator<Item = Crown>,
        leaves: impl FnOnce() -> f32,
    ) -> f32 {
        // Area-weighted mean of the layer, what a pixel much larger than a crown sees; the
        // crowns' mean shade is about 0.95 of their mean base of 105.
        let mean = lerp(below * (1.0 - 0.5 * cover), 99.0, cover);
        if detail == 0.0 {
            return mean;
        }
        let mut crown_cov = 0.0f32;
        let mut crown_col = 0.0f32;
        let mut shadow_cov = 0.0f32;
        {
            for k in crowns {
                if !k.present {
                    continue;
                }
                let r = k.r;
                let ds2 = (n - k.sn).powi(2) + (e - k.se).powi(2);
                let d2 = (n - k.cn).powi(2) + (e - k.ce).powi(2);
                let reach = r + fp;
                // Beyond r + fp / 2 the crown and its shadow cover nothing (edge_coverage is 0
                // there), so culling on squared distances (no square roots) changes no value.
                if d2 > reach * reach && ds2 > reach * reach {
                    continue;
                }
                let (d, ds) = (d2.sqrt(), ds2.sqrt());
                shadow_cov = shadow_cov.max(edge_coverage(r - ds, fp));
                let (dn, de) = (n - k.cn, e - k.ce);
                let cov = edge_coverage(r - d, fp);
                if cov > crown_cov {
                    // A dome: the normal tilts outward with the distance from the centre.
                    let (nn, ne) = (0.8 * dn / r, 0.8 * de / r);
                    let nz = (1.0 - (nn * nn + ne * ne)).max(0.0).sqrt();
                    let lambert = (nn * self.sun.x + ne * self.sun.y - nz * self.sun.z).max(0.0);
                    crown_col = k.base * (0.3 + 0.85 * lambert as f32);
                    crown_cov = cov;
                }
            }
        }
        if crown_cov > 0.0 {
            crown_col += 30.0 * leaves();
        }
        let shaded = below * (1.0 - 0.55 * shadow_cov);
        let detailed = lerp(shaded, crown_col, crown_cov);
        lerp(mean, detailed, detail)
    }

    /// The ground under the crowns at (n, e) from its clearing amount and noise values.
    #[inline]
    fn floor_colour(clearing: f64, under_noise: f32, grass_noise: f32) -> f32 {
        let under = if clearing < 1.0 {
            38.0 + 16.0 * under_noise
        } else {
            0.0
        };
        let grass = if clearing > 0.0 {
            125.0 + 40.0 * grass_noise
        } else {
            0.0
        };
        lerp(under, grass, clearing as f32)
    }
}

/// One crown of a [`CrownLayer`] cell (see [`Forest::crown`]).
#[derive(Clone, Copy, Debug)]
struct Crown {
    cn: f64,
    ce: f64,
    r: f64,
    sn: f64,
    se: f64,
    present: bool,
    base: f32,
}

impl GroundTexture for Forest {
    fn albedo(&self, n: f64, e: f64, fp: f64) -> f32 {
        let clearing = self.clearing(n, e);
        let under = if clearing < 1.0 {
            self.understory.sample(sub_seed(self.seed, 3), n, e, fp)
        } else {
            0.0
        };
        let grass = if clearing > 0.0 {
            self.grass.sample(sub_seed(self.seed, 4), n, e, fp)
        } else {
            0.0
        };
        let mut colour = Self::floor_colour(clearing, under, grass);
        for layer in &self.layers {
            let leaves_seed = sub_seed(sub_seed(self.seed, layer.salt), 7);
            let weights = (Self::layer_detail(layer, fp), Self::layer_cover(layer, clearing));
            colour = self.composite_layer(
                (n, e),
                fp,
                colour,
                weights,
                self.crowns_around(layer, n, e),
                || self.leaves.sample(leaves_seed, n, e, fp),
            );
        }
        colour
    }

    /// The same values as `albedo`, with the work shared across the grid: noise through
    /// [`Fbm::sample_grid`], and each crown computed once per tile instead of once for each
    /// of the nine cells around every point.
    fn fill(&self, grid: &Grid, fp: f64, out: &mut [f32]) {
        let (rows, cols) = (grid.rows, grid.cols);
        let count = rows * cols;
        if count == 0 {
            return;
        }
        let out = &mut out[..count];
        let mut clearing = vec![0.0f64; count];
        for (i, row) in clearing.chunks_exact_mut(cols).enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c = self.clearing(grid.x(i), grid.y(j));
            }
        }
        let mut under = vec![0.0f32; count];
        if clearing.iter().any(|&c| c < 1.0) {
            self.understory
                .sample_grid(sub_seed(self.seed, 3), grid, fp, &mut under);
        }
        let mut grass = vec![0.0f32; count];
        if clearing.iter().any(|&c| c > 0.0) {
            self.grass
                .sample_grid(sub_seed(self.seed, 4), grid, fp, &mut grass);
        }
        for (k, o) in out.iter_mut().enumerate() {
            *o = Self::floor_colour(clearing[k], under[k], grass[k]);
        }
        let (n_last, e_last) = (grid.x(rows - 1), grid.y(cols - 1));
        let mut leaves = vec![0.0f32; count];
        for layer in &self.layers {
            let c = layer.cell_m;
            // Every cell a point of the grid can look at (its own and the eight around it).
            let (i0, j0) = (floor_i64(grid.x0 / c) - 1, floor_i64(grid.y0 / c) - 1);
            let (i1, j1) = (floor_i64(n_last / c) + 1, floor_i64(e_last / c) + 1);
            let span = (j1 - j0 + 1) as usize;
            let crowns: Vec<Crown> = (i0..=i1)
                .flat_map(|i| (j0..=j1).map(move |j| (i, j)))
                .map(|(i, j)| self.crown(layer, i, j))
                .collect();
            let lookup = |i: i64, j: i64| crowns[(i - i0) as usize * span + (j - j0) as usize];
            let leaves_seed = sub_seed(sub_seed(self.seed, layer.salt), 7);
            self.leaves.sample_grid(leaves_seed, grid, fp, &mut leaves);
            // Constant over the tile, and over the forest floor (no clearing, nearly every
            // point): computed once, the same values as per point.
            let detail = Self::layer_detail(layer, fp);
            let cover_in_forest = Self::layer_cover(layer, 0.0);
            // Runs of columns in one crown cell: (first column, end, cell).
            let mut runs: Vec<(usize, usize, i64)> = Vec::new();
            for j in 0..cols {
                let cj = floor_i64(grid.y(j) / c);
                match runs.last_mut() {
                    Some((_, end, cell)) if *cell == cj => *end = j + 1,
                    _ => runs.push((j, j + 1, cj)),
                }
            }
            let mut near: Vec<Crown> = Vec::with_capacity(9);
            for i in 0..rows {
                let n = grid.x(i);
                let ci = floor_i64(n / c);
                for &(start, end, cj) in &runs {
                    // The crowns around the run's cell, in order, less those that reach no
                    // point of the run: their squared distances to the run's segment exceed
                    // (r + fp)^2 with a margin far above rounding, so every point would skip
                    // them too.
                    let (e0, e1) = (grid.y(start), grid.y(end - 1));
                    near.clear();
                    for di in -1..=1 {
                        for dj in -1..=1 {
                            let k = lookup(ci + di, cj + dj);
                            let reach = k.r + fp;
                            let limit = reach * reach * (1.0 + 1e-9);
                            let gap2 = |cn: f64, ce: f64| (n - cn).powi(2) + (ce - ce.clamp(e0, e1)).powi(2);
                            if k.present && (gap2(k.cn, k.ce) <= limit || gap2(k.sn, k.se) <= limit) {
                                near.push(k);
                            }
                        }
                    }
                    for j in start..end {
                        let k = i * cols + j;
                        let cover = if clearing[k] == 0.0 {
                            cover_in_forest
                        } else {
                            Self::layer_cover(layer, clearing[k])
                        };
                        out[k] = self.composite_layer(
                            (n, grid.y(j)),
                            fp,
                            out[k],
                            (detail, cover),
                            near.iter().copied(),
                            || leaves[k],
                        );
                    }
                }
            }
        }
    }
}

/// City blocks (see the module docs).
#[derive(Clone, Debug)]
pub struct City {
    seed: u64,
    block_north_m: f64,
    block_east_m: f64,
    street_m: f64,
    asphalt: Fbm,
    pavement: Fbm,
    roof: Fbm,
    grain: Fbm,
    shadow: (f64, f64),
}

/// Amplitude of the city's fine grain, gray levels (see [`City::new`]); the normalised noise
/// lies mostly within +-0.4, so about +-6 gray levels. Chosen by the speed-scenes suite: at 6
/// the Farneback median estimate over the city was still 7 m/s off, at 16 it is about 1 m/s,
/// while the city's texture richness stays far below the forest's.
const CITY_GRAIN: f32 = 16.0;

impl City {
    /// A city from a seed.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            block_north_m: 100.0,
            block_east_m: 80.0,
            street_m: 14.0,
            asphalt: Fbm::new(6.0, 6),
            pavement: Fbm::new(3.0, 5),
            roof: Fbm::new(8.0, 4),
            // Fine grain over everything (asphalt aggregate, roof gravel, paving joints) at
            // 0.4-1.6 m, so the large uniform areas are faint but not blank and dense flow
            // (Farneback) finds structure on most of a 640x360 view, while the city stays far
            // less textured than the forest.
            grain: Fbm {
                base_wavelength: 1.6,
                octaves: 3,
                lacunarity: 2.0,
                gain: 0.7,
            },
            shadow: shadow_per_height(),
        }
    }

    /// The city's albedo with its grain: the layout's colour plus [`CITY_GRAIN`] times the
    /// grain noise, kept in 0..=255.
    #[inline]
    fn with_grain(layout: f32, grain: f32) -> f32 {
        (layout + CITY_GRAIN * grain).clamp(0.0, 255.0)
    }

    /// A street running along `along` (the other axis is `across`, measured from the
    /// street's edge, 0..street_m): asphalt, dashed centre line and cars in two lanes.
    fn street(&self, across: f64, along: f64, fp: f64, salt: i64) -> f32 {
        let w = self.street_m;
        let mut c = 72.0 + 6.0 * self.asphalt.sample(sub_seed(self.seed, 20), across, along, fp);
        // Dashed centre line: 3 m dashes every 9 m, 0.2 m wide.
        let dash_weight = band_weight(0.8, fp);
        if dash_weight > 0.0 {
            let dash = edge_coverage(0.1 - (across - w / 2.0).abs(), fp)
                * edge_coverage(1.5 - (along.rem_euclid(9.0) - 1.5).abs(), fp);
            c = lerp(c, 205.0, dash * dash_weight);
        }
        let car_weight = band_weight(3.6, fp);
        if car_weight > 0.0 {
            let cell = 7.0;
            for (lane, centre) in [(0i64, w / 2.0 - 3.2), (1, w / 2.0 + 3.2)] {
                let k = floor_i64(along / cell);
                for kk in k - 1..=k + 1 {
                    let h = hash2(sub_seed(self.seed, 21) ^ salt as u64, kk, lane);
                    if unit_from_hash(h) >= 0.35 {
                        continue;
                    }
                    let mid = (kk as f64 + 0.5) * cell + (unit_from_hash(h.rotate_left(13)) - 0.5) * 1.5;
                    let cov = rect_coverage(
                        across,
                        along,
                        centre - 0.9,
                        centre + 0.9,
                        mid - 2.2,
                        mid + 2.2,
                        fp,
                    );
                    if cov > 0.0 {
                        let paint = [38.0, 225.0, 120.0, 160.0, 90.0, 195.0][(h >> 58) as usize % 6];
                        // Windscreen: a dark band across the car's front third.
                        let glass = rect_coverage(
                            across,
                            along,
                            centre - 0.75,
                            centre + 0.75,
                            mid + 0.4,
                            mid + 1.3,
                            fp,
                        );
                        let body = lerp(paint, 35.0, glass);
                        c = lerp(c, body, cov * car_weight);
                    }
                }
            }
        }
        c
    }

    /// A block's interior.
    /// `cell` is the block's index, `local` the point from the block's corner, `size` the
    /// block's size and `world` the point in world metres (for the noise), all (north, east).
    fn block(
        &self,
        cell: (i64, i64),
        local: (f64, f64),
        size: (f64, f64),
        world_noise: &impl Fn(WorldNoise) -> f32,
        fp: f64,
    ) -> f32 {
        let ((bi, bj), (n, e), (bn, be)) = (cell, local, size);
        let h = hash2(sub_seed(self.seed, 30), bi, bj);
        let kind = unit_from_hash(h);
        if kind < 0.12 {
            // Park: large, nearly uniform lawn with a faint pattern.
            return 112.0 + 5.0 * world_noise(WorldNoise::Park);
        }
        if kind < 0.2 {
            // Paved plaza: a large uniform area.
            return 165.0 + 3.0 * world_noise(WorldNoise::Plaza);
        }
        let lots_n = 1 + (h >> 20) % 3;
        let lots_e = 1 + (h >> 30) % 2;
        let (ln, le) = (bn / lots_n as f64, be / lots_e as f64);
        let (li, lj) = (
            (floor_i64(n / ln)).clamp(0, lots_n as i64 - 1),
            (floor_i64(e / le)).clamp(0, lots_e as i64 - 1),
        );
        let (n0, e0) = (li as f64 * ln, lj as f64 * le);
        let lot = hash2(h, li, lj);
        let setback = 1.5 + 4.0 * unit_from_hash(lot);
        let (r0n, r1n, r0e, r1e) = (n0 + setback, n0 + ln - setback, e0 + setback, e0 + le - setback);
        let ground = 140.0 + 6.0 * world_noise(WorldNoise::Lot);
        let height = 8.0 + 40.0 * unit_from_hash(lot.rotate_left(11));
        let (sn, se) = (self.shadow.0 * height, self.shadow.1 * height);
        let shadow = rect_coverage(n, e, r0n + sn, r1n + sn, r0e + se, r1e + se, fp)
            * rect_coverage(n, e, n0, n0 + ln, e0, e0 + le, fp);
        let ground = ground * (1.0 - 0.5 * shadow);
        let roof_cov = rect_coverage(n, e, r0n, r1n, r0e, r1e, fp);
        if roof_cov == 0.0 {
            return ground;
        }
        let roof_base = 80.0 + 130.0 * unit_from_hash(lot.rotate_left(23)) as f32;
        let mut roof = roof_base + 3.0 * world_noise(WorldNoise::Roof);
        // Parapet: a 0.6 m rim of a different shade.
        let inner = rect_coverage(n, e, r0n + 0.6, r1n - 0.6, r0e + 0.6, r1e - 0.6, fp);
        roof = lerp(roof_base * 0.8 + 20.0, roof, inner);
        // A roof unit (plant room, skylight) of 3 x 4 m somewhere on the roof.
        let unit_weight = band_weight(6.0, fp);
        if unit_weight > 0.0 && (r1n - r0n) > 8.0 && (r1e - r0e) > 8.0 {
            let un = r0n + 2.0 + (r1n - r0n - 7.0) * unit_from_hash(lot.rotate_left(37));
            let ue = r0e + 2.0 + (r1e - r0e - 7.0) * unit_from_hash(lot.rotate_left(49));
            let cov = rect_coverage(n, e, un, un + 3.0, ue, ue + 4.0, fp);
            let unit_shadow = rect_coverage(
                n,
                e,
                un + 1.5 * self.shadow.0 * 2.0,
                un + 3.0 + 2.0 * self.shadow.0,
                ue + 2.0 * self.shadow.1,
                ue + 4.0 + 2.0 * self.shadow.1,
                fp,
            );
            roof *= 1.0 - 0.4 * unit_shadow * unit_weight;
            roof = lerp(roof, (roof_base + 45.0).min(250.0), cov * unit_weight);
        }
        lerp(ground, roof, roof_cov)
    }
}

impl GroundTexture for City {
    fn albedo(&self, n: f64, e: f64, fp: f64) -> f32 {
        let grain = self.grain.sample(sub_seed(self.seed, 35), n, e, fp);
        let world_noise = |which: WorldNoise| {
            let (fbm, seed) = self.world_noise(which);
            fbm.sample(seed, n, e, fp)
        };
        Self::with_grain(self.layout(n, e, fp, &world_noise), grain)
    }

    /// The same values as `albedo`, with the grain and the noises at world positions
    /// (pavements, roofs) through [`Fbm::sample_grid`], each computed when a point of the
    /// tile first needs it (a tile often lies in one block).
    fn fill(&self, grid: &Grid, fp: f64, out: &mut [f32]) {
        let count = grid.rows * grid.cols;
        let grid_of = |fbm: &Fbm, seed: u64| {
            let mut values = vec![0.0f32; count];
            fbm.sample_grid(seed, grid, fp, &mut values);
            values
        };
        let grain = grid_of(&self.grain, sub_seed(self.seed, 35));
        let world: [std::cell::OnceCell<Vec<f32>>; 4] = Default::default();
        for (i, (row, grain_row)) in out[..count]
            .chunks_exact_mut(grid.cols.max(1))
            .zip(grain.chunks_exact(grid.cols.max(1)))
            .enumerate()
        {
            let n = grid.x(i);
            for (j, (v, &g)) in row.iter_mut().zip(grain_row).enumerate() {
                let k = i * grid.cols + j;
                let world_noise = |which: WorldNoise| {
                    let (fbm, seed) = self.world_noise(which);
                    world[which as usize].get_or_init(|| grid_of(fbm, seed))[k]
                };
                *v = Self::with_grain(self.layout(n, grid.y(j), fp, &world_noise), g);
            }
        }
    }
}

impl City {
    /// The noise and seed of a [`WorldNoise`].
    fn world_noise(&self, which: WorldNoise) -> (&Fbm, u64) {
        match which {
            WorldNoise::Park => (&self.pavement, sub_seed(self.seed, 31)),
            WorldNoise::Plaza => (&self.pavement, sub_seed(self.seed, 32)),
            WorldNoise::Lot => (&self.pavement, sub_seed(self.seed, 33)),
            WorldNoise::Roof => (&self.roof, sub_seed(self.seed, 34)),
        }
    }

    /// The street grid, blocks, roofs and cars at (n, e), without the grain; `world_noise`
    /// gives the value of each [`WorldNoise`] at (n, e).
    fn layout(&self, n: f64, e: f64, fp: f64, world_noise: &impl Fn(WorldNoise) -> f32) -> f32 {
        let (pn, pe, w) = (self.block_north_m, self.block_east_m, self.street_m);
        // A seeded offset of the grid, so different seeds do not share street positions.
        let on = unit_from_hash(hash2(self.seed, 1, 0)) * pn;
        let oe = unit_from_hash(hash2(self.seed, 0, 1)) * pe;
        let (gn, ge) = (n - on, e - oe);
        let (bi, bj) = (floor_i64(gn / pn), floor_i64(ge / pe));
        let (ln, le) = (gn - bi as f64 * pn, ge - bj as f64 * pe);
        // Streets occupy the first `w` metres of each period; block interiors the rest. The
        // street/block boundary is blended over the footprint like any other edge.
        let in_ns_street = edge_coverage(w - le, fp).max(edge_coverage(le - pe, fp));
        let in_ew_street = edge_coverage(w - ln, fp);
        let block = self.block((bi, bj), (ln - w, le - w), (pn - w, pe - w), world_noise, fp);
        if in_ns_street == 0.0 && in_ew_street == 0.0 {
            return block;
        }
        let (street, cov) = if in_ew_street >= in_ns_street {
            // The street along east: across = local north.
            (self.street(ln, ge, fp, bi * 2), in_ew_street)
        } else {
            (self.street(le, gn, fp, bj * 2 + 1), in_ns_street)
        };
        lerp(block, street, cov)
    }
}

/// The city's noises sampled at world positions (the street's asphalt is sampled in street
/// coordinates instead), in the order of their seeds.
#[derive(Clone, Copy)]
enum WorldNoise {
    Park,
    Plaza,
    Lot,
    Roof,
}

/// Water surface albedo: a faint swell (see [`Glints`] for the view-dependent glints).
#[derive(Clone, Debug)]
pub struct Water {
    seed: u64,
    swell: Fbm,
    ripples: Fbm,
}

impl Water {
    /// A water surface from a seed.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            swell: Fbm::new(40.0, 3),
            ripples: Fbm::new(3.0, 4),
        }
    }
}

impl GroundTexture for Water {
    fn albedo(&self, n: f64, e: f64, fp: f64) -> f32 {
        Self::shade(
            self.swell.sample(sub_seed(self.seed, 40), n, e, fp),
            self.ripples.sample(sub_seed(self.seed, 41), n, e, fp),
        )
    }

    /// The same values as `albedo`, with both noises through [`Fbm::sample_grid`].
    fn fill(&self, grid: &Grid, fp: f64, out: &mut [f32]) {
        let count = grid.rows * grid.cols;
        let (mut swell, mut ripples) = (vec![0.0f32; count], vec![0.0f32; count]);
        self.swell
            .sample_grid(sub_seed(self.seed, 40), grid, fp, &mut swell);
        self.ripples
            .sample_grid(sub_seed(self.seed, 41), grid, fp, &mut ripples);
        for ((o, &s), &r) in out[..count].iter_mut().zip(&swell).zip(&ripples) {
            *o = Self::shade(s, r);
        }
    }
}

impl Water {
    /// The albedo from the swell and ripple noise values.
    #[inline]
    fn shade(swell: f32, ripples: f32) -> f32 {
        52.0 + 4.0 * swell + 1.5 * ripples
    }
}

/// Sun glints on water: a function of the world direction of the viewing ray only.
///
/// The glitter pattern (Cox and Munk's sun glitter, modelled crudely) is a Gaussian lobe
/// around the mirror direction of the sun, filled with sparkles from noise over the ray's
/// slopes (d_north/d_down, d_east/d_down). It depends on where the camera looks, not on the
/// surface point, so when the camera translates the glints stay put in the image while the
/// water moves under them: they break brightness constancy as in the flight-speed paper.
#[derive(Clone, Debug)]
pub struct Glints {
    seed: u64,
    /// Unit vector toward the sun, NED.
    sun: Vector3<f64>,
    /// Width of the glitter lobe, radians (10 deg: wave slopes of a light breeze).
    lobe_rad: f64,
    /// Sparkles per unit of ray slope (120: about 9 px apart at f = 1109 px).
    sparkles_per_slope: f64,
    /// Brightness added at the lobe's centre by a full sparkle.
    peak: f32,
    /// The cosine of 3.1 lobe widths: farther from the mirror direction the lobe is below
    /// exp(-9.5), under the 1e-4 cut of [`Glints::brightness`] with room for acos's rounding.
    cull_cos: f64,
}

impl Glints {
    /// Glints for a sun 12 deg from the zenith toward the south, so the glitter is in a
    /// downward camera's view.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Self {
            seed: sub_seed(seed, 50),
            sun: sun_direction(180.0, 78.0),
            lobe_rad: 10f64.to_radians(),
            sparkles_per_slope: 120.0,
            peak: 190.0,
            cull_cos: (3.1 * 10f64.to_radians()).cos(),
        }
    }

    /// Brightness added to a ray of world direction `dir` (pointing down, any length) seen
    /// through an angular footprint of `slope_footprint` (in units of ray slope).
    #[must_use]
    pub fn brightness(&self, dir: &Vector3<f64>, slope_footprint: f64) -> f32 {
        self.brightness_with(
            dir,
            self.sparkle_weight(slope_footprint),
            &mut GradientCell::default(),
        )
    }

    /// The weight of the sparkles at an angular footprint (see [`band_weight`]).
    fn sparkle_weight(&self, slope_footprint: f64) -> f32 {
        band_weight(1.0 / self.sparkles_per_slope, slope_footprint)
    }

    /// [`Glints::brightness`] with the sparkle weight given and the sparkle noise through
    /// `cell` (the same values, for runs of nearby rays).
    #[inline]
    fn brightness_with(&self, dir: &Vector3<f64>, w: f32, cell: &mut GradientCell) -> f32 {
        if dir.z <= 0.0 {
            return 0.0;
        }
        let d = dir.normalize();
        let mirrored = Vector3::new(d.x, d.y, -d.z);
        let cos_angle = mirrored.dot(&self.sun).clamp(-1.0, 1.0);
        // Far outside the lobe (see `cull_cos`): no acos or exp needed.
        if cos_angle < self.cull_cos {
            return 0.0;
        }
        let angle = cos_angle.acos();
        let lobe = (-(angle / self.lobe_rad).powi(2)).exp() as f32;
        if lobe < 1e-4 {
            return 0.0;
        }
        let (sx, sy) = (dir.x / dir.z, dir.y / dir.z);
        let k = self.sparkles_per_slope;
        // Thresholded noise gives sparse, sharp sparkles; its mean (about 0.02) replaces it
        // when the footprint is too coarse to resolve them.
        let sparkle = if w > 0.0 {
            let g = cell.gradient(self.seed, sx * k, sy * k);
            let s = ((g - 0.45) / 0.55).max(0.0);
            s * s
        } else {
            0.0
        };
        let s = lerp(0.02, sparkle, w);
        self.peak * lobe * (0.08 + s)
    }

    /// The glints of one image row summed over each pixel's rays: pixel x's centre ray is
    /// `start + x step` and its rays that plus each of `rays`, summed in that order, seen
    /// through `slope_footprint`. The same values as summing [`Glints::brightness`], with the
    /// sparkle lattice cell of each ray kept from pixel to pixel (about nine pixels share one).
    pub fn row_sums(
        &self,
        start: &Vector3<f64>,
        step: &Vector3<f64>,
        rays: &[Vector3<f64>],
        slope_footprint: f64,
        out: &mut [f32],
    ) {
        let w = self.sparkle_weight(slope_footprint);
        let mut cells = vec![GradientCell::default(); rays.len()];
        for (x, px) in out.iter_mut().enumerate() {
            let centre = start + step * x as f64;
            *px = rays
                .iter()
                .zip(cells.iter_mut())
                .map(|(r, cell)| self.brightness_with(&(centre + r), w, cell))
                .sum();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_stay_in_the_intensity_range() {
        let textures: [Box<dyn GroundTexture>; 3] = [
            Box::new(Forest::new(3)),
            Box::new(City::new(3)),
            Box::new(Water::new(3)),
        ];
        for t in &textures {
            for i in 0..500 {
                let (n, e) = (f64::from(i) * 1.37 - 300.0, f64::from(i) * 0.91 + 17.0);
                for fp in [0.0, 0.05, 0.5, 5.0, 50.0] {
                    let a = t.albedo(n, e, fp);
                    assert!((0.0..=255.0).contains(&a), "{a} at ({n}, {e}) fp {fp}");
                }
            }
        }
    }

    #[test]
    fn tile_fills_equal_point_evaluation_bit_for_bit() {
        let textures: [Box<dyn GroundTexture>; 3] = [
            Box::new(Forest::new(5)),
            Box::new(City::new(5)),
            Box::new(Water::new(5)),
        ];
        // Level-0 and coarser tiles, one straddling a clearing edge and the grid origin, and
        // whole level-0 and level-1 tiles (many crown cells and runs of them).
        for (x0, y0, step, rows, cols) in [
            (-4.0, -4.0, 0.125, 23, 19),
            (816.0, -1232.0, 0.125, 23, 19),
            (-64.0, 128.0, 1.0, 23, 19),
            (0.0, 0.0, 8.0, 23, 19),
            (296.0, 48.0, 0.125, 65, 65),
            (-1000.0, 2040.0, 0.25, 65, 65),
        ] {
            let grid = Grid {
                x0,
                y0,
                step,
                rows,
                cols,
            };
            for t in &textures {
                let mut out = vec![0.0f32; grid.rows * grid.cols];
                t.fill(&grid, step, &mut out);
                for i in 0..grid.rows {
                    for j in 0..grid.cols {
                        let want = t.albedo(grid.x(i), grid.y(j), step);
                        let got = out[i * grid.cols + j];
                        assert_eq!(
                            got.to_bits(),
                            want.to_bits(),
                            "({i}, {j}) of {grid:?}: {got} vs {want}"
                        );
                    }
                }
            }
        }
    }

    /// The row sums against per-ray [`Glints::brightness`], bit for bit, over rows that
    /// cross the lobe's edge (the cull) and at a footprint that fades the sparkles.
    #[test]
    fn glint_row_sums_equal_per_ray_brightness() {
        let g = Glints::new(4);
        let rays = [
            Vector3::new(0.0003, -0.0002, 0.0),
            Vector3::new(-0.0002, 0.0004, 0.0),
            Vector3::new(0.0001, 0.0001, 0.0001),
        ];
        let mut culled = 0;
        for (start, fp) in [
            (Vector3::new(-0.25, -0.7, 1.0), 1e-3),
            (Vector3::new(-0.45, -0.7, 1.0), 1e-3),
            (Vector3::new(-0.2, -0.7, 1.0), 0.006),
        ] {
            let step = Vector3::new(0.0, 0.0009, 0.0);
            let mut sums = vec![0.0f32; 1500];
            g.row_sums(&start, &step, &rays, fp, &mut sums);
            for (x, &got) in sums.iter().enumerate() {
                let centre = start + step * x as f64;
                let want: f32 = rays.iter().map(|r| g.brightness(&(centre + r), fp)).sum();
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "x {x} of {start:?}: {got} vs {want}"
                );
                culled += usize::from(got == 0.0);
            }
            assert!(sums.iter().any(|&v| v > 1.0), "no lobe along {start:?}");
        }
        assert!(culled > 100, "the rows must leave the lobe: {culled}");
    }

    #[test]
    fn glints_depend_on_direction_not_position() {
        let g = Glints::new(1);
        // The mirror direction of the sun gets the lobe; straight down 12 deg away gets less,
        // and a ray 60 deg away gets nothing.
        let toward = Vector3::new(g.sun.x, g.sun.y, -g.sun.z);
        assert!(g.brightness(&toward, 1.0) > g.brightness(&Vector3::new(0.0, 0.0, 1.0), 1.0) * 0.99);
        assert_eq!(g.brightness(&Vector3::new(1.0, 1.0, 0.3), 1.0), 0.0);
        // The same direction at any length (any surface point along it) gives the same value.
        let d = Vector3::new(-0.1, 0.05, 1.0);
        assert!((g.brightness(&d, 1e-3) - g.brightness(&(d * 7.0), 1e-3)).abs() < 1e-3);
    }
}
