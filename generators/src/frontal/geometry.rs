//! Analytic ray intersection for the frontal scenes: vertical cylinders (trunks, poles),
//! axis-aligned boxes (walls, crates), the ground plane down = 0 and a sky at infinity.
//!
//! # Algorithm
//! Each solid is intersected in closed form: a box by the slab method (Kay and Kajiya,
//! "Ray tracing complex scenes", SIGGRAPH 1986), a vertical cylinder by the quadratic of its
//! horizontal circle intersected with the height slab, so both expose their entry face. The
//! nearest entry in front of the origin wins (correct occlusion); the ground is hit when the
//! ray descends and nothing is nearer; otherwise the ray sees the sky.
//!
//! Every solid is a vertical prism, so whether a ray from a given origin can meet it depends
//! only on the azimuth of the ray's horizontal part. [`AzimuthIndex`] bins the solids by the
//! azimuth interval they subtend from one origin (a camera position), sorted by horizontal
//! distance, so a ray tests the one or two solids of its bin and stops at the first hit that is
//! nearer than the next candidate. The bins are conservative, so the index changes speed only.
//! With no roll or pitch every ray of an image column shares its horizontal direction, so
//! [`ColumnIndex`] does the bin lookup and the horizontal half of each intersection (a cylinder's
//! quadratic, a box's north and east slabs) once per column; a ray then only meets the vertical
//! slabs. When the camera is between the ground and every candidate's top, [`ColumnSpans`]
//! reduces a column further to open intervals of the ray's vertical slope, one per side
//! entry, so a ray is a few comparisons. [`AzimuthIndex::solid_before`] is the occlusion
//! (any-hit) query of the flow truth; [`AzimuthIndex::unblocked_slopes`] bounds, for one
//! horizontal direction, the slopes it can answer true for. Hits record the face entered
//! ([`Entry`]); surface coordinates and incidence (an atan2 and square roots) are derived only
//! for shaded rays ([`Hit::shading`]).
//!
//! # Conventions
//! World NED in metres (down = 0 is the ground; solids stand on it, `height` metres tall, so
//! they occupy down in [-height, 0]). A ray is `origin + t * dir`; the renderer scales `dir` so
//! that its camera-z component is 1, making `t` the depth along the optical axis. A ray that
//! starts inside a solid does not see that solid (the scene is viewed from outside).

use nalgebra::Vector3;

/// Rays must travel at least this far (metres of `t`) before a hit counts.
const MIN_HIT_T: f64 = 1e-9;
/// Number of azimuth bins over the full circle.
const AZIMUTH_BINS: usize = 4096;

/// A vertical cylinder standing on the ground.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder {
    /// Axis position, world north and east, metres.
    pub north_m: f64,
    pub east_m: f64,
    pub radius_m: f64,
    pub height_m: f64,
}

/// An axis-aligned box in world NED (`min` and `max` corners, down in [-height, 0]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AaBox {
    pub min: Vector3<f64>,
    pub max: Vector3<f64>,
}

impl AaBox {
    /// A box standing on the ground centred at (north, east).
    #[must_use]
    pub fn standing(north_m: f64, east_m: f64, size_north_m: f64, size_east_m: f64, height_m: f64) -> Self {
        Self {
            min: Vector3::new(
                north_m - size_north_m / 2.0,
                east_m - size_east_m / 2.0,
                -height_m,
            ),
            max: Vector3::new(north_m + size_north_m / 2.0, east_m + size_east_m / 2.0, 0.0),
        }
    }

    /// The four vertical edges (north, east).
    #[must_use]
    pub fn footprint_corners(&self) -> [[f64; 2]; 4] {
        [
            [self.min.x, self.min.y],
            [self.max.x, self.min.y],
            [self.max.x, self.max.y],
            [self.min.x, self.max.y],
        ]
    }
}

/// The shape of a solid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Cylinder(Cylinder),
    Box(AaBox),
}

impl Shape {
    /// Horizontal centre (north, east).
    #[must_use]
    pub fn centre(&self) -> [f64; 2] {
        match self {
            Self::Cylinder(c) => [c.north_m, c.east_m],
            Self::Box(b) => [(b.min.x + b.max.x) / 2.0, (b.min.y + b.max.y) / 2.0],
        }
    }

    /// Height above the ground, metres.
    #[must_use]
    pub fn height_m(&self) -> f64 {
        match self {
            Self::Cylinder(c) => c.height_m,
            Self::Box(b) => -b.min.z,
        }
    }

    /// Horizontal distance from (n, e) to the nearest point of the footprint (0 inside).
    #[must_use]
    pub fn horizontal_distance(&self, n: f64, e: f64) -> f64 {
        match self {
            Self::Cylinder(c) => ((c.north_m - n).hypot(c.east_m - e) - c.radius_m).max(0.0),
            Self::Box(b) => {
                let dn = (b.min.x - n).max(n - b.max.x).max(0.0);
                let de = (b.min.y - e).max(e - b.max.y).max(0.0);
                dn.hypot(de)
            }
        }
    }
}

/// Where on a solid a ray entered, with the surface coordinates the textures use (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Surface {
    /// Cylinder side: arc length around the axis (from north, toward east) and height up.
    CylinderSide { arc_m: f64, up_m: f64 },
    /// A flat face: two in-plane coordinates in metres (east/up on a north-facing face,
    /// north/up on an east-facing face, north/east on a top).
    Face { a_m: f64, b_m: f64 },
}

/// A ray's entry into a solid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolidHit {
    pub t: f64,
    pub surface: Surface,
    /// Cosine between the ray and the outward normal, |cos|, for the texture footprint.
    pub cos_incidence: f64,
}

/// Entry of the ray into the interval [lo, hi] along one axis: (t_enter, t_exit), or `None`
/// when the ray is parallel to the slab and outside it.
#[inline]
fn slab(o: f64, d: f64, lo: f64, hi: f64) -> Option<(f64, f64)> {
    if d == 0.0 {
        return (o >= lo && o <= hi).then_some((f64::NEG_INFINITY, f64::INFINITY));
    }
    let inv = 1.0 / d;
    let (t0, t1) = ((lo - o) * inv, (hi - o) * inv);
    Some(if t0 < t1 { (t0, t1) } else { (t1, t0) })
}

/// Which face of a solid a ray entered by: enough to derive the surface coordinates and the
/// incidence later, so rays that are never shaded (truth rays, samples merged into a
/// pixel's group) skip the atan2 and the square roots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Entry {
    /// A cylinder's side.
    CylinderSide,
    /// A box face facing north or south (normal along north).
    NorthFace,
    /// A box face facing east or west (normal along east).
    EastFace,
    /// A horizontal face: a box top or a cylinder cap.
    Top,
}

impl Entry {
    /// Surface coordinates and |cos incidence| of the entry at `t` along `o + t d` into `shape`.
    #[must_use]
    #[inline]
    pub fn surface(self, shape: &Shape, o: &Vector3<f64>, d: &Vector3<f64>, t: f64) -> (Surface, f64) {
        let p = o + d * t;
        let dn = d.norm();
        match (self, shape) {
            (Self::CylinderSide, Shape::Cylinder(c)) => {
                let (nx, ny) = ((p.x - c.north_m) / c.radius_m, (p.y - c.east_m) / c.radius_m);
                let cos = ((nx * d.x + ny * d.y) / dn).abs();
                (
                    Surface::CylinderSide {
                        arc_m: ny.atan2(nx) * c.radius_m,
                        up_m: -p.z,
                    },
                    cos,
                )
            }
            (Self::NorthFace, _) => (Surface::Face { a_m: p.y, b_m: -p.z }, (d.x / dn).abs()),
            (Self::EastFace, _) => (Surface::Face { a_m: p.x, b_m: -p.z }, (d.y / dn).abs()),
            _ => (Surface::Face { a_m: p.x, b_m: p.y }, (d.z / dn).abs()),
        }
    }
}

impl Cylinder {
    /// Where the horizontal motion `o + t (dx, dy)` (not both zero) is inside the cylinder's
    /// circle: `(t_in, t_out)`, `None` when it misses the circle.
    #[must_use]
    #[inline(always)]
    pub fn side_interval(&self, o: &Vector3<f64>, dx: f64, dy: f64) -> Option<(f64, f64)> {
        let (px, py) = (o.x - self.north_m, o.y - self.east_m);
        let a = dx * dx + dy * dy;
        let c0 = px * px + py * py - self.radius_m * self.radius_m;
        let b = px * dx + py * dy;
        let disc = b * b - a * c0;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        Some(((-b - s) / a, (-b + s) / a))
    }

    /// The ray parameter and face of the entry, `None` for a miss or a ray starting inside.
    #[must_use]
    #[inline(always)]
    pub fn entry(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, Entry)> {
        let (side_in, side_out) = if d.x * d.x + d.y * d.y == 0.0 {
            // A vertical ray: inside the circle or not at all.
            let (px, py) = (o.x - self.north_m, o.y - self.east_m);
            if px * px + py * py - self.radius_m * self.radius_m > 0.0 {
                return None;
            }
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            self.side_interval(o, d.x, d.y)?
        };
        let (z_in, z_out) = slab(o.z, d.z, -self.height_m, 0.0)?;
        let enter = side_in.max(z_in);
        let exit = side_out.min(z_out);
        if !(enter > MIN_HIT_T && enter < exit) {
            return None;
        }
        Some((
            enter,
            if side_in >= z_in {
                Entry::CylinderSide
            } else {
                Entry::Top
            },
        ))
    }
}

impl AaBox {
    /// The ray parameter and face of the entry, `None` for a miss or a ray starting inside.
    #[must_use]
    #[inline(always)]
    pub fn entry(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, Entry)> {
        let (n0, n1) = slab(o.x, d.x, self.min.x, self.max.x)?;
        let (e0, e1) = slab(o.y, d.y, self.min.y, self.max.y)?;
        let (z0, z1) = slab(o.z, d.z, self.min.z, self.max.z)?;
        let enter = n0.max(e0).max(z0);
        let exit = n1.min(e1).min(z1);
        if !(enter > MIN_HIT_T && enter < exit) {
            return None;
        }
        let entry = if enter == n0 {
            Entry::NorthFace
        } else if enter == e0 {
            Entry::EastFace
        } else {
            Entry::Top
        };
        Some((enter, entry))
    }
}

impl Shape {
    /// The ray's entry into the solid with its surface point, `None` for a miss or a ray
    /// starting inside.
    #[must_use]
    #[inline]
    pub fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<SolidHit> {
        let (t, entry) = self.entry(o, d)?;
        let (surface, cos_incidence) = entry.surface(self, o, d, t);
        Some(SolidHit {
            t,
            surface,
            cos_incidence,
        })
    }

    /// The ray parameter and face of the entry into the solid.
    #[must_use]
    #[inline(always)]
    pub fn entry(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, Entry)> {
        match self {
            Self::Cylinder(c) => c.entry(o, d),
            Self::Box(b) => b.entry(o, d),
        }
    }
}

/// What a traced ray met.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HitTarget {
    /// Nothing: the sky at infinity.
    Sky,
    /// The ground plane down = 0.
    Ground,
    /// Solid number `index` of the world, entered by `entry` (see [`Hit::shading`]).
    Solid { index: u32, entry: Entry },
}

/// The nearest hit of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter (infinite for the sky).
    pub t: f64,
    pub target: HitTarget,
}

impl Hit {
    /// Nothing hit: the sky at infinity.
    pub const SKY: Hit = Hit {
        t: f64::INFINITY,
        target: HitTarget::Sky,
    };

    /// The nearest solid `best` (solid index and entry, at `best_t`) if any, else the ground
    /// at `ground_t` if it is finite, else the sky.
    #[inline]
    fn solid_or_ground(best: Option<(u32, Entry)>, best_t: f64, ground_t: f64) -> Hit {
        match best {
            Some((index, entry)) => Hit {
                t: best_t,
                target: HitTarget::Solid { index, entry },
            },
            None if ground_t.is_finite() => Hit {
                t: ground_t,
                target: HitTarget::Ground,
            },
            None => Hit::SKY,
        }
    }

    /// Surface coordinates (`None` off the solids) and |cos| between the ray `o + t d` and the
    /// surface normal (1 for the sky), computed on demand: only shaded rays need them.
    #[must_use]
    #[inline]
    pub fn shading(&self, world: &World, o: &Vector3<f64>, d: &Vector3<f64>) -> (Option<Surface>, f64) {
        match self.target {
            HitTarget::Sky => (None, 1.0),
            HitTarget::Ground => (None, d.z / d.norm()),
            HitTarget::Solid { index, entry } => {
                let (surface, cos) = entry.surface(&world.solids[index as usize], o, d, self.t);
                (Some(surface), cos)
            }
        }
    }
}

/// The solids of a scene, with the ground plane and the sky.
#[derive(Clone, Debug, Default)]
pub struct World {
    pub solids: Vec<Shape>,
    /// Whether the ground plane down = 0 exists.
    pub ground: bool,
}

/// Pseudo-angle of the direction (x, y): monotone in the angle from +x toward +y, in [0, 4).
/// It replaces atan2 in the per-ray bin lookup (one division instead of a transcendental).
#[must_use]
#[inline]
fn pseudo_angle(x: f64, y: f64) -> f64 {
    let p = y / (x.abs() + y.abs());
    if x < 0.0 {
        2.0 - p
    } else if y < 0.0 {
        4.0 + p
    } else {
        p
    }
}

#[inline]
fn azimuth_bin(p: f64) -> usize {
    ((p * (AZIMUTH_BINS as f64 / 4.0)) as usize).min(AZIMUTH_BINS - 1)
}

/// Solids binned by the azimuth interval they subtend from one origin (see the module docs).
#[derive(Clone, Debug)]
pub struct AzimuthIndex {
    origin: Vector3<f64>,
    /// CSR layout: bin b holds `items[offsets[b]..offsets[b + 1]]`, nearest first.
    offsets: Vec<u32>,
    items: Vec<u32>,
    /// Horizontal distance from the origin to each solid's footprint.
    near_m: Vec<f64>,
    /// Down coordinate of each solid's top (-height).
    top_z: Vec<f64>,
}

impl AzimuthIndex {
    /// Bins the world's solids as seen from `origin`. Solids that contain the origin
    /// horizontally are left out: a ray from inside a solid does not see it.
    #[must_use]
    pub fn new(world: &World, origin: &Vector3<f64>) -> Self {
        let mut ranges: Vec<(u32, usize, usize)> = Vec::with_capacity(world.solids.len());
        let mut near_m = Vec::with_capacity(world.solids.len());
        for (i, shape) in world.solids.iter().enumerate() {
            let near = shape.horizontal_distance(origin.x, origin.y);
            near_m.push(near);
            if near <= 0.0 {
                continue;
            }
            let [cn, ce] = shape.centre();
            let centre = (ce - origin.y).atan2(cn - origin.x);
            let (lo, hi) = match shape {
                Shape::Cylinder(c) => {
                    let dist = (cn - origin.x).hypot(ce - origin.y);
                    let half = (c.radius_m / dist).min(1.0).asin();
                    (centre - half, centre + half)
                }
                Shape::Box(b) => {
                    let (mut lo, mut hi) = (0.0f64, 0.0f64);
                    for [n, e] in b.footprint_corners() {
                        let a = (e - origin.y).atan2(n - origin.x) - centre;
                        let a = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                            - std::f64::consts::PI;
                        lo = lo.min(a);
                        hi = hi.max(a);
                    }
                    (centre + lo, centre + hi)
                }
            };
            // Widen by a little more than one bin so rounding never drops a candidate.
            let margin = 2.0 * std::f64::consts::TAU / AZIMUTH_BINS as f64;
            let (lo, hi) = (lo - margin, hi + margin);
            if hi - lo >= std::f64::consts::TAU - 1e-9 {
                ranges.push((i as u32, 0, AZIMUTH_BINS - 1));
                continue;
            }
            let b0 = azimuth_bin(pseudo_angle(lo.cos(), lo.sin()));
            let b1 = azimuth_bin(pseudo_angle(hi.cos(), hi.sin()));
            if b0 <= b1 {
                ranges.push((i as u32, b0, b1));
            } else {
                ranges.push((i as u32, b0, AZIMUTH_BINS - 1));
                ranges.push((i as u32, 0, b1));
            }
        }
        let mut counts = vec![0u32; AZIMUTH_BINS + 1];
        for &(_, b0, b1) in &ranges {
            for c in &mut counts[b0..=b1] {
                *c += 1;
            }
        }
        let mut offsets = vec![0u32; AZIMUTH_BINS + 1];
        for b in 0..AZIMUTH_BINS {
            offsets[b + 1] = offsets[b] + counts[b];
        }
        let mut fill = offsets.clone();
        let mut items = vec![0u32; offsets[AZIMUTH_BINS] as usize];
        for &(i, b0, b1) in &ranges {
            for f in &mut fill[b0..=b1] {
                items[*f as usize] = i;
                *f += 1;
            }
        }
        for b in 0..AZIMUTH_BINS {
            let bin = &mut items[offsets[b] as usize..offsets[b + 1] as usize];
            bin.sort_by(|&x, &y| near_m[x as usize].total_cmp(&near_m[y as usize]).then(x.cmp(&y)));
        }
        Self {
            origin: *origin,
            offsets,
            items,
            near_m,
            top_z: world.solids.iter().map(|shape| -shape.height_m()).collect(),
        }
    }

    /// The origin the index was built for.
    #[must_use]
    pub fn origin(&self) -> &Vector3<f64> {
        &self.origin
    }

    /// The nearest hit of the ray `origin + t d` (the index's origin).
    #[must_use]
    #[inline]
    pub fn trace(&self, world: &World, d: &Vector3<f64>) -> Hit {
        let o = &self.origin;
        // The ground first: its distance bounds the solids worth testing.
        let ground_t = if world.ground && d.z > 0.0 && o.z < 0.0 {
            -o.z / d.z
        } else {
            f64::INFINITY
        };
        let mut best_t = ground_t;
        let mut best: Option<(u32, Entry)> = None;
        let horizontal = (d.x * d.x + d.y * d.y).sqrt();
        if horizontal > 0.0 {
            let b = azimuth_bin(pseudo_angle(d.x, d.y));
            for &i in &self.items[self.offsets[b] as usize..self.offsets[b + 1] as usize] {
                // Candidates are sorted by horizontal distance: none further can be nearer.
                if self.near_m[i as usize] > best_t * horizontal {
                    break;
                }
                if let Some((t, entry)) = world.solids[i as usize].entry(o, d)
                    && t < best_t
                {
                    best_t = t;
                    best = Some((i, entry));
                }
            }
        } else {
            for (i, s) in world.solids.iter().enumerate() {
                if self.near_m[i] > 0.0
                    && let Some((t, entry)) = s.entry(o, d)
                    && t < best_t
                {
                    best_t = t;
                    best = Some((i as u32, entry));
                }
            }
        }
        Hit::solid_or_ground(best, best_t, ground_t)
    }
}

/// One solid's part of a column: its horizontal entry and exit along the column's rays,
/// which depend on the horizontal direction only (every solid is a vertical prism).
#[derive(Clone, Copy, Debug)]
struct ColumnCandidate {
    index: u32,
    near_m: f64,
    /// Ray parameters of the horizontal entry and exit (a cylinder's side, a box's footprint).
    h_in: f64,
    h_out: f64,
    /// The face entered when the horizontal entry is the entry.
    h_entry: Entry,
    /// The solid's vertical slab, down in [z_lo, z_hi].
    z_lo: f64,
    z_hi: f64,
}

/// Per-column candidates for rays that share their horizontal direction: with no roll or
/// pitch every ray of an image column does, so the azimuth lookup and the horizontal half of
/// each intersection are done once per column and a ray only intersects the vertical slabs.
/// It computes the same expressions on the same values as [`AzimuthIndex::trace`], so the
/// hits are the same.
#[derive(Clone, Debug)]
pub struct ColumnIndex {
    /// Per column: candidates `cands[start..end]` (nearest first) and the horizontal norm.
    columns: Vec<(u32, u32, f64)>,
    cands: Vec<ColumnCandidate>,
}

impl AzimuthIndex {
    /// Column candidates for horizontal directions (north, east), one per column; `None` when
    /// a direction is vertical (such rays go through [`AzimuthIndex::trace`]).
    #[must_use]
    pub fn columns(&self, world: &World, directions: &[(f64, f64)]) -> Option<ColumnIndex> {
        let o = &self.origin;
        let mut columns = Vec::with_capacity(directions.len());
        let mut cands = Vec::new();
        for &(dx, dy) in directions {
            let horizontal = (dx * dx + dy * dy).sqrt();
            if !(horizontal > 0.0) {
                return None;
            }
            let start = cands.len() as u32;
            let b = azimuth_bin(pseudo_angle(dx, dy));
            for &i in &self.items[self.offsets[b] as usize..self.offsets[b + 1] as usize] {
                let near_m = self.near_m[i as usize];
                let cand = match &world.solids[i as usize] {
                    Shape::Cylinder(c) => {
                        // A horizontal miss still bounds the search like a candidate does:
                        // it is kept with an empty interval.
                        let (t0, t1) = c
                            .side_interval(o, dx, dy)
                            .unwrap_or((f64::INFINITY, f64::NEG_INFINITY));
                        (t0, t1, Entry::CylinderSide, -c.height_m, 0.0)
                    }
                    Shape::Box(bx) => {
                        match (
                            slab(o.x, dx, bx.min.x, bx.max.x),
                            slab(o.y, dy, bx.min.y, bx.max.y),
                        ) {
                            (Some((n0, n1)), Some((e0, e1))) => (
                                n0.max(e0),
                                n1.min(e1),
                                if n0 >= e0 {
                                    Entry::NorthFace
                                } else {
                                    Entry::EastFace
                                },
                                bx.min.z,
                                bx.max.z,
                            ),
                            _ => (
                                f64::INFINITY,
                                f64::NEG_INFINITY,
                                Entry::NorthFace,
                                bx.min.z,
                                bx.max.z,
                            ),
                        }
                    }
                };
                cands.push(ColumnCandidate {
                    index: i,
                    near_m,
                    h_in: cand.0,
                    h_out: cand.1,
                    h_entry: cand.2,
                    z_lo: cand.3,
                    z_hi: cand.4,
                });
            }
            columns.push((start, cands.len() as u32, horizontal));
        }
        Some(ColumnIndex { columns, cands })
    }
}

impl ColumnIndex {
    /// The nearest hit of the ray `origin + t d` whose horizontal direction is that of
    /// `column` (the origin of the index the columns were built from).
    #[must_use]
    #[inline]
    pub fn trace(&self, world: &World, origin: &Vector3<f64>, column: usize, d: &Vector3<f64>) -> Hit {
        let o = origin;
        let ground_t = if world.ground && d.z > 0.0 && o.z < 0.0 {
            -o.z / d.z
        } else {
            f64::INFINITY
        };
        let mut best_t = ground_t;
        let mut best: Option<(u32, Entry)> = None;
        let (start, end, horizontal) = self.columns[column];
        // The vertical slab of `slab`, with its one division hoisted out of the loop.
        let inv_dz = 1.0 / d.z;
        for c in &self.cands[start as usize..end as usize] {
            if c.near_m > best_t * horizontal {
                break;
            }
            if !(c.h_in <= c.h_out) {
                continue;
            }
            let (z_in, z_out) = if d.z == 0.0 {
                if !(o.z >= c.z_lo && o.z <= c.z_hi) {
                    continue;
                }
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                let (t0, t1) = ((c.z_lo - o.z) * inv_dz, (c.z_hi - o.z) * inv_dz);
                if t0 < t1 { (t0, t1) } else { (t1, t0) }
            };
            let enter = c.h_in.max(z_in);
            let exit = c.h_out.min(z_out);
            if enter > MIN_HIT_T && enter < exit && enter < best_t {
                best_t = enter;
                best = Some((c.index, if c.h_in >= z_in { c.h_entry } else { Entry::Top }));
            }
        }
        Hit::solid_or_ground(best, best_t, ground_t)
    }
}

/// A side entry of one column: rays of the column whose vertical slope (the ray's down
/// component, horizontal part fixed) lies strictly inside (`s_lo`, `s_hi`) enter solid `index`
/// through its side at `t`.
#[derive(Clone, Copy, Debug)]
struct SideSpan {
    s_lo: f64,
    s_hi: f64,
    t: f64,
    index: u32,
    entry: Entry,
    /// The entry's first surface coordinate (arc length or face coordinate, the same for
    /// every ray of the column) and |n . d| of the horizontal part (the incidence's numerator).
    a_m: f64,
    cos_numerator: f64,
}

/// Per-column hits as intervals of the vertical slope, for a camera inside every candidate's
/// vertical slab (between the ground and the solid's top, as a UAV among trunks and walls is).
///
/// # Algorithm
/// Along a column's rays `o + t (dx, dy, s)` a solid's horizontal entry `h_in` is fixed; the
/// ray is still inside the vertical slab [z_lo, z_hi] there when z_lo < o.z + h_in s < z_hi, an
/// open interval of s. Side hits are at the fixed t = `h_in`, so the nearest hit of a ray is
/// the first interval (sorted by `h_in`) that contains its slope, else the ground (slope
/// descending) or the sky. A column where the camera is outside some candidate's slab (above a
/// crate, so tops are visible) keeps the exact [`ColumnIndex::trace`]. Hits equal the column
/// index's except for slopes within rounding of an interval's end.
#[derive(Clone, Debug)]
pub struct ColumnSpans {
    /// Per column: spans `spans[start..end]`, nearest first, and whether the column falls back
    /// to the exact trace.
    columns: Vec<(u32, u32, bool)>,
    /// Per column: the smallest `s_lo` and the largest `s_hi` of its spans (see
    /// [`Self::slope_hull`]).
    hulls: Vec<(f64, f64)>,
    spans: Vec<SideSpan>,
    exact: ColumnIndex,
}

impl ColumnIndex {
    /// The slope intervals of every column, seen from `origin` (the index's origin);
    /// `directions` are the columns' horizontal directions the index was built from.
    #[must_use]
    pub fn spans(&self, world: &World, origin: &Vector3<f64>, directions: &[(f64, f64)]) -> ColumnSpans {
        let oz = origin.z;
        let mut columns = Vec::with_capacity(self.columns.len());
        let mut hulls = Vec::with_capacity(self.columns.len());
        let mut spans = Vec::new();
        for (&(start, end, horizontal), &(dx, dy)) in self.columns.iter().zip(directions) {
            let first = spans.len();
            let level = Vector3::new(dx, dy, 0.0);
            let mut exact = false;
            for c in &self.cands[start as usize..end as usize] {
                if !(c.z_lo < oz && oz < c.z_hi) {
                    exact = true;
                    break;
                }
                if !(c.h_in > MIN_HIT_T && c.h_in < c.h_out) {
                    continue;
                }
                let (surface, cos) =
                    c.h_entry
                        .surface(&world.solids[c.index as usize], origin, &level, c.h_in);
                let a_m = match surface {
                    Surface::CylinderSide { arc_m, .. } => arc_m,
                    Surface::Face { a_m, .. } => a_m,
                };
                spans.push(SideSpan {
                    s_lo: (c.z_lo - oz) / c.h_in,
                    s_hi: (c.z_hi - oz) / c.h_in,
                    t: c.h_in,
                    index: c.index,
                    entry: c.h_entry,
                    a_m,
                    cos_numerator: cos * horizontal,
                });
            }
            if exact {
                spans.truncate(first);
            } else {
                // Nearest first; ties keep the candidates' order, as the exact trace does.
                spans[first..].sort_by(|a, b| a.t.total_cmp(&b.t));
            }
            columns.push((first as u32, spans.len() as u32, exact));
            hulls.push(if exact {
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                spans[first..]
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), span| {
                        (lo.min(span.s_lo), hi.max(span.s_hi))
                    })
            });
        }
        ColumnSpans {
            columns,
            hulls,
            spans,
            exact: self.clone(),
        }
    }
}

impl ColumnSpans {
    /// The nearest hit of the ray `origin + t d` whose horizontal direction is that of
    /// `column` (see [`ColumnIndex::trace`]).
    #[must_use]
    #[inline(always)]
    pub fn trace(&self, world: &World, origin: &Vector3<f64>, column: usize, d: &Vector3<f64>) -> Hit {
        let (start, end, exact) = self.columns[column];
        if exact {
            return self.trace_exact(world, origin, column, d);
        }
        let s = d.z;
        for span in &self.spans[start as usize..end as usize] {
            if s > span.s_lo && s < span.s_hi {
                return Hit {
                    t: span.t,
                    target: HitTarget::Solid {
                        index: span.index,
                        entry: span.entry,
                    },
                };
            }
        }
        if world.ground && s > 0.0 && origin.z < 0.0 {
            Hit {
                t: -origin.z / s,
                target: HitTarget::Ground,
            }
        } else {
            Hit::SKY
        }
    }

    /// Bounds (lo, hi) of `column`'s span slopes: a ray of the column whose slope s is not in
    /// the open interval (lo, hi) meets no span, so [`Self::trace`] gives it the ground when
    /// the world has one, s > 0 and the origin is above it, and the sky otherwise. A column
    /// that falls back to the exact trace has the whole line as its bounds.
    #[must_use]
    #[inline(always)]
    pub fn slope_hull(&self, column: usize) -> (f64, f64) {
        self.hulls[column]
    }

    /// The exact trace of a column that has no spans (kept out of line: it is rare).
    #[cold]
    #[inline(never)]
    fn trace_exact(&self, world: &World, origin: &Vector3<f64>, column: usize, d: &Vector3<f64>) -> Hit {
        self.exact.trace(world, origin, column, d)
    }

    /// The nearest side entry of `column` (none for a column that keeps the exact trace):
    /// (s_lo, s_hi, the hit). A ray of the column whose slope is strictly inside (s_lo, s_hi)
    /// has that hit in [`Self::trace`].
    #[must_use]
    pub fn first_side(&self, column: usize) -> Option<(f64, f64, Hit)> {
        let (start, end, _) = self.columns[column];
        self.spans[start as usize..end as usize].first().map(|span| {
            (
                span.s_lo,
                span.s_hi,
                Hit {
                    t: span.t,
                    target: HitTarget::Solid {
                        index: span.index,
                        entry: span.entry,
                    },
                },
            )
        })
    }

    /// The side entries of `column` as (solid index, ray parameter), nearest first (none for a
    /// column that keeps the exact trace).
    pub fn sides(&self, column: usize) -> impl Iterator<Item = (u32, f64)> + '_ {
        let (start, end, _) = self.columns[column];
        self.spans[start as usize..end as usize]
            .iter()
            .map(|span| (span.index, span.t))
    }

    /// For a side hit of solid `index` in `column`: the first surface coordinate and the
    /// numerator of |cos incidence| (divide by |d|), both the same along the column.
    #[must_use]
    #[inline]
    pub fn side_surface(&self, column: usize, index: u32) -> Option<(f64, f64)> {
        let (start, end, _) = self.columns[column];
        self.spans[start as usize..end as usize]
            .iter()
            .find(|span| span.index == index)
            .map(|span| (span.a_m, span.cos_numerator))
    }

    /// Whether `column` has a slope `s` within `tol` (relative) of one of its interval ends,
    /// where rounding may decide the hit differently from the exact trace.
    #[must_use]
    pub fn near_an_end(&self, column: usize, s: f64, tol: f64) -> bool {
        let (start, end, _) = self.columns[column];
        self.spans[start as usize..end as usize].iter().any(|span| {
            (s - span.s_lo).abs() <= tol * span.s_lo.abs().max(1e-300)
                || (s - span.s_hi).abs() <= tol * span.s_hi.abs().max(1e-300)
        })
    }
}

impl AzimuthIndex {
    /// Whether a solid meets the ray `origin + t d` (the index's origin) at some t < `limit`:
    /// the occlusion query of the flow truth, with the trace's nearest-first early exit. The
    /// ground is not tested (it cannot hide a point above it from a camera above it).
    #[must_use]
    #[inline(always)]
    pub fn solid_before(&self, world: &World, d: &Vector3<f64>, limit: f64) -> bool {
        let o = &self.origin;
        let horizontal = (d.x * d.x + d.y * d.y).sqrt();
        if horizontal > 0.0 {
            let b = azimuth_bin(pseudo_angle(d.x, d.y));
            for &i in &self.items[self.offsets[b] as usize..self.offsets[b + 1] as usize] {
                let near = self.near_m[i as usize];
                if near > limit * horizontal {
                    return false;
                }
                // A rising ray already above the top where it reaches the footprint's distance
                // stays above it (a 1 nm margin keeps the skip conservative under rounding).
                if d.z < 0.0 && o.z * horizontal + near * d.z < (self.top_z[i as usize] - 1e-9) * horizontal {
                    continue;
                }
                if let Some((t, _)) = world.solids[i as usize].entry(o, d)
                    && t < limit
                {
                    return true;
                }
            }
            false
        } else {
            world
                .solids
                .iter()
                .enumerate()
                .any(|(i, s)| self.near_m[i] > 0.0 && s.entry(o, d).is_some_and(|(t, _)| t < limit))
        }
    }
}

impl AzimuthIndex {
    /// A horizontal distance from the origin that no solid's footprint comes nearer than, in
    /// the directions (north, east) on the shorter arc from `a` to `b`: the first candidate of
    /// each azimuth bin the arc touches (padded by two bins against rounding), 0 when a
    /// direction is zero. A ray toward a point of the arc closer than it horizontally meets no
    /// solid before the point: [`Self::solid_before`] stops at its first candidate.
    #[must_use]
    pub fn clear_radius(&self, a: (f64, f64), b: (f64, f64)) -> f64 {
        self.clear_radius_except(a, b, None)
    }

    /// [`Self::clear_radius`] over the solids other than `except`: per bin, its nearest
    /// candidate that is not `except`.
    #[must_use]
    pub fn clear_radius_except(&self, a: (f64, f64), b: (f64, f64), except: Option<u32>) -> f64 {
        const PAD: usize = 2;
        let nonzero = |(x, y): (f64, f64)| (x * x + y * y).sqrt() > 0.0;
        if !(nonzero(a) && nonzero(b)) {
            return 0.0;
        }
        let (ba, bb) = (
            azimuth_bin(pseudo_angle(a.0, a.1)),
            azimuth_bin(pseudo_angle(b.0, b.1)),
        );
        let (lo, hi) = (ba.min(bb), ba.max(bb));
        // Bins from `start` for `count` bins, modulo the circle.
        let (start, count) = if hi - lo <= AZIMUTH_BINS / 2 {
            (lo + AZIMUTH_BINS - PAD, hi - lo + 2 * PAD + 1)
        } else {
            (hi - PAD, lo + AZIMUTH_BINS - hi + 2 * PAD + 1)
        };
        (0..count.min(AZIMUTH_BINS))
            .map(|k| (start + k) % AZIMUTH_BINS)
            .filter_map(|bin| {
                self.items[self.offsets[bin] as usize..self.offsets[bin + 1] as usize]
                    .iter()
                    .find(|&&i| Some(i) != except)
            })
            .map(|&i| self.near_m[i as usize])
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether every point of cylinder `index`'s side at horizontal position `point`
    /// (north, east; on the circle up to rounding) and within its height is visible from the
    /// origin: [`Self::solid_before`] toward it, with a limit short of it by a relative 1e-6
    /// (the flow truth's occlusion query), is false. Decided only with margins that rounding
    /// cannot cross; `false` means "not shown", not "hidden".
    ///
    /// # Algorithm
    /// The origin is strictly inside the cylinder's height and outside its circle, and the
    /// point faces it (the outward normal and the direction to the origin make an angle with
    /// cosine above 1e-3): the segment to the point stays inside the height slab and, the disc
    /// being convex, meets the side first at the point itself, which the query's limit
    /// excludes. Every other solid's footprint in the point's azimuth bins is farther than the
    /// point by a relative 1e-9 ([`Self::clear_radius_except`]), so the query stops before it.
    #[must_use]
    pub fn side_point_clear(&self, world: &World, index: u32, point: (f64, f64)) -> bool {
        const FACING_COS: f64 = 1e-3;
        let Some(Shape::Cylinder(c)) = world.solids.get(index as usize) else {
            return false;
        };
        let o = &self.origin;
        let margin = 1e-9 * c.height_m.max(1.0);
        if !(o.z > -c.height_m + margin && o.z < -margin) {
            return false;
        }
        let (cn, ce) = (o.x - c.north_m, o.y - c.east_m);
        if !(cn * cn + ce * ce > c.radius_m * c.radius_m * (1.0 + 1e-6)) {
            return false;
        }
        // Outward normal at the point and the direction from the point to the origin.
        let (nx, ny) = (point.0 - c.north_m, point.1 - c.east_m);
        let (vx, vy) = (o.x - point.0, o.y - point.1);
        let (n_len, v_len) = ((nx * nx + ny * ny).sqrt(), (vx * vx + vy * vy).sqrt());
        if !(nx * vx + ny * vy > FACING_COS * n_len * v_len && v_len > 0.0) {
            return false;
        }
        let towards = (-vx, -vy);
        v_len < self.clear_radius_except(towards, towards, Some(index)) * (1.0 - 1e-9)
    }

    /// Slopes that no solid blocks, for the rays `origin + t (dx, dy, s)` (the index's origin)
    /// of one horizontal direction: `(lo, hi)` such that [`Self::solid_before`] with an
    /// infinite limit is false for every s < lo and every s > hi, or `None` when the bound is
    /// not derived (a box among the candidates, or the origin outside a candidate's height).
    ///
    /// # Algorithm
    /// With the origin inside a cylinder's height, a ray of slope s enters it through its side
    /// at the horizontal entry t_in (the same for every s) when it is still within the height
    /// there: a rising ray hits when s > (z_top - o_z) / t_in, a descending one when
    /// s < (0 - o_z) / t_in. Widened by a relative 1e-9 (rounding is about 1e-16), the extreme
    /// thresholds over the candidates bound the blocked slopes; candidates the direction misses
    /// horizontally ([`Cylinder::side_interval`]) block no slope.
    #[must_use]
    pub fn unblocked_slopes(&self, world: &World, dx: f64, dy: f64) -> Option<(f64, f64)> {
        const MARGIN: f64 = 1e-9;
        let o = &self.origin;
        if !((dx * dx + dy * dy).sqrt() > 0.0) {
            return None;
        }
        let b = azimuth_bin(pseudo_angle(dx, dy));
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &i in &self.items[self.offsets[b] as usize..self.offsets[b + 1] as usize] {
            let Shape::Cylinder(c) = &world.solids[i as usize] else {
                return None;
            };
            if !(-c.height_m < o.z && o.z < 0.0) {
                return None;
            }
            let Some((side_in, _)) = c.side_interval(o, dx, dy) else {
                continue;
            };
            if !(side_in > 0.0) {
                return None;
            }
            let rising = (-c.height_m - o.z) / side_in;
            let descending = -o.z / side_in;
            lo = lo.min(rising - rising.abs() * MARGIN);
            hi = hi.max(descending + descending.abs() * MARGIN);
        }
        Some((lo, hi))
    }
}

impl World {
    /// The nearest hit by testing every solid (the slow, obvious reference for the index).
    #[must_use]
    pub fn trace_brute_force(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Hit {
        let mut best: Option<(u32, f64, Entry)> = None;
        for (i, s) in self.solids.iter().enumerate() {
            if s.horizontal_distance(o.x, o.y) <= 0.0 {
                continue;
            }
            if let Some((t, entry)) = s.entry(o, d)
                && best.is_none_or(|(_, b, _)| t < b)
            {
                best = Some((i as u32, t, entry));
            }
        }
        let best_t = best.map_or(f64::INFINITY, |(_, t, _)| t);
        if self.ground && d.z > 0.0 && o.z < 0.0 {
            let t = -o.z / d.z;
            if t < best_t {
                return Hit {
                    t,
                    target: HitTarget::Ground,
                };
            }
        }
        match best {
            Some((index, t, entry)) => Hit {
                t,
                target: HitTarget::Solid { index, entry },
            },
            None => Hit::SKY,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cylinder_entry_is_radius_short_of_the_axis() {
        let c = Shape::Cylinder(Cylinder {
            north_m: 5.0,
            east_m: 0.0,
            radius_m: 0.5,
            height_m: 10.0,
        });
        let h = c
            .intersect(&Vector3::new(0.0, 0.0, -1.0), &Vector3::new(1.0, 0.0, 0.0))
            .unwrap();
        assert!((h.t - 4.5).abs() < 1e-12);
        assert!(matches!(h.surface, Surface::CylinderSide { .. }));
        // Over the top: a ray above the trunk misses; one descending onto it hits the cap.
        assert!(
            c.intersect(&Vector3::new(0.0, 0.0, -11.0), &Vector3::new(1.0, 0.0, 0.0))
                .is_none()
        );
        let cap = c
            .intersect(&Vector3::new(5.0, 0.0, -12.0), &Vector3::new(0.0, 0.0, 1.0))
            .unwrap();
        assert!((cap.t - 2.0).abs() < 1e-12 && matches!(cap.surface, Surface::Face { .. }));
    }

    /// A trunk point is cleared only when the occlusion query toward it, at every height,
    /// finds nothing before it: the side facing the camera is cleared, its back and a point
    /// behind another trunk are not.
    #[test]
    fn side_points_are_cleared_only_when_the_query_passes() {
        let trunk = |north_m: f64, east_m: f64| {
            Shape::Cylinder(Cylinder {
                north_m,
                east_m,
                radius_m: 0.3,
                height_m: 8.0,
            })
        };
        // Trunk 1 stands between the camera and the west half of trunk 0 (seen along +north).
        let world = World {
            solids: vec![trunk(10.0, 0.0), trunk(5.0, -0.2)],
            ground: true,
        };
        let origin = Vector3::new(0.0, 0.0, -1.5);
        let index = AzimuthIndex::new(&world, &origin);
        let on_circle = |i: usize, angle: f64| {
            let [n, e] = world.solids[i].centre();
            (n + 0.3 * angle.cos(), e + 0.3 * angle.sin())
        };
        let query_passes = |point: (f64, f64)| {
            [-0.1, -2.0, -5.0, -7.9].iter().all(|&z| {
                let rel = Vector3::new(point.0 - origin.x, point.1 - origin.y, z - origin.z);
                let towards = rel / rel.x;
                !index.solid_before(&world, &towards, rel.x * (1.0 - 1e-6))
            })
        };
        let (mut cleared, mut kept) = (0, 0);
        for k in 0..72 {
            let angle = f64::from(k) * std::f64::consts::PI / 36.0;
            for i in 0..2 {
                let point = on_circle(i, angle);
                if index.side_point_clear(&world, i as u32, point) {
                    assert!(query_passes(point), "trunk {i} at {k} x 5 degrees");
                    cleared += 1;
                } else {
                    kept += 1;
                }
            }
        }
        // The front of trunk 0 straight ahead is behind trunk 1; its east front is clear.
        let pi = std::f64::consts::PI;
        assert!(!index.side_point_clear(&world, 0, on_circle(0, pi)));
        assert!(!query_passes(on_circle(0, pi)));
        assert!(index.side_point_clear(&world, 0, on_circle(0, 0.6 * pi)));
        // Backs are never cleared.
        assert!(!index.side_point_clear(&world, 1, on_circle(1, 0.0)));
        assert!(cleared > 10 && kept > 36, "{cleared} cleared, {kept} kept");
    }

    /// 40 trunks and two boxes scattered ahead, for comparing fast tracing paths with brute force.
    fn scattered_world() -> World {
        let mut world = World {
            solids: Vec::new(),
            ground: true,
        };
        for i in 0..40 {
            let f = f64::from(i);
            world.solids.push(Shape::Cylinder(Cylinder {
                north_m: 3.0 + (f * 7.3) % 20.0,
                east_m: ((f * 3.7) % 16.0) - 8.0,
                radius_m: 0.1 + (f * 0.37) % 0.3,
                height_m: 3.0 + f % 5.0,
            }));
        }
        world
            .solids
            .push(Shape::Box(AaBox::standing(6.0, 1.0, 0.4, 0.6, 1.5)));
        world
            .solids
            .push(Shape::Box(AaBox::standing(-6.0, 1.0, 0.4, 0.6, 1.5)));
        world
    }

    #[test]
    fn index_agrees_with_brute_force() {
        let world = scattered_world();
        let o = Vector3::new(0.0, 0.3, -1.0);
        let index = AzimuthIndex::new(&world, &o);
        for k in 0..20_000 {
            let a = f64::from(k) * 0.000_314_159 * 2.0;
            let d = Vector3::new(a.cos(), a.sin(), ((f64::from(k) * 0.618).fract() - 0.5) * 0.6);
            let fast = index.trace(&world, &d);
            let slow = world.trace_brute_force(&o, &d);
            assert_eq!(fast, slow, "ray {k}");
        }
    }

    /// 2000 horizontal column directions over a full turn.
    fn column_fan() -> Vec<(f64, f64)> {
        (0..2000)
            .map(|k| {
                let a = f64::from(k) * 0.003_141_59;
                (a.cos(), a.sin())
            })
            .collect()
    }

    #[test]
    fn columns_agree_with_the_index() {
        let world = scattered_world();
        let o = Vector3::new(0.0, 0.3, -1.0);
        let index = AzimuthIndex::new(&world, &o);
        let directions = column_fan();
        let columns = index.columns(&world, &directions).unwrap();
        for (c, &(dx, dy)) in directions.iter().enumerate() {
            for j in 0..20 {
                // Rays up to the sky, level (d.z = 0) and down to the ground.
                let d = Vector3::new(dx, dy, (f64::from(j) - 8.0) * 0.05);
                assert_eq!(
                    columns.trace(&world, &o, c, &d),
                    index.trace(&world, &d),
                    "column {c} ray {j}"
                );
            }
        }
        assert!(index.columns(&world, &[(0.0, 0.0)]).is_none());
    }

    #[test]
    fn spans_agree_with_the_columns() {
        let world = scattered_world();
        let o = Vector3::new(0.0, 0.3, -1.0);
        let index = AzimuthIndex::new(&world, &o);
        let directions = column_fan();
        let columns = index.columns(&world, &directions).unwrap();
        let spans = columns.spans(&world, &o, &directions);
        let (mut solid, mut boundary) = (0, 0);
        for (c, &(dx, dy)) in directions.iter().enumerate() {
            for j in 0..200 {
                let d = Vector3::new(dx, dy, (f64::from(j) - 80.0) * 0.005);
                let fast = spans.trace(&world, &o, c, &d);
                let exact = columns.trace(&world, &o, c, &d);
                if fast != exact {
                    assert!(
                        spans.near_an_end(c, d.z, 1e-12),
                        "column {c} ray {j}: {fast:?} vs {exact:?}"
                    );
                    boundary += 1;
                }
                solid += usize::from(matches!(exact.target, HitTarget::Solid { .. }));
            }
        }
        assert!(
            solid > 20_000 && boundary < 10,
            "{solid} solid hits, {boundary} at interval ends"
        );
        // Above a box top the exact trace is kept (tops are visible).
        let high = Vector3::new(0.0, 0.3, -2.0);
        let index = AzimuthIndex::new(&world, &high);
        let columns = index.columns(&world, &directions).unwrap();
        let spans = columns.spans(&world, &high, &directions);
        for (c, &(dx, dy)) in directions.iter().enumerate().step_by(7) {
            for j in 0..40 {
                let d = Vector3::new(dx, dy, (f64::from(j) - 10.0) * 0.05);
                assert_eq!(
                    spans.trace(&world, &high, c, &d),
                    columns.trace(&world, &high, c, &d)
                );
            }
        }
    }

    /// Outside a column's slope hull the trace is the ground or the sky, as the hull promises.
    #[test]
    fn slope_hulls_bound_the_spans() {
        let world = scattered_world();
        for o in [Vector3::new(0.0, 0.3, -1.0), Vector3::new(0.0, 0.3, -2.0)] {
            let index = AzimuthIndex::new(&world, &o);
            let directions = column_fan();
            let spans = index
                .columns(&world, &directions)
                .unwrap()
                .spans(&world, &o, &directions);
            let (mut outside, mut exact) = (0, 0);
            for (c, &(dx, dy)) in directions.iter().enumerate() {
                let (lo, hi) = spans.slope_hull(c);
                exact += usize::from(lo == f64::NEG_INFINITY);
                for j in 0..200 {
                    let s = (f64::from(j) - 80.0) * 0.005;
                    if s > lo && s < hi {
                        continue;
                    }
                    outside += 1;
                    let hit = spans.trace(&world, &o, c, &Vector3::new(dx, dy, s));
                    let promised = if s > 0.0 {
                        HitTarget::Ground
                    } else {
                        HitTarget::Sky
                    };
                    assert_eq!(hit.target, promised, "column {c} slope {s}");
                }
            }
            assert!(outside > 100_000, "{outside} rays outside the hulls");
            // Above the box tops some columns keep the exact trace (no hull).
            assert_eq!(exact > 0, o.z < -1.5, "{exact} exact columns");
        }
    }

    /// Outside the unblocked-slope bounds no solid blocks a ray, and the bounds are tight: a
    /// little inside them most directions that meet a solid are blocked.
    #[test]
    fn unblocked_slopes_bound_the_occlusion_query() {
        let world = World {
            solids: scattered_world()
                .solids
                .into_iter()
                .filter(|s| matches!(s, Shape::Cylinder(_)))
                .collect(),
            ground: true,
        };
        let o = Vector3::new(0.0, 0.3, -1.0);
        let index = AzimuthIndex::new(&world, &o);
        let (mut bounded, mut tight, mut finite) = (0, 0, 0);
        for (dx, dy) in column_fan() {
            let (lo, hi) = index.unblocked_slopes(&world, dx, dy).unwrap();
            for j in 0..400 {
                let s = (f64::from(j) - 200.0) * 0.004;
                let blocked = index.solid_before(&world, &Vector3::new(dx, dy, s), f64::INFINITY);
                if s < lo || s > hi {
                    assert!(!blocked, "({dx}, {dy}, {s}) outside ({lo}, {hi}) is blocked");
                    bounded += 1;
                }
            }
            if lo.is_finite() {
                let inside = lo + lo.abs() * 1e-6;
                finite += 1;
                tight +=
                    usize::from(index.solid_before(&world, &Vector3::new(dx, dy, inside), f64::INFINITY));
            }
        }
        assert!(
            bounded > 100_000 && tight > 300 && tight * 10 > finite * 9,
            "{bounded} bounded, {tight} of {finite} tight"
        );
        // Boxes are not bounded.
        let world = scattered_world();
        let index = AzimuthIndex::new(&world, &o);
        assert!(
            column_fan()
                .iter()
                .any(|&(dx, dy)| index.unblocked_slopes(&world, dx, dy).is_none())
        );
    }

    /// Toward points of the arc nearer than the clear radius no solid blocks (many arcs of the
    /// fan meet solids, so the radius is finite there).
    #[test]
    fn clear_radius_bounds_the_occlusion_query() {
        let world = scattered_world();
        let o = Vector3::new(0.0, 0.3, -1.0);
        let index = AzimuthIndex::new(&world, &o);
        let (mut tested, mut finite) = (0, 0);
        for k in 0..400 {
            let a0 = f64::from(k) * 0.0157;
            let a1 = a0 + ((f64::from(k) * 0.37).fract() - 0.5) * 0.2;
            let r = index.clear_radius((a0.cos(), a0.sin()), (a1.cos(), a1.sin()));
            assert!(r > 0.0);
            if r.is_finite() {
                finite += 1;
            }
            for j in 0..=20 {
                // Points on the arc, descending to the ground, inside the radius.
                let a = a0 + (a1 - a0) * f64::from(j) / 20.0;
                let dist = r.min(30.0) * (1.0 - 1e-6) * (0.5 + 0.5 * (f64::from(j) * 0.61).fract());
                let d = Vector3::new(a.cos() * dist, a.sin() * dist, -o.z);
                assert!(!index.solid_before(&world, &d, 1.0), "arc {k} point {j}");
                tested += 1;
            }
        }
        assert!(tested > 8000 && finite > 100, "{tested} tested, {finite} finite");
        assert_eq!(index.clear_radius((0.0, 0.0), (1.0, 0.0)), 0.0);
    }

    #[test]
    fn occlusion_query_agrees_with_the_nearest_hit() {
        let world = scattered_world();
        let o = Vector3::new(0.0, 0.3, -1.0);
        let index = AzimuthIndex::new(&world, &o);
        let mut occluded = 0;
        for k in 0..20_000 {
            let a = f64::from(k) * 0.000_314_159 * 2.0;
            let d = Vector3::new(a.cos(), a.sin(), ((f64::from(k) * 0.618).fract() - 0.7) * 0.6);
            let limit = 2.0 + (f64::from(k) * 0.377).fract() * 20.0;
            let nearest = world.trace_brute_force(&o, &d);
            let solid_nearer = matches!(nearest.target, HitTarget::Solid { .. }) && nearest.t < limit;
            assert_eq!(index.solid_before(&world, &d, limit), solid_nearer, "ray {k}");
            occluded += usize::from(solid_nearer);
        }
        assert!(occluded > 1000 && occluded < 19_000, "{occluded}");
    }
}
