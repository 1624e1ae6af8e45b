//! Ground-plane scenes against their truth: analytic flow, motion-field equations, warping,
//! anti-aliasing, texture richness, determinism and streaming.
//!
//! Images are 320x180 (or smaller) with the paper's 60 deg HFOV wherever the property does
//! not depend on the pixel count, to keep each test well under a few seconds.

use datasets::{GrayImage, ImageF32, Intrinsics, Scenario, SceneKind, Sequence};
use generators::ground::{GroundScene, ground_truth};
use generators::pose::CameraPose;
use generators::{GenError, Scene, SceneSequence, build_sequence};
use nalgebra::Vector3;

fn scenario(scene: SceneKind, width: usize, height: usize) -> Scenario {
    Scenario {
        width,
        height,
        frames: 3,
        ..Scenario::for_scene(scene)
    }
}

fn build(s: &Scenario) -> SceneSequence {
    build_sequence(s).expect("valid scenario")
}

#[test]
fn level_flight_at_zero_tilt_has_uniform_flow_minus_f_u_over_h_fps() {
    let s = scenario(SceneKind::Forest, 320, 180);
    let seq = build(&s);
    let cam = seq.info().intrinsics;
    let (_, from) = seq.pose_of_frame(0);
    let (_, to) = seq.pose_of_frame(1);
    let truth = ground_truth(&cam, &from, &to);
    let expected_u = -cam.fx * s.speed_mps / (s.altitude_m * s.fps);
    assert!((expected_u + 2.309).abs() < 0.01, "{expected_u}");
    let depth = truth.depth.as_ref().unwrap();
    for y in 0..cam.height {
        for x in 0..cam.width {
            let leaves = (x as f64 + expected_u) < -0.5;
            match truth.flow.get(x, y) {
                Some((u, v)) => {
                    assert!(!leaves, "({x}, {y}) leaves the view but is valid");
                    assert!((f64::from(u) - expected_u).abs() < 1e-4, "u {u} at ({x}, {y})");
                    assert!(v.abs() < 1e-4, "v {v} at ({x}, {y})");
                }
                None => assert!(leaves, "({x}, {y}) stays in view but is invalid"),
            }
            assert!((depth.get(x, y) - 100.0).abs() < 1e-3);
        }
    }
}

/// The instantaneous motion field (Longuet-Higgins and Prazdny 1980, eq. 5-6) for a camera
/// with translational velocity `t` and angular velocity `w` in camera axes, at normalised
/// image point (xn, yn) of depth z; returns the flow in pixels over `dt`.
fn motion_field(f: f64, xn: f64, yn: f64, z: f64, t: &Vector3<f64>, w: &Vector3<f64>, dt: f64) -> (f64, f64) {
    let u = (-t.x + xn * t.z) / z + w.x * xn * yn - w.y * (1.0 + xn * xn) + w.z * yn;
    let v = (-t.y + yn * t.z) / z + w.x * (1.0 + yn * yn) - w.y * xn * yn - w.z * xn;
    (f * u * dt, f * v * dt)
}

/// Truth flow against the closed-form motion field. Truth integrates the motion over one
/// frame; the closed form is its first-order term. The second-order term is about
/// (flow/f + |w| dt + T_z dt / Z) / 2 of the flow, under 1% here (|w| dt < 0.013 rad,
/// T_z dt / Z < 0.5%, flow / f < 1.3%), so a 2% relative tolerance (+0.01 px) is about twice the
/// neglected term and still catches any sign or axis error (which would be 100%).
fn check_closed_form(s: &Scenario) {
    let seq = build(s);
    let cam = seq.info().intrinsics;
    let (state, from) = seq.pose_of_frame(0);
    let (_, to) = seq.pose_of_frame(1);
    let truth = ground_truth(&cam, &from, &to);
    let r_bc = seq.mount().camera_to_body();
    let t_cam = r_bc.transpose() * state.velocity_body;
    let w_cam = r_bc.transpose() * state.rates_body;
    // The ground plane in camera axes: n_c . P = h with n_c the world "down" in camera axes.
    let n_c = from.rotation.transpose() * Vector3::z();
    let h = -from.position.z;
    let dt = 1.0 / s.fps;
    let mut checked = 0;
    let mut max_flow: f64 = 0.0;
    for y in (0..cam.height).step_by(7) {
        for x in (0..cam.width).step_by(7) {
            let Some((u, v)) = truth.flow.get(x, y) else {
                continue;
            };
            let xn = (x as f64 - cam.cx) / cam.fx;
            let yn = (y as f64 - cam.cy) / cam.fy;
            let z = h / n_c.dot(&Vector3::new(xn, yn, 1.0));
            let (eu, ev) = motion_field(cam.fx, xn, yn, z, &t_cam, &w_cam, dt);
            let err = ((f64::from(u) - eu).powi(2) + (f64::from(v) - ev).powi(2)).sqrt();
            let mag = eu.hypot(ev);
            max_flow = max_flow.max(mag);
            assert!(
                err <= 0.02 * mag + 0.01,
                "({x}, {y}): truth ({u}, {v}) vs closed form ({eu:.4}, {ev:.4}), error {err:.4}"
            );
            checked += 1;
        }
    }
    assert!(checked > 900, "{checked} vectors checked");
    assert!(max_flow > 1.0, "the test must move the image: {max_flow}");
}

#[test]
fn tilted_camera_matches_the_motion_field_equations() {
    for tilt in [-30.0, 15.0, 30.0] {
        let s = Scenario {
            tilt_deg: tilt,
            ..scenario(SceneKind::Forest, 320, 180)
        };
        check_closed_form(&s);
    }
}

#[test]
fn body_rates_and_full_velocity_match_the_motion_field_equations() {
    let s = Scenario {
        tilt_deg: 20.0,
        lateral_mps: 3.0,
        vertical_mps: -1.5,
        roll_deg: 4.0,
        pitch_deg: -3.0,
        yaw_deg: 30.0,
        roll_rate_dps: 12.0,
        pitch_rate_dps: -15.0,
        yaw_rate_dps: 20.0,
        ..scenario(SceneKind::City, 320, 180)
    };
    check_closed_form(&s);
}

#[test]
fn depth_of_the_tilted_axis_is_altitude_over_cos_tilt() {
    let s = Scenario {
        tilt_deg: 30.0,
        width: 321,
        height: 181,
        ..scenario(SceneKind::Water, 321, 181)
    };
    let seq = build(&s);
    let cam = seq.info().intrinsics;
    let truth = ground_truth(&cam, &seq.pose_of_frame(0).1, &seq.pose_of_frame(1).1);
    let z = truth.depth.unwrap().get(160, 90);
    assert!(
        (f64::from(z) - 100.0 / 30f64.to_radians().cos()).abs() < 1e-3,
        "{z}"
    );
}

#[test]
fn a_tilt_that_shows_the_horizon_is_rejected_naming_tilt() {
    let s = Scenario {
        tilt_deg: 70.0,
        ..scenario(SceneKind::Forest, 320, 180)
    };
    match build_sequence(&s) {
        Err(GenError::InvalidParameter { field, reason }) => {
            assert_eq!(field, "tilt_deg");
            assert!(reason.contains("horizon"), "{reason}");
        }
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("70 deg tilt with a 60 deg HFOV must be rejected"),
    }
    // 50 deg keeps every corner more than 5 deg below the horizon; 57 deg does not.
    assert!(
        build_sequence(&Scenario {
            tilt_deg: 50.0,
            ..s.clone()
        })
        .is_ok()
    );
    assert!(
        build_sequence(&Scenario {
            tilt_deg: -57.0,
            ..s.clone()
        })
        .is_err()
    );
    // A pitch rate that tips the view up during the flight is caught at the frame it happens.
    let rolling = Scenario {
        tilt_deg: 40.0,
        pitch_rate_dps: 30.0,
        frames: 60,
        ..s
    };
    assert!(build_sequence(&rolling).is_err());
}

/// Mean absolute difference between frame t and frame t+1 sampled at x + flow, over valid
/// pixels at least `margin` pixels from the border.
fn warp_error(a: &GrayImage, b: &GrayImage, flow: &datasets::FlowField, margin: usize) -> (f64, usize) {
    let bf = b.to_f32();
    let (w, h) = a.dimensions();
    let (mut sum, mut n) = (0.0, 0usize);
    for y in margin..h - margin {
        for x in margin..w - margin {
            let Some((u, v)) = flow.get(x, y) else { continue };
            let Some(warped) = bf.sample_bilinear(x as f32 + u, y as f32 + v) else {
                continue;
            };
            sum += f64::from((warped - f32::from(a.get(x, y))).abs());
            n += 1;
        }
    }
    (sum / n.max(1) as f64, n)
}

#[test]
fn warping_frame_t_plus_1_back_by_the_truth_reproduces_frame_t() {
    for kind in [SceneKind::Forest, SceneKind::City] {
        let s = Scenario {
            frames: 2,
            ..scenario(kind, 320, 180)
        };
        let mut seq = build(&s);
        let f0 = seq.next_frame().unwrap().unwrap();
        let f1 = seq.next_frame().unwrap().unwrap();
        let pair = f0.pair.as_ref().unwrap();
        let (mad, n) = warp_error(&f0.image, &f1.image, &pair.flow, 4);
        assert!(n > 40_000, "{n} pixels compared");
        eprintln!("{kind:?}: warp MAD {mad:.3} gray levels over {n} pixels");
        assert!(mad <= 2.0, "{kind:?}: warp MAD {mad}");
        // The check has teeth: warping with zero flow instead leaves a large difference.
        let zero = datasets::FlowField::uniform(320, 180, 0.0, 0.0);
        let (still, _) = warp_error(&f0.image, &f1.image, &zero, 4);
        assert!(
            still > 3.0 * mad,
            "{kind:?}: zero-flow MAD {still} vs truth {mad}"
        );
    }
}

fn render(kind: SceneKind, s: &Scenario, frame: usize, samples: usize) -> ImageF32 {
    let seq = build(s);
    let cam = seq.info().intrinsics;
    let scene = GroundScene::for_kind(kind, s.seed).unwrap();
    let (_, pose) = seq.pose_of_frame(frame);
    let mut out = ImageF32::new(cam.width, cam.height);
    scene.render(&cam, &pose, samples, &mut out);
    out
}

fn mean_abs_diff(a: &ImageF32, b: &ImageF32) -> f64 {
    let sum: f64 = a
        .as_slice()
        .iter()
        .zip(b.as_slice())
        .map(|(x, y)| f64::from((x - y).abs()))
        .sum();
    sum / a.as_slice().len() as f64
}

/// 4 and 16 samples a pixel agree to within 0.5 gray levels on average (measured: 0.01 to
/// 0.23): the band-limited texture leaves little for supersampling to remove. A point-sampled
/// render (1 sample) of the same view is further away (0.08 to 1.14), so the bound is not
/// vacuous.
#[test]
fn four_and_sixteen_samples_differ_little() {
    for (kind, altitude, tilt) in [
        (SceneKind::Forest, 100.0, 0.0),
        (SceneKind::Forest, 300.0, 0.0),
        (SceneKind::City, 300.0, 30.0),
        (SceneKind::Forest, 100.0, 30.0),
    ] {
        let s = Scenario {
            altitude_m: altitude,
            tilt_deg: tilt,
            ..scenario(kind, 240, 135)
        };
        let four = render(kind, &s, 0, 4);
        let sixteen = render(kind, &s, 0, 16);
        let one = render(kind, &s, 0, 1);
        let d4 = mean_abs_diff(&four, &sixteen);
        let d1 = mean_abs_diff(&one, &sixteen);
        eprintln!("{kind:?} {altitude} m {tilt} deg: |4-16| {d4:.3}, |1-16| {d1:.3}");
        assert!(d4 <= 0.5, "{kind:?} {altitude} m {tilt} deg: {d4}");
        assert!(d1 > d4, "{kind:?}: one sample {d1} vs four {d4}");
    }
}

/// Mean gradient magnitude (central differences) and the share of pixels whose 5x5 structure
/// tensor has a smallest eigenvalue, per pixel of the window, above 4 (gray/px)^2: a gradient
/// of 2 gray levels a pixel in every direction, about twice the 8-bit quantisation noise of a
/// gradient, below which Lucas-Kanade cannot localise a window.
fn richness(img: &GrayImage) -> (f64, f64) {
    let f = img.to_f32();
    let (w, h) = f.dimensions();
    let mut gx = vec![0.0f64; w * h];
    let mut gy = vec![0.0f64; w * h];
    let mut grad_sum = 0.0;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let dx = f64::from(f.get(x + 1, y) - f.get(x - 1, y)) / 2.0;
            let dy = f64::from(f.get(x, y + 1) - f.get(x, y - 1)) / 2.0;
            gx[y * w + x] = dx;
            gy[y * w + x] = dy;
            grad_sum += dx.hypot(dy);
        }
    }
    let (mut usable, mut total) = (0usize, 0usize);
    for y in 3..h - 3 {
        for x in 3..w - 3 {
            let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
            for yy in y - 2..=y + 2 {
                for xx in x - 2..=x + 2 {
                    let (p, q) = (gx[yy * w + xx], gy[yy * w + xx]);
                    a += p * p;
                    b += p * q;
                    c += q * q;
                }
            }
            let lambda_min = 0.5 * (a + c - ((a - c).powi(2) + 4.0 * b * b).sqrt()) / 25.0;
            usable += usize::from(lambda_min > 4.0);
            total += 1;
        }
    }
    (
        grad_sum / ((w - 2) * (h - 2)) as f64,
        usable as f64 / total as f64,
    )
}

#[test]
fn texture_richness_is_forest_then_city_then_water() {
    let mut results = Vec::new();
    for kind in [SceneKind::Forest, SceneKind::City, SceneKind::Water] {
        let s = scenario(kind, 320, 180);
        let img = render(kind, &s, 0, 4).to_gray();
        let (grad, usable) = richness(&img);
        eprintln!("{kind:?}: mean gradient {grad:.2}, usable share {usable:.3}");
        results.push((grad, usable));
    }
    let (forest, city, water) = (results[0], results[1], results[2]);
    assert!(forest.0 > city.0 && city.0 > water.0, "gradients {results:?}");
    assert!(forest.1 > city.1 && city.1 > water.1, "usable shares {results:?}");
    assert!(forest.1 > 0.5, "forest must be rich: {results:?}");
}

fn frame_bytes(s: &Scenario, threads: usize) -> Vec<u8> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut seq = build(s);
        let mut bytes = Vec::new();
        for _ in 0..2 {
            let frame = seq.next_frame().unwrap().unwrap();
            bytes.extend_from_slice(frame.image.as_slice());
            let pair = frame.pair.unwrap();
            for (u, v) in pair.flow.u().iter().zip(pair.flow.v()) {
                bytes.extend_from_slice(&u.to_le_bytes());
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        bytes
    })
}

#[test]
fn same_seed_same_bytes_on_one_and_two_threads_and_other_seeds_differ() {
    for kind in [SceneKind::Forest, SceneKind::City, SceneKind::Water] {
        let s = Scenario {
            tilt_deg: 10.0,
            ..scenario(kind, 160, 90)
        };
        let one = frame_bytes(&s, 1);
        let two = frame_bytes(&s, 2);
        assert!(one == two, "{kind:?}: 1 and 2 threads differ");
        let other = frame_bytes(&Scenario { seed: 2, ..s }, 2);
        let frame_len = 160 * 90;
        assert_ne!(
            one[..frame_len],
            other[..frame_len],
            "{kind:?}: seeds 1 and 2 give the same frame"
        );
    }
}

#[test]
fn the_sequence_streams_frame_by_frame_with_truth() {
    let s = Scenario {
        frames: 3,
        ..scenario(SceneKind::Water, 64, 36)
    };
    let mut seq = build(&s);
    assert_eq!(seq.info().scene, "water");
    assert_eq!(seq.info().seed, s.seed);
    for k in 0..3 {
        let frame = seq.next_frame().expect("a frame").expect("rendered");
        assert_eq!(frame.truth.index, k);
        assert!((frame.truth.t_s - k as f64 / 30.0).abs() < 1e-12);
        assert!((frame.truth.altitude_m - 100.0).abs() < 1e-9);
        assert!((frame.truth.position_ned_m[0] - 25.0 * k as f64 / 30.0).abs() < 1e-9);
        assert_eq!(frame.pair.is_some(), k < 2, "frame {k}");
        if let Some(pair) = &frame.pair {
            assert!(pair.depth.is_some() && pair.ttc.is_none() && pair.obstacle_ids.is_none());
        }
    }
    assert!(seq.next_frame().is_none());
    // The true altitude includes the altitude error; the estimator's reference does not.
    let biased = Scenario {
        altitude_error_m: 20.0,
        ..s
    };
    let f = build(&biased).render_frame(0).unwrap();
    assert!((f.truth.altitude_m - 120.0).abs() < 1e-9);
}

#[test]
fn water_glints_stay_fixed_in_the_image_while_the_surface_moves() {
    // Pure translation leaves every pixel's ray direction unchanged, so the glint term is the
    // same in both frames; the swell underneath moves by the truth flow.
    let s = scenario(SceneKind::Water, 160, 90);
    let seq = build(&s);
    let cam: Intrinsics = seq.info().intrinsics;
    let glints = generators::texture::Glints::new(s.seed);
    let pose0: CameraPose = seq.pose_of_frame(0).1;
    let pose1: CameraPose = seq.pose_of_frame(1).1;
    let (mut peak, mut same) = (0.0f32, true);
    for y in 0..cam.height {
        for x in 0..cam.width {
            let a = glints.brightness(&pose0.ray_world(&cam, x as f64, y as f64), 1e-3);
            let b = glints.brightness(&pose1.ray_world(&cam, x as f64, y as f64), 1e-3);
            same &= (a - b).abs() < 1e-4;
            peak = peak.max(a);
        }
    }
    assert!(same, "glints moved with a pure translation");
    assert!(peak > 50.0, "the glitter lobe must be in view: peak {peak}");
}

/// The fast renderer (f32 slopes along rows, located texels, tile slots) against its plain
/// reference (per-sample f64 ray-ground intersection, the same sampling rule): they differ
/// only by f32 rounding of the texel coordinates, far below a gray level. Views cover the
/// blended levels (300 m, odd size), a tilt with several levels across the image, the glints,
/// a rotated camera and the R2 (non-square) sample pattern.
#[test]
fn fast_render_matches_its_plain_reference() {
    for (kind, altitude, tilt, yaw, samples, (w, h)) in [
        (SceneKind::Forest, 100.0, 0.0, 0.0, 4, (160, 90)),
        (SceneKind::Forest, 300.0, 0.0, 33.0, 4, (97, 61)),
        (SceneKind::City, 100.0, 35.0, -20.0, 5, (128, 72)),
        (SceneKind::Water, 80.0, 10.0, 0.0, 4, (120, 68)),
    ] {
        let s = Scenario {
            altitude_m: altitude,
            tilt_deg: tilt,
            yaw_deg: yaw,
            ..scenario(kind, w, h)
        };
        let seq = build(&s);
        let cam = seq.info().intrinsics;
        let (_, pose) = seq.pose_of_frame(1);
        let scene = GroundScene::for_kind(kind, s.seed).unwrap();
        let mut fast = ImageF32::new(w, h);
        scene.render(&cam, &pose, samples, &mut fast);
        let mut reference = ImageF32::new(w, h);
        scene.render_reference(&cam, &pose, samples, &mut reference);
        let worst = fast
            .as_slice()
            .iter()
            .zip(reference.as_slice())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        let mean = mean_abs_diff(&fast, &reference);
        eprintln!("{kind:?} {altitude} m {tilt} deg: fast vs reference max {worst:.4}, mean {mean:.5}");
        assert!(worst < 0.05 && mean < 0.002, "{kind:?}: max {worst}, mean {mean}");
    }
}

/// The row-incremental truth against the per-pixel ray-ground intersection and projection.
#[test]
fn fast_truth_matches_its_plain_reference() {
    let s = Scenario {
        tilt_deg: 25.0,
        lateral_mps: 4.0,
        vertical_mps: 2.0,
        roll_rate_dps: 20.0,
        yaw_rate_dps: -30.0,
        ..scenario(SceneKind::Forest, 161, 91)
    };
    let seq = build(&s);
    let cam = seq.info().intrinsics;
    let (from, to) = (seq.pose_of_frame(0).1, seq.pose_of_frame(1).1);
    let fast = ground_truth(&cam, &from, &to);
    let reference = generators::ground::ground_truth_reference(&cam, &from, &to);
    let (fd, rd) = (fast.depth.unwrap(), reference.depth.unwrap());
    let mut valid = 0;
    for y in 0..cam.height {
        for x in 0..cam.width {
            let (a, b) = (fast.flow.get(x, y), reference.flow.get(x, y));
            assert_eq!(a.is_some(), b.is_some(), "validity at ({x}, {y})");
            if let (Some(a), Some(b)) = (a, b) {
                assert!(
                    (a.0 - b.0).abs() < 1e-4 && (a.1 - b.1).abs() < 1e-4,
                    "({x}, {y}): {a:?} vs {b:?}"
                );
                valid += 1;
            }
            assert!((fd.get(x, y) - rd.get(x, y)).abs() < 1e-3 * rd.get(x, y));
        }
    }
    assert!(valid > 10_000, "{valid}");
    assert!(
        valid < cam.width * cam.height,
        "the test must see vectors leave the view"
    );
}

#[test]
fn the_row_parallel_gray_conversion_equals_to_gray() {
    // Edge values of the rule: clamping, half up, NaN and infinities.
    let values = [
        -3.0,
        0.0,
        0.49,
        0.5,
        1.5,
        2.51,
        127.5,
        254.4,
        254.5,
        255.0,
        300.0,
        f32::NAN,
        f32::INFINITY,
    ];
    let img = ImageF32::from_fn(values.len(), 3, |x, y| values[x] + y as f32 * 0.25);
    let by_rows = generators::scene::to_gray_by_rows(&img);
    assert_eq!(by_rows.as_slice(), img.to_gray().as_slice());
    // Every value from -2 to 258 in steps of 1/64 (all the ties), and their neighbours.
    let sweep: Vec<f32> = (-128..=16_512)
        .flat_map(|k| {
            let v = k as f32 / 64.0;
            [v, v.next_down(), v.next_up()]
        })
        .chain([f32::NEG_INFINITY, -f32::NAN, f32::MAX, f32::MIN_POSITIVE])
        .collect();
    let img = ImageF32::from_vec(sweep.len(), 1, sweep).unwrap();
    assert_eq!(
        generators::scene::to_gray_by_rows(&img).as_slice(),
        img.to_gray().as_slice()
    );
    // And the streamed frame is the rendered exposure converted by the plain rule.
    let seq = build(&scenario(SceneKind::Forest, 96, 54));
    let frame = seq.render_frame(1).unwrap();
    assert_eq!(
        frame.image.as_slice(),
        seq.render_exposure(1).to_gray().as_slice()
    );
}
