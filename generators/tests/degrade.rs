//! Degradations: seeded, recorded, composable, and never touching the truth.

use datasets::{Degradation, GrayImage, ImageF32, Scenario, SceneKind};
use generators::build_sequence;
use generators::degrade::{apply_degradations, jpeg_round_trip, low_res};

fn wall(w: usize, h: usize) -> Scenario {
    Scenario {
        width: w,
        height: h,
        frames: 4,
        samples: 1,
        ..Scenario::for_scene(SceneKind::Wall)
    }
}

fn every_degradation() -> Vec<Degradation> {
    vec![
        Degradation::MotionBlur {
            exposure_s: 0.02,
            samples: 4,
        },
        Degradation::Vignetting { strength: 0.3 },
        Degradation::Flicker {
            amplitude: 0.05,
            step_probability: 0.5,
            step_size: 0.1,
        },
        Degradation::LowRes { factor: 2.0 },
        Degradation::Noise { sigma: 3.0 },
        Degradation::Jpeg { quality: 60 },
        Degradation::Fpv {
            tear_probability: 0.5,
            drop_probability: 0.2,
            freeze_probability: 0.2,
        },
    ]
}

fn gray_spread(a: &GrayImage, b: &GrayImage) -> (f64, u8) {
    let (mut sum, mut max) = (0.0, 0u8);
    for (p, q) in a.as_slice().iter().zip(b.as_slice()) {
        let d = p.abs_diff(*q);
        sum += f64::from(d);
        max = max.max(d);
    }
    (sum / a.as_slice().len() as f64, max)
}

#[test]
fn degradations_are_deterministic_recorded_and_leave_the_truth_alone() {
    let clean = wall(64, 48);
    let dirty = Scenario {
        degradations: every_degradation(),
        ..clean.clone()
    };
    let run = |s: &Scenario| {
        let seq = build_sequence(s).unwrap();
        assert_eq!(seq.sequence_info().degradations, s.degradations);
        (0..s.frames)
            .map(|k| seq.render_frame(k).unwrap())
            .collect::<Vec<_>>()
    };
    let (c, d1, d2) = (run(&clean), run(&dirty), run(&dirty));
    let mut events = 0;
    for k in 0..clean.frames {
        assert_eq!(d1[k].image, d2[k].image, "frame {k} differs between runs");
        assert_eq!(d1[k].truth.events, d2[k].truth.events);
        assert_ne!(d1[k].image, c[k].image, "frame {k} not degraded");
        let mut truth = d1[k].truth.clone();
        events += truth.events.len();
        truth.events.clear();
        assert_eq!(truth, c[k].truth, "frame {k}: truth changed");
        assert_eq!(d1[k].pair, c[k].pair, "frame {k}: dense truth changed");
    }
    assert!(events > 0, "the FPV and exposure events are recorded");
    // A different seed gives different degradations of the same scene... and a different
    // scene texture, so compare noise alone on one image instead.
    let img = ImageF32::filled(32, 32, 100.0);
    let noise = [Degradation::Noise { sigma: 5.0 }];
    let a = apply_degradations(&noise, 1, 0, img.clone(), None, &mut Vec::new()).unwrap();
    let b = apply_degradations(&noise, 2, 0, img.clone(), None, &mut Vec::new()).unwrap();
    let a2 = apply_degradations(&noise, 1, 1, img, None, &mut Vec::new()).unwrap();
    assert_ne!(a, b);
    assert_ne!(a, a2, "each frame draws its own noise");
}

#[test]
fn stream_and_random_access_agree_with_frozen_frames() {
    let s = Scenario {
        frames: 5,
        degradations: vec![Degradation::Fpv {
            tear_probability: 0.0,
            drop_probability: 0.0,
            freeze_probability: 1.0,
        }],
        ..wall(32, 24)
    };
    let mut seq = build_sequence(&s).unwrap();
    let random: Vec<_> = (0..5).map(|k| seq.render_frame(k).unwrap()).collect();
    let mut streamed = Vec::new();
    while let Some(f) = datasets::Sequence::next_frame(&mut seq) {
        streamed.push(f.unwrap());
    }
    for k in 0..5 {
        assert_eq!(random[k].image, streamed[k].image);
        // Every frame after the first repeats the first.
        assert_eq!(random[k].image, random[0].image);
        assert_eq!(random[k].truth.events.is_empty(), k == 0, "{k}");
    }
}

#[test]
fn zero_exposure_means_no_blur_and_exposure_blurs_vibration() {
    let base = Scenario {
        vibration: datasets::scenario::Vibration {
            frequency_hz: 19.0,
            pitch_amplitude_deg: 3.0,
            heave_amplitude_m: 0.01,
        },
        ..wall(80, 60)
    };
    let sharp = build_sequence(&base).unwrap().render_frame(1).unwrap();
    let zero = Scenario {
        degradations: vec![Degradation::MotionBlur {
            exposure_s: 0.0,
            samples: 8,
        }],
        ..base.clone()
    };
    assert_eq!(
        build_sequence(&zero).unwrap().render_frame(1).unwrap().image,
        sharp.image
    );
    let blurred = Scenario {
        degradations: vec![Degradation::MotionBlur {
            exposure_s: 0.02,
            samples: 8,
        }],
        ..base
    };
    let b = build_sequence(&blurred).unwrap().render_frame(1).unwrap();
    // Blur removes vertical gradient energy (the flapping pitch sweeps the image vertically).
    let energy = |img: &GrayImage| {
        let (w, h) = img.dimensions();
        let mut e = 0.0;
        for y in 1..h {
            for x in 0..w {
                e += (f64::from(img.get(x, y)) - f64::from(img.get(x, y - 1))).powi(2);
            }
        }
        e
    };
    assert!(energy(&b.image) < 0.8 * energy(&sharp.image));
    assert_eq!(b.pair, sharp.pair, "blur never changes the truth");
}

#[test]
fn jpeg_quality_100_is_near_lossless_and_low_quality_is_not() {
    let frame = build_sequence(&Scenario {
        samples: 4,
        ..wall(96, 64)
    })
    .unwrap()
    .render_frame(0)
    .unwrap()
    .image;
    let (mean, max) = gray_spread(&jpeg_round_trip(&frame, 100).unwrap(), &frame);
    assert!(mean < 0.6 && max <= 4, "q100: mean {mean}, max {max}");
    let (mean_low, _) = gray_spread(&jpeg_round_trip(&frame, 5).unwrap(), &frame);
    assert!(mean_low > 4.0 * mean.max(0.25), "q5: mean {mean_low}");
    assert!(jpeg_round_trip(&frame, 0).is_err());
}

#[test]
fn noise_has_the_requested_sigma() {
    let img = ImageF32::filled(128, 128, 128.0);
    let out = apply_degradations(
        &[Degradation::Noise { sigma: 4.0 }],
        7,
        3,
        img,
        None,
        &mut Vec::new(),
    )
    .unwrap();
    let n = out.as_slice().len() as f64;
    let mean = out.as_slice().iter().map(|&p| f64::from(p)).sum::<f64>() / n;
    let var = out
        .as_slice()
        .iter()
        .map(|&p| (f64::from(p) - mean).powi(2))
        .sum::<f64>()
        / n;
    // Rounding to 8 bits adds 1/12 of variance.
    let sigma = (var - 1.0 / 12.0).sqrt();
    assert!(
        (sigma - 4.0).abs() < 0.1 && (mean - 128.0).abs() < 0.1,
        "{sigma} {mean}"
    );
}

#[test]
fn low_res_keeps_size_loses_detail_and_is_identity_at_factor_one() {
    let img = ImageF32::from_fn(40, 30, |x, y| ((x * 37 + y * 91) % 255) as f32);
    assert_eq!(low_res(&img, 1.0), img);
    let out = low_res(&img, 4.0);
    assert_eq!(out.dimensions(), (40, 30));
    let flat = ImageF32::filled(40, 30, 77.0);
    assert!(
        low_res(&flat, 3.0)
            .as_slice()
            .iter()
            .all(|&p| (p - 77.0).abs() < 1e-4)
    );
    let detail = |i: &ImageF32| i.as_slice().windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f32>();
    assert!(detail(&out) < 0.5 * detail(&img));
}

#[test]
fn vignetting_darkens_the_corners_by_its_strength() {
    let img = ImageF32::filled(41, 31, 200.0);
    let out = apply_degradations(
        &[Degradation::Vignetting { strength: 0.5 }],
        1,
        0,
        img,
        None,
        &mut Vec::new(),
    )
    .unwrap();
    assert_eq!(out.get(20, 15), 200);
    assert_eq!(out.get(0, 0), 100);
    assert_eq!(out.get(40, 30), 100);
}

#[test]
fn fpv_drops_and_tears_are_events() {
    let img = ImageF32::from_fn(64, 48, |x, _| (x * 4) as f32);
    let mut events = Vec::new();
    let drop = [Degradation::Fpv {
        tear_probability: 0.0,
        drop_probability: 1.0,
        freeze_probability: 0.0,
    }];
    let out = apply_degradations(&drop, 1, 2, img.clone(), None, &mut events).unwrap();
    assert_eq!(events, vec!["dropped".to_string()]);
    assert_ne!(out, img.to_gray());
    let tear = [Degradation::Fpv {
        tear_probability: 1.0,
        drop_probability: 0.0,
        freeze_probability: 0.0,
    }];
    let mut events = Vec::new();
    let out = apply_degradations(&tear, 1, 2, img.clone(), None, &mut events).unwrap();
    let row: usize = events[0].strip_prefix("tear@").unwrap().parse().unwrap();
    let clean = img.to_gray();
    assert_eq!(
        out.row(row - 1),
        clean.row(row - 1),
        "rows above the tear are intact"
    );
    assert_ne!(out.row(row), clean.row(row), "rows from the tear on are shifted");
}

#[test]
fn flicker_and_exposure_steps_change_brightness_by_their_size() {
    let img = ImageF32::filled(16, 16, 100.0);
    let steps = [Degradation::Flicker {
        amplitude: 0.0,
        step_probability: 1.0,
        step_size: 0.25,
    }];
    let mut events = Vec::new();
    let out = apply_degradations(&steps, 3, 1, img.clone(), None, &mut events).unwrap();
    assert!(events[0].starts_with("exposure-step@"));
    let v = f64::from(out.get(0, 0));
    assert!((v - 125.0).abs() <= 0.5 || (v - 80.0).abs() <= 0.5, "{v}");
    let flicker = [Degradation::Flicker {
        amplitude: 0.1,
        step_probability: 0.0,
        step_size: 0.0,
    }];
    for k in 0..20 {
        let out = apply_degradations(&flicker, 3, k, img.clone(), None, &mut Vec::new()).unwrap();
        assert!((90..=110).contains(&out.get(5, 5)));
    }
}

#[test]
fn more_than_one_exposure_is_an_error() {
    let s = Scenario {
        degradations: vec![
            Degradation::MotionBlur {
                exposure_s: 0.01,
                samples: 2,
            },
            Degradation::MotionBlur {
                exposure_s: 0.02,
                samples: 2,
            },
        ],
        ..wall(16, 12)
    };
    let e = build_sequence(&s).err().unwrap().to_string();
    assert!(e.contains("degradations[1]"), "{e}");
}
