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

impl Cylinder {
    /// The ray's entry, `None` for a miss or a ray starting inside.
    #[must_use]
    #[inline]
    pub fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<SolidHit> {
        let (px, py) = (o.x - self.north_m, o.y - self.east_m);
        let a = d.x * d.x + d.y * d.y;
        let c0 = px * px + py * py - self.radius_m * self.radius_m;
        let (side_in, side_out) = if a == 0.0 {
            if c0 > 0.0 {
                return None;
            }
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            let b = px * d.x + py * d.y;
            let disc = b * b - a * c0;
            if disc < 0.0 {
                return None;
            }
            let s = disc.sqrt();
            ((-b - s) / a, (-b + s) / a)
        };
        let (z_in, z_out) = slab(o.z, d.z, -self.height_m, 0.0)?;
        let enter = side_in.max(z_in);
        let exit = side_out.min(z_out);
        if !(enter > MIN_HIT_T && enter < exit) {
            return None;
        }
        let p = o + d * enter;
        let dn = d.norm();
        if side_in >= z_in {
            let (nx, ny) = (
                (p.x - self.north_m) / self.radius_m,
                (p.y - self.east_m) / self.radius_m,
            );
            let cos = ((nx * d.x + ny * d.y) / dn).abs();
            Some(SolidHit {
                t: enter,
                surface: Surface::CylinderSide {
                    arc_m: ny.atan2(nx) * self.radius_m,
                    up_m: -p.z,
                },
                cos_incidence: cos,
            })
        } else {
            Some(SolidHit {
                t: enter,
                surface: Surface::Face { a_m: p.x, b_m: p.y },
                cos_incidence: (d.z / dn).abs(),
            })
        }
    }
}

impl AaBox {
    /// The ray's entry, `None` for a miss or a ray starting inside.
    #[must_use]
    #[inline]
    pub fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<SolidHit> {
        let (n0, n1) = slab(o.x, d.x, self.min.x, self.max.x)?;
        let (e0, e1) = slab(o.y, d.y, self.min.y, self.max.y)?;
        let (z0, z1) = slab(o.z, d.z, self.min.z, self.max.z)?;
        let enter = n0.max(e0).max(z0);
        let exit = n1.min(e1).min(z1);
        if !(enter > MIN_HIT_T && enter < exit) {
            return None;
        }
        let p = o + d * enter;
        let dn = d.norm();
        let (surface, cos) = if enter == n0 {
            (Surface::Face { a_m: p.y, b_m: -p.z }, d.x / dn)
        } else if enter == e0 {
            (Surface::Face { a_m: p.x, b_m: -p.z }, d.y / dn)
        } else {
            (Surface::Face { a_m: p.x, b_m: p.y }, d.z / dn)
        };
        Some(SolidHit {
            t: enter,
            surface,
            cos_incidence: cos.abs(),
        })
    }
}

impl Shape {
    /// The ray's entry into the solid.
    #[must_use]
    #[inline]
    pub fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<SolidHit> {
        match self {
            Self::Cylinder(c) => c.intersect(o, d),
            Self::Box(b) => b.intersect(o, d),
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
    /// Solid number `index` of the world.
    Solid { index: u32, surface: Surface },
}

/// The nearest hit of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter (infinite for the sky).
    pub t: f64,
    pub target: HitTarget,
    /// |cos| between the ray and the surface normal (1 for the sky).
    pub cos_incidence: f64,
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
        let mut best: Option<(u32, SolidHit)> = None;
        let horizontal = (d.x * d.x + d.y * d.y).sqrt();
        if horizontal > 0.0 {
            let b = azimuth_bin(pseudo_angle(d.x, d.y));
            for &i in &self.items[self.offsets[b] as usize..self.offsets[b + 1] as usize] {
                // Candidates are sorted by horizontal distance: none further can be nearer.
                if self.near_m[i as usize] > best_t * horizontal {
                    break;
                }
                if let Some(h) = world.solids[i as usize].intersect(o, d)
                    && h.t < best_t
                {
                    best_t = h.t;
                    best = Some((i, h));
                }
            }
        } else {
            for (i, s) in world.solids.iter().enumerate() {
                if self.near_m[i] > 0.0
                    && let Some(h) = s.intersect(o, d)
                    && h.t < best_t
                {
                    best_t = h.t;
                    best = Some((i as u32, h));
                }
            }
        }
        match best {
            Some((index, h)) => Hit {
                t: h.t,
                target: HitTarget::Solid {
                    index,
                    surface: h.surface,
                },
                cos_incidence: h.cos_incidence,
            },
            None if ground_t.is_finite() => Hit {
                t: ground_t,
                target: HitTarget::Ground,
                cos_incidence: d.z / d.norm(),
            },
            None => Hit {
                t: f64::INFINITY,
                target: HitTarget::Sky,
                cos_incidence: 1.0,
            },
        }
    }
}

impl World {
    /// The nearest hit by testing every solid (the slow, obvious reference for the index).
    #[must_use]
    pub fn trace_brute_force(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Hit {
        let mut best: Option<(u32, SolidHit)> = None;
        for (i, s) in self.solids.iter().enumerate() {
            if s.horizontal_distance(o.x, o.y) <= 0.0 {
                continue;
            }
            if let Some(h) = s.intersect(o, d)
                && best.is_none_or(|(_, b)| h.t < b.t)
            {
                best = Some((i as u32, h));
            }
        }
        let best_t = best.map_or(f64::INFINITY, |(_, h)| h.t);
        if self.ground && d.z > 0.0 && o.z < 0.0 {
            let t = -o.z / d.z;
            if t < best_t {
                return Hit {
                    t,
                    target: HitTarget::Ground,
                    cos_incidence: d.z / d.norm(),
                };
            }
        }
        match best {
            Some((index, h)) => Hit {
                t: h.t,
                target: HitTarget::Solid {
                    index,
                    surface: h.surface,
                },
                cos_incidence: h.cos_incidence,
            },
            None => Hit {
                t: f64::INFINITY,
                target: HitTarget::Sky,
                cos_incidence: 1.0,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cylinder_entry_is_radius_short_of_the_axis() {
        let c = Cylinder {
            north_m: 5.0,
            east_m: 0.0,
            radius_m: 0.5,
            height_m: 10.0,
        };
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

    #[test]
    fn index_agrees_with_brute_force() {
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
}
