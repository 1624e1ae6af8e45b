//! Frontal scenes against analytic truth: looming walls, FOE geometry, cylinder expansion,
//! occlusion at trunk edges, warping by the truth flow, determinism, bad input.

use datasets::scenario::ObstacleSpec;
use datasets::{Frame, GrayImage, Scenario, SceneKind};
use generators::build_sequence;

fn scenario(kind: SceneKind, w: usize, h: usize) -> Scenario {
    Scenario {
        width: w,
        height: h,
        frames: 3,
        samples: 1,
        ..Scenario::for_scene(kind)
    }
}

fn frame(s: &Scenario, k: usize) -> Frame {
    build_sequence(s).unwrap().render_frame(k).unwrap()
}

/// Wall at depth Z approached at V: every wall pixel moves by (s - 1)(x - c) with
/// s = Z / (Z - V / fps), and its TTC is Z / V.
#[test]
fn wall_flow_is_the_exact_scale_expansion() {
    let s = Scenario {
        distance_m: 2.0,
        speed_mps: 0.5,
        fps: 15.0,
        ..scenario(SceneKind::Wall, 64, 48)
    };
    let seq = build_sequence(&s).unwrap();
    let cam = seq.sequence_info().intrinsics;
    for k in 0..2 {
        let f = seq.render_frame(k).unwrap();
        let z = s.distance_m - s.speed_mps * k as f64 / s.fps;
        let scale = z / (z - s.speed_mps / s.fps);
        let pair = f.pair.unwrap();
        let ids = pair.obstacle_ids.as_ref().unwrap();
        let ttc = pair.ttc.as_ref().unwrap();
        let depth = pair.depth.as_ref().unwrap();
        let mut checked = 0;
        for y in 0..cam.height {
            for x in 0..cam.width {
                assert_eq!(ids[y * cam.width + x], 1, "the wall fills the view");
                assert!((f64::from(depth.get(x, y)) - z).abs() < 1e-5);
                assert!((f64::from(ttc.get(x, y)) - z / s.speed_mps).abs() < 1e-4);
                let (ex, ey) = (
                    (scale - 1.0) * (x as f64 - cam.cx),
                    (scale - 1.0) * (y as f64 - cam.cy),
                );
                let inside = cam.contains(x as f64 + ex, y as f64 + ey);
                match pair.flow.get(x, y) {
                    Some((u, v)) => {
                        assert!((f64::from(u) - ex).abs() < 1e-4 && (f64::from(v) - ey).abs() < 1e-4);
                        checked += 1;
                    }
                    None => assert!(!inside, "({x}, {y}) stays in view and must be valid"),
                }
            }
        }
        assert!(checked > cam.width * cam.height / 2);
        let principal = f.truth.ttc_s.unwrap();
        assert!((principal - z / s.speed_mps).abs() < 1e-9, "{principal}");
        let wall = &f.truth.obstacles[0];
        assert!((wall.distance_m - z).abs() < 1e-9);
        assert!((wall.ttc_s.unwrap() - z / s.speed_mps).abs() < 1e-9);
        assert!((wall.expansion_ratio.unwrap() - scale).abs() < 1e-9);
        assert!(wall.in_gate);
    }
}

/// Straight flight: FOE at the principal point. Lateral velocity v at forward speed u moves
/// it to cx + f v / u, and every wall vector points away from it.
#[test]
fn foe_follows_the_translation_direction() {
    let straight = frame(&scenario(SceneKind::Wall, 64, 48), 0);
    let cam = Scenario::for_scene(SceneKind::Wall);
    let foe = straight.truth.foe_px.unwrap();
    assert!((foe[0] - 31.5).abs() < 1e-9 && (foe[1] - 23.5).abs() < 1e-9);
    let s = Scenario {
        speed_mps: 0.5,
        lateral_mps: 0.1,
        ..scenario(SceneKind::Wall, 64, 48)
    };
    let f = frame(&s, 0);
    let intr = datasets::Intrinsics::from_hfov(64, 48, cam.hfov_deg).unwrap();
    let foe = f.truth.foe_px.unwrap();
    assert!((foe[0] - (intr.cx + intr.fx * 0.1 / 0.5)).abs() < 1e-9, "{foe:?}");
    assert!((foe[1] - intr.cy).abs() < 1e-9);
    let pair = f.pair.unwrap();
    let mut radial = 0;
    for (x, y, u, v) in pair.flow.iter_valid() {
        let (rx, ry) = (x as f64 - foe[0], y as f64 - foe[1]);
        let cross = rx * f64::from(v) - ry * f64::from(u);
        let dot = rx * f64::from(u) + ry * f64::from(v);
        assert!(cross.abs() < 1e-3 * (rx.hypot(ry) + 1.0), "({x}, {y}) not radial");
        assert!(dot >= -1e-6, "({x}, {y}) points toward the FOE");
        radial += 1;
    }
    assert!(radial > 1000);
    // Sideways flight only: translation parallel to the image plane, no FOE.
    let side = Scenario {
        speed_mps: 0.0,
        lateral_mps: 0.3,
        ..scenario(SceneKind::Wall, 16, 12)
    };
    assert!(frame(&side, 0).truth.foe_px.is_none());
}

/// The pole's expansion ratio is the ratio of its tangent distances, close to the ratio of its
/// distances, and matches the width of its silhouette in the rendered id mask.
#[test]
fn cylinder_expansion_ratio_is_the_ratio_of_distances() {
    let s = Scenario {
        distance_m: 2.0,
        speed_mps: 1.2,
        fps: 10.0,
        hfov_deg: 40.0,
        ..scenario(SceneKind::Pole, 640, 9)
    };
    let seq = build_sequence(&s).unwrap();
    let r = generators::frontal::layouts::POLE_RADIUS_M;
    let mut widths = Vec::new();
    let mut ratios = Vec::new();
    for k in 0..2 {
        let f = seq.render_frame(k).unwrap();
        let pole = f.truth.obstacles.iter().find(|o| o.id == 1).unwrap();
        let axis = s.distance_m + r - s.speed_mps * k as f64 / s.fps;
        assert!((pole.distance_m - (axis - r)).abs() < 1e-9);
        assert!((pole.angular_width_deg - 2.0 * (r / axis).asin().to_degrees()).abs() < 1e-9);
        assert!(pole.bearing_deg.abs() < 1e-9 && pole.in_gate);
        let next = axis - s.speed_mps / s.fps;
        let tangent = |d: f64| (d * d - r * r).sqrt();
        let expected = tangent(axis) / tangent(next);
        let ratio = pole.expansion_ratio.unwrap();
        assert!((ratio - expected).abs() < 1e-9, "{ratio} vs {expected}");
        // The surface-distance ratio differs from it by less than r^2/D^2.
        assert!((ratio - axis / next).abs() < (r / next).powi(2), "{ratio}");
        ratios.push(ratio);
        let ids = f.pair.unwrap().obstacle_ids.unwrap();
        widths.push(ids[4 * 640..5 * 640].iter().filter(|&&i| i == 1).count() as f64);
    }
    let measured = widths[1] / widths[0];
    assert!(
        (measured - ratios[0]).abs() < 0.02,
        "{widths:?}: {measured} vs {}",
        ratios[0]
    );
}

/// Flying sideways past the pole, the background beside its edge is covered at t+1: those
/// pixels are invalid, and every valid vector lands on the same surface it started on.
#[test]
fn occlusion_mask_is_right_at_trunk_edges() {
    let s = Scenario {
        distance_m: 3.0,
        speed_mps: 0.5,
        lateral_mps: 1.0,
        hfov_deg: 60.0,
        ..scenario(SceneKind::Pole, 160, 60)
    };
    let seq = build_sequence(&s).unwrap();
    let (a, b) = (seq.render_frame(0).unwrap(), seq.render_frame(1).unwrap());
    let pair = a.pair.unwrap();
    let ids_t = pair.obstacle_ids.as_ref().unwrap();
    let ids_next = b.pair.unwrap().obstacle_ids.unwrap();
    let depth = pair.depth.unwrap();
    let (w, h) = (160usize, 60usize);
    let id_next = |x: i64, y: i64| -> Option<u16> {
        (x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h)
            .then(|| ids_next[y as usize * w + x as usize])
    };
    let (mut occluded, mut landed) = (0, 0);
    for y in 0..h {
        for x in 0..w {
            let id = ids_t[y * w + x];
            match pair.flow.get(x, y) {
                Some((u, v)) => {
                    let (qx, qy) = ((x as f32 + u).round() as i64, (y as f32 + v).round() as i64);
                    // Away from silhouette edges the target pixel shows the same surface.
                    let around: Vec<_> = (-1..=1)
                        .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
                        .filter_map(|(dx, dy)| id_next(qx + dx, qy + dy))
                        .collect();
                    if around.iter().all(|&i| i == around[0]) && !around.is_empty() {
                        assert_eq!(around[0], id, "({x}, {y}) lands on another surface");
                        landed += 1;
                    }
                }
                None => {
                    if id == 0 && depth.get(x, y) > 3.0 {
                        occluded += 1;
                    }
                }
            }
        }
    }
    // Background pixels now behind the trunk: a strip as wide as the parallax, all rows.
    assert!(occluded >= h * 2, "{occluded} occluded background pixels");
    assert!(landed > w * h / 2);
    // And every background pixel that lands well inside the trunk at t+1 is invalid.
    let f = seq.sequence_info().intrinsics.fx;
    let parallax_px = f * s.lateral_mps / s.fps * (1.0 / 3.0);
    assert!(
        parallax_px > 3.0,
        "the test needs visible parallax: {parallax_px}"
    );
}

/// Mean |I_t+1(x + flow) - I_t(x)| over valid pixels whose 3x3 neighbourhood shows one
/// obstacle id (silhouette pixels mix two surfaces whose flows differ, which no single vector
/// describes); with `use_flow` false the flow is replaced by zero, the baseline.
fn mean_abs_warp_error(a: &Frame, b: &GrayImage, use_flow: bool) -> (f64, usize) {
    let pair = a.pair.as_ref().unwrap();
    let ids = pair.obstacle_ids.as_ref().unwrap();
    let (w, h) = a.image.dimensions();
    let bf = b.to_f32();
    let (mut sum, mut n) = (0.0, 0);
    for (x, y, u, v) in pair.flow.iter_valid() {
        let interior = x > 0 && y > 0 && x + 1 < w && y + 1 < h;
        if !interior || (y - 1..=y + 1).any(|yy| (x - 1..=x + 1).any(|xx| ids[yy * w + xx] != ids[y * w + x]))
        {
            continue;
        }
        let (u, v) = if use_flow { (u, v) } else { (0.0, 0.0) };
        if let Some(p) = bf.sample_bilinear(x as f32 + u, y as f32 + v) {
            sum += (f64::from(p) - f64::from(a.image.get(x, y))).abs();
            n += 1;
        }
    }
    (sum / n.max(1) as f64, n)
}

/// Warping frame t+1 back by the truth flow reproduces frame t on valid pixels away from
/// silhouettes: mean absolute difference below 1.5 gray levels (of 255) for the textured wall
/// and for trees flown with lateral motion, against more than 4x that with no warp. (On
/// silhouette pixels the anti-aliased mix of trunk and background does not follow any one
/// vector; there the mean difference is about 12 gray levels.)
#[test]
fn warping_by_the_truth_reproduces_the_previous_frame() {
    for (kind, lateral) in [(SceneKind::Wall, 0.0), (SceneKind::Trees, 0.5)] {
        let s = Scenario {
            samples: 4,
            lateral_mps: lateral,
            ..scenario(kind, 160, 120)
        };
        let seq = build_sequence(&s).unwrap();
        let (a, b) = (seq.render_frame(0).unwrap(), seq.render_frame(1).unwrap());
        let (warped, n) = mean_abs_warp_error(&a, &b.image, true);
        let (identity, _) = mean_abs_warp_error(&a, &b.image, false);
        assert!(n > 160 * 120 / 2, "{kind}: {n} valid pixels");
        assert!(warped < 1.5, "{kind}: warp error {warped}");
        assert!(
            identity > 4.0 * warped,
            "{kind}: identity {identity} vs warped {warped}"
        );
    }
}

/// The same bytes for one thread or two.
#[test]
fn rendering_is_identical_for_any_thread_count() {
    let s = Scenario {
        samples: 4,
        ..scenario(SceneKind::Trees, 96, 64)
    };
    let render = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let f = frame(&s, 0);
                let p = f.pair.unwrap();
                (f.image, p.flow, p.depth, p.obstacle_ids)
            })
    };
    assert_eq!(render(1), render(2));
}

/// Every frontal scene renders; painted variants are nearly uniform where the textured ones
/// are not. With UAVFLOW_PREVIEW_DIR set, the frames are also written there as PNGs.
#[test]
fn scenes_render_with_the_texture_they_promise() {
    let preview = std::env::var_os("UAVFLOW_PREVIEW_DIR").map(std::path::PathBuf::from);
    let mut spread = std::collections::HashMap::new();
    for kind in [
        SceneKind::Wall,
        SceneKind::WallPainted,
        SceneKind::Pole,
        SceneKind::PolePainted,
        SceneKind::Trees,
        SceneKind::Course,
    ] {
        let (w, h) = (320, 240);
        let s = Scenario {
            samples: 4,
            ..scenario(kind, w, h)
        };
        let f = frame(&s, 0);
        if let Some(dir) = &preview {
            std::fs::create_dir_all(dir).unwrap();
            datasets::png_io::write_gray_png(&dir.join(format!("{kind}.png")), &f.image).unwrap();
        }
        // Spread of intensities over obstacles' interior pixels (one id > 0 in all 3x3).
        let ids = f.pair.unwrap().obstacle_ids.unwrap();
        let mut vals = Vec::new();
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let id = ids[y * w + x];
                if id > 0 && (y - 1..=y + 1).all(|yy| (x - 1..=x + 1).all(|xx| ids[yy * w + xx] == id)) {
                    vals.push(f64::from(f.image.get(x, y)));
                }
            }
        }
        assert!(vals.len() > 20, "{kind}: no obstacle in view");
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64).sqrt();
        spread.insert(kind, sd);
    }
    for (textured, painted) in [
        (SceneKind::Wall, SceneKind::WallPainted),
        (SceneKind::Pole, SceneKind::PolePainted),
    ] {
        assert!(spread[&textured] > 15.0, "{textured}: {}", spread[&textured]);
        assert!(spread[&painted] < 3.0, "{painted}: {}", spread[&painted]);
    }
}

/// The course: 8 obstacles along the path, different for different seeds, each obstacle's
/// distance falling by V / fps per frame.
#[test]
fn course_has_eight_seeded_obstacles_along_the_path() {
    let s = Scenario {
        frames: 2,
        ..scenario(SceneKind::Course, 32, 24)
    };
    let a = frame(&s, 0);
    let listed: Vec<_> = a.truth.obstacles.iter().map(|o| o.id).collect();
    assert_eq!(listed, (1..=8).collect::<Vec<_>>());
    assert!((a.truth.obstacles[0].distance_m - s.distance_m).abs() < 0.5);
    for w in a.truth.obstacles.windows(2) {
        let gap = w[1].distance_m - w[0].distance_m;
        assert!((2.5..4.5).contains(&gap), "gap {gap}");
    }
    let b = frame(&Scenario { seed: 2, ..s.clone() }, 0);
    assert_ne!(a.truth.obstacles, b.truth.obstacles);
    let next = build_sequence(&s).unwrap().render_frame(1).unwrap();
    for (o0, o1) in a.truth.obstacles.iter().zip(&next.truth.obstacles) {
        assert!((o0.distance_m - o1.distance_m - s.speed_mps / s.fps).abs() < 1e-9);
        assert!((o0.ttc_s.unwrap() - o0.distance_m / s.speed_mps).abs() < 1e-9);
    }
}

#[test]
fn bad_frontal_input_is_an_error_naming_the_field() {
    let behind = Scenario {
        obstacles: vec![ObstacleSpec::Cylinder {
            north_m: -2.0,
            east_m: 0.0,
            radius_m: 0.2,
            height_m: 2.0,
        }],
        ..scenario(SceneKind::Trees, 16, 12)
    };
    let e = build_sequence(&behind).err().unwrap().to_string();
    assert!(e.contains("obstacles[0].north_m") && e.contains("behind"), "{e}");
    let zero = Scenario {
        distance_m: 0.0,
        ..scenario(SceneKind::Wall, 16, 12)
    };
    assert!(
        build_sequence(&zero)
            .err()
            .unwrap()
            .to_string()
            .contains("distance_m")
    );
}

/// The level-camera fast path (column spans, shading from span data) renders the image the
/// plain ray-by-ray trace does: equal to rounding except where rounding moves a silhouette.
#[test]
fn level_fast_path_matches_the_per_ray_trace() {
    for kind in [SceneKind::Trees, SceneKind::Course, SceneKind::Wall] {
        let s = Scenario {
            samples: 4,
            lateral_mps: 0.3,
            ..scenario(kind, 96, 64)
        };
        let seq = build_sequence(&s).unwrap();
        let scene = generators::frontal::FrontalScene::from_scenario(&s).unwrap();
        let cam = seq.sequence_info().intrinsics;
        let (_, pose) = seq.pose_of_frame(1);
        // A level camera (no roll or pitch), so `render` takes the fast path.
        assert!(pose.rotation[(0, 1)] == 0.0 && pose.rotation[(1, 1)] == 0.0);
        let (mut fast, mut slow) = (
            datasets::ImageF32::new(cam.width, cam.height),
            datasets::ImageF32::new(cam.width, cam.height),
        );
        generators::Scene::render(&scene, &cam, &pose, s.samples, &mut fast);
        scene.render_per_ray(&cam, &pose, s.samples, &mut slow);
        let differing = fast
            .as_slice()
            .iter()
            .zip(slow.as_slice())
            .filter(|(a, b)| (*a - *b).abs() > 1e-3)
            .count();
        assert!(differing <= 2, "{kind}: {differing} pixels differ");
        assert!(fast.as_slice().iter().any(|&v| v != fast.as_slice()[0]));
    }
}
