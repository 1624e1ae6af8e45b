//! Seeded layouts of the frontal scenes.
//!
//! The camera starts at north 0 looking north (see `motion`); `distance_m` is the distance from
//! the start to the surface of the wall or of the first obstacle.
//! - `wall` / `wall-painted`: one box 100 m wide, 20 m tall and 0.3 m deep whose south face
//!   is the plane north = `distance_m`.
//! - `pole` / `pole-painted`: one trunk of radius 0.15 m, 8 m tall, its surface `distance_m`
//!   ahead on the start's east; 24 background trunks 20-45 m ahead, more than 3 m to the side
//!   of the path (id 0: background, not obstacles).
//! - `trees`: a Poisson-disc forest (dart throwing, Cook 1986, with the minimum spacing
//!   `0.6 / sqrt(density)` that lets the requested density fit) over north `distance_m` ..
//!   `distance_m + 40` m and east +-20 m about the start, trunk radii uniform in
//!   [`radius_min_m`, `radius_max_m`], heights 6-12 m, nothing within `corridor_m` of the path.
//! - `course`: the frontal-obstacle paper's straight course (Mori and Scherer, sec. IV-B,
//!   Fig. 11): 8 obstacles 0.4 m wide (the size of its Fig. 2) along the path, the first at
//!   `distance_m`, then spaced 3-4 m apart, each 0-0.4 m to either side of the path, poles or
//!   crates (seeded), 1.6-2.6 m tall; trunks 4-10 m to the sides and behind the course as
//!   clutter. Each seed gives a different course, as the paper's 23 runs saw different passes.
//!
//! User obstacles (`obstacles` in the scenario file) are added to any layout, after the
//! layout's own, and must lie ahead of the start.

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use datasets::scenario::ObstacleSpec;
use datasets::{Scenario, SceneKind};

use super::geometry::{AaBox, Cylinder, Shape, World};
use super::texture::Material;
use crate::error::GenError;
use crate::noise::sub_seed;

/// Half-width of the trees region across the path, metres.
const FOREST_HALF_WIDTH_M: f64 = 20.0;
/// Depth of the trees region along the path, metres.
const FOREST_DEPTH_M: f64 = 40.0;
/// Radius of the `pole` trunk, metres.
pub const POLE_RADIUS_M: f64 = 0.15;
/// Width of the course obstacles, metres (Mori and Scherer, Fig. 2: 0.4 m).
pub const COURSE_OBSTACLE_WIDTH_M: f64 = 0.4;
/// Number of obstacles on the course (Mori and Scherer, sec. V).
pub const COURSE_OBSTACLES: usize = 8;

/// One solid with its appearance and its id in the obstacle mask (0 = background).
#[derive(Clone, Debug, Default)]
pub struct Layout {
    pub world: World,
    pub materials: Vec<Material>,
    pub ids: Vec<u16>,
    next_id: u16,
}

impl Layout {
    fn push(&mut self, shape: Shape, material: Material, obstacle: bool) {
        let id = if obstacle {
            self.next_id = self.next_id.saturating_add(1);
            self.next_id
        } else {
            0
        };
        self.world.solids.push(shape);
        self.materials.push(material);
        self.ids.push(id);
    }
}

fn rng_for(scenario: &Scenario, salt: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(sub_seed(scenario.seed, salt))
}

/// Builds the layout of a frontal scenario (checking the user obstacles).
pub fn build_layout(s: &Scenario) -> Result<Layout, GenError> {
    let mut layout = Layout {
        world: World {
            solids: Vec::new(),
            ground: true,
        },
        ..Layout::default()
    };
    let start_east = s.lateral_offset_m;
    match s.scene {
        SceneKind::Wall | SceneKind::WallPainted => {
            let material = if s.scene == SceneKind::Wall {
                Material::Wall
            } else {
                Material::PaintedWall
            };
            let wall = AaBox {
                min: Vector3::new(s.distance_m, start_east - 50.0, -20.0),
                max: Vector3::new(s.distance_m + 0.3, start_east + 50.0, 0.0),
            };
            layout.push(Shape::Box(wall), material, true);
        }
        SceneKind::Pole | SceneKind::PolePainted => {
            let material = if s.scene == SceneKind::Pole {
                Material::Bark
            } else {
                Material::PaintedBark
            };
            // The pole stands on the path's centre line (east 0): `lateral_offset_m` moves the
            // camera off it, so the pole appears to one side.
            layout.push(
                Shape::Cylinder(Cylinder {
                    north_m: s.distance_m + POLE_RADIUS_M,
                    east_m: 0.0,
                    radius_m: POLE_RADIUS_M,
                    height_m: 8.0,
                }),
                material,
                true,
            );
            let mut rng = rng_for(s, 2);
            for _ in 0..24 {
                let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
                layout.push(
                    Shape::Cylinder(Cylinder {
                        north_m: s.distance_m + rng.random_range(20.0..45.0),
                        east_m: side * rng.random_range(3.0..25.0),
                        radius_m: rng.random_range(0.15..0.4),
                        height_m: rng.random_range(8.0..14.0),
                    }),
                    Material::Bark,
                    false,
                );
            }
        }
        SceneKind::Trees => forest(s, &mut layout),
        SceneKind::Course => course(s, &mut layout),
        SceneKind::Forest | SceneKind::City | SceneKind::Water => {
            return Err(GenError::invalid(
                "scene",
                format!("{}: not a frontal scene", s.scene),
            ));
        }
    }
    add_user_obstacles(s, &mut layout)?;
    Ok(layout)
}

/// Poisson-disc trunks by dart throwing.
fn forest(s: &Scenario, layout: &mut Layout) {
    let t = &s.trees;
    let area_m2 = 2.0 * FOREST_HALF_WIDTH_M * FOREST_DEPTH_M;
    let wanted = (t.density_per_100m2 * area_m2 / 100.0).round() as usize;
    if wanted == 0 {
        return;
    }
    // Random close packing of discs reaches about 0.55 coverage; spacing 0.6/sqrt(density)
    // (density per m^2) keeps the coverage near 0.28, which dart throwing fills easily.
    let min_spacing = 0.6 / (t.density_per_100m2 / 100.0).sqrt();
    let mut rng = rng_for(s, 3);
    let mut placed: Vec<(f64, f64, f64)> = Vec::with_capacity(wanted);
    let mut attempts = 0usize;
    while placed.len() < wanted && attempts < 60 * wanted {
        attempts += 1;
        let north = s.distance_m + rng.random_range(0.0..FOREST_DEPTH_M);
        let east = s.lateral_offset_m + rng.random_range(-FOREST_HALF_WIDTH_M..FOREST_HALF_WIDTH_M);
        let radius = if t.radius_max_m > t.radius_min_m {
            rng.random_range(t.radius_min_m..t.radius_max_m)
        } else {
            t.radius_min_m
        };
        if (east - s.lateral_offset_m).abs() < t.corridor_m + radius {
            continue;
        }
        let spacing = min_spacing.max(2.0 * t.radius_max_m + 0.2);
        if placed
            .iter()
            .any(|&(n, e, _)| (n - north).hypot(e - east) < spacing)
        {
            continue;
        }
        placed.push((north, east, radius));
    }
    // The first trunk surface lies at distance_m at the earliest: trunks whose surface would be
    // nearer are pushed back by their radius.
    for (north, east, radius) in placed {
        let height = rng.random_range(6.0..12.0);
        layout.push(
            Shape::Cylinder(Cylinder {
                north_m: north + radius,
                east_m: east,
                radius_m: radius,
                height_m: height,
            }),
            Material::Bark,
            true,
        );
    }
}

/// The frontal-obstacle course.
fn course(s: &Scenario, layout: &mut Layout) {
    let mut rng = rng_for(s, 4);
    let half = COURSE_OBSTACLE_WIDTH_M / 2.0;
    let mut along = s.distance_m;
    let mut last = along;
    for i in 0..COURSE_OBSTACLES {
        if i > 0 {
            along += rng.random_range(3.0..4.0);
        }
        last = along;
        let east = s.lateral_offset_m + rng.random_range(-0.4..0.4);
        let height = rng.random_range(1.6..2.6);
        if rng.random::<bool>() {
            layout.push(
                Shape::Cylinder(Cylinder {
                    north_m: along + half,
                    east_m: east,
                    radius_m: half,
                    height_m: height,
                }),
                Material::Bark,
                true,
            );
        } else {
            layout.push(
                Shape::Box(AaBox::standing(
                    along + half,
                    east,
                    COURSE_OBSTACLE_WIDTH_M,
                    COURSE_OBSTACLE_WIDTH_M,
                    height,
                )),
                Material::Crate,
                true,
            );
        }
    }
    // Clutter: trunks beside and behind the course.
    for _ in 0..30 {
        let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let behind = rng.random_range(0.0..1.0) < 0.3;
        let (north, east) = if behind {
            (
                last + rng.random_range(6.0..20.0),
                s.lateral_offset_m + rng.random_range(-10.0..10.0),
            )
        } else {
            (
                rng.random_range(0.0..last + 6.0),
                s.lateral_offset_m + side * rng.random_range(4.0..10.0),
            )
        };
        layout.push(
            Shape::Cylinder(Cylinder {
                north_m: north,
                east_m: east,
                radius_m: rng.random_range(0.12..0.35),
                height_m: rng.random_range(6.0..12.0),
            }),
            Material::Bark,
            false,
        );
    }
}

fn add_user_obstacles(s: &Scenario, layout: &mut Layout) -> Result<(), GenError> {
    let start = [0.0, s.lateral_offset_m];
    for (i, spec) in s.obstacles.iter().enumerate() {
        let field = |name: &str| format!("obstacles[{i}].{name}");
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(GenError::invalid(field(name), format!("{v}: must be > 0")))
            }
        };
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(GenError::invalid(field(name), format!("{v}: must be finite")))
            }
        };
        let (shape, material, front_m) = match *spec {
            ObstacleSpec::Cylinder {
                north_m,
                east_m,
                radius_m,
                height_m,
            } => {
                finite("north_m", north_m)?;
                finite("east_m", east_m)?;
                positive("radius_m", radius_m)?;
                positive("height_m", height_m)?;
                (
                    Shape::Cylinder(Cylinder {
                        north_m,
                        east_m,
                        radius_m,
                        height_m,
                    }),
                    Material::Bark,
                    north_m - radius_m,
                )
            }
            ObstacleSpec::Box {
                north_m,
                east_m,
                size_north_m,
                size_east_m,
                height_m,
            } => {
                finite("north_m", north_m)?;
                finite("east_m", east_m)?;
                positive("size_north_m", size_north_m)?;
                positive("size_east_m", size_east_m)?;
                positive("height_m", height_m)?;
                (
                    Shape::Box(AaBox::standing(
                        north_m,
                        east_m,
                        size_north_m,
                        size_east_m,
                        height_m,
                    )),
                    Material::Crate,
                    north_m - size_north_m / 2.0,
                )
            }
        };
        if front_m <= start[0] {
            return Err(GenError::invalid(
                field("north_m"),
                format!(
                    "the obstacle's near side is at north {front_m} m, behind (or level with) the \
                     camera at north {} m: obstacles must lie ahead",
                    start[0]
                ),
            ));
        }
        if shape.horizontal_distance(start[0], start[1]) <= 0.0 {
            return Err(GenError::invalid(
                field("north_m"),
                "the obstacle contains the camera",
            ));
        }
        layout.push(shape, material, true);
    }
    Ok(())
}
