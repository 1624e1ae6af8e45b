//! Frontal obstacles from scale expansion (Mori and Scherer; `../shared/papers/001_*.txt`,
//! Algorithms 1 and 2): `scale-expansion` and its ablation `scale-expansion-ratio`.
//!
//! Algorithm, comparing frame k with frame k - `n_skip`:
//! 1. SURF-like keypoints and 64-d descriptors in both frames ([`crate::features::surf`]; each
//!    frame is processed once and kept for `n_skip` frames).
//! 2. Nearest-neighbour matches from frame k to frame k - n_skip; matches with descriptor
//!    distance above `max_distance` (the paper's 0.25, on unit-length descriptors) are dropped.
//! 3. Only matches whose keypoint size grew are kept, and (beyond the paper) only those whose
//!    keypoint moved at most `max_shift_frac` of the image width: with the paper's one
//!    keypoint, most false alarms on rendered scenes were repeated structure along the horizon
//!    matched 100-200 px away. With the other defaults it matters less (without it: 1 alarm
//!    moving away and 2 wrong sides more in the sweep below).
//! 4. Algorithm 2 confirms each: a template of side T = size_prev * 1.2/9 * 20 (20 sigma, the
//!    descriptor window) around the previous keypoint is expanded by s = 1.0, 1.0 + `tm_step`,
//!    ..., 1.5 and compared with the region of side T s around the current keypoint;
//!    TM(s) = SSD / s^2. Here the SSD is evaluated on the expanded template's grid (T/n spacing
//!    scaled by s, at most `tm_samples` per side, bilinear samples), so its mean over the grid
//!    equals the paper's SSD over (T s)^2 pixels divided by s^2 up to a constant. A keypoint is an
//!    obstacle keypoint if s_min > 1.2 and TM(s_min) < 0.8 TM(1.0).
//!    Optionally (beyond the paper), TM(s) is the least SSD over whole-pixel shifts of the
//!    expanded region up to `tm_shift_px` each way, because the two keypoints are detected
//!    independently and a pixel of jitter in their positions mimics an expansion. Off by
//!    default: in the sweep below it changed little for 25 times the template cost.
//!    `max_shift_frac = 1` restores the paper's matching.
//!    The ablation (`confirm = "size-ratio"`) takes s = size_cur / size_prev and keeps s > 1.2.
//! 5. Obstacle: the mean position of the obstacle keypoints inside the frontal gate (a centred
//!    rectangle `gate_width_frac` x `gate_height_frac` of the image), reported when there are at
//!    least `min_keypoints`. `side` is the avoidance command: away from the obstacle (an obstacle
//!    left of the principal point gives `right`, and the reverse), as the paper's Algorithm 3
//!    moves sideways away from the obstacle.
//! 6. TTC from the mean confirmed ratio: tau = n_skip dt / (s - 1). With the template, the
//!    ratio is refined by a parabola through TM around s_min (beyond the paper, whose discrete
//!    s_min quantises tau); the confirmation test uses the paper's discrete s_min.
//!
//! Geometry check (DESIGN section 5): an obstacle at distance d approached at V shows expansion
//! d / (d - n_skip V / fps), so s = 1.2 is crossed at d = (n_skip V / fps) * 1.2 / 0.2.
//!
//! Conventions: x right, y down; positions in pixels of frame k; TTC in seconds.

use std::collections::VecDeque;

use datasets::{Frame, GrayImage, SequenceInfo};

use super::{Estimate, FrameEstimate, ParamSpec, Pipeline, PipelineRun, PipelineSpec};
use crate::error::MethodError;
use crate::features::surf::{SurfDescriptor, SurfKeypoint, SurfParams, detect_and_describe, match_nearest};
use crate::params::{ParamMap, ParamReader, ParamValue};

/// How a growing match is confirmed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Confirm {
    /// The paper's Algorithm 2.
    Template,
    /// The ablation: the keypoint size ratio alone.
    SizeRatio,
}

impl Confirm {
    fn name(self) -> &'static str {
        match self {
            Self::Template => "template",
            Self::SizeRatio => "size-ratio",
        }
    }
}

/// Parameters; defaults are the paper's where it gives them.
#[derive(Clone, Debug, PartialEq)]
pub struct ScaleExpansionParams {
    /// Frames between the compared images (the paper: 1).
    pub n_skip: usize,
    pub surf: SurfParams,
    /// Largest descriptor distance of a kept match (the paper: 0.25).
    pub max_distance: f64,
    pub confirm: Confirm,
    /// Scale step of the template search from 1.0 to 1.5 (the paper's figure 7: 0.1).
    pub tm_step: f64,
    /// Confirmation threshold on the expansion (the paper: 1.2).
    pub min_scale: f64,
    /// TM(s_min) must be below this fraction of TM(1.0) (the paper: 0.8).
    pub tm_ratio: f64,
    /// Samples per side of the template grid at most.
    pub tm_samples: usize,
    /// TM(s) is the best SSD over whole-pixel shifts of the expanded region up to this many
    /// pixels each way: the two keypoints are detected independently and their positions
    /// jitter by a pixel or two, and a template centred off its match mimics an expansion
    /// (beyond the paper; the default 0 is the paper's unshifted comparison).
    pub tm_shift_px: usize,
    /// Reject a minimum at the end of the search range (s = 1.5): TM still falling there is not
    /// a located expansion, and on rendered scenes most false confirmations sit there (beyond
    /// the paper, which accepts it; `false` restores the paper's test).
    pub interior_min: bool,
    /// Largest keypoint displacement between the compared frames, as a fraction of the image
    /// width: descriptor matches that jump further are repeated structure (the horizon, a row
    /// of trunks) matched to the wrong instance, and their template test compares unrelated
    /// patches (beyond the paper, which relies on the descriptor distance alone; 1 turns the
    /// gate off).
    pub max_shift_frac: f64,
    /// Template side as a multiple of the paper's size * 1.2/9 * 20 (1 = the paper).
    pub template_frac: f64,
    /// Frontal gate, fractions of the image width and height, centred (the paper's white
    /// rectangle in figure 14 has no stated size; half the image here).
    pub gate_width_frac: f64,
    pub gate_height_frac: f64,
    /// Obstacle keypoints in the gate needed to report an obstacle. The paper states none (any
    /// one, 1); a single confirmed keypoint is too often a chance minimum of TM. In the sweep
    /// (`tools/scale_expansion_sweep.py`: 6 approaches, both sides, 6 flights moving away, 6
    /// hovering; n_skip 1 and 3) 4 gives no alarm hovering or moving away, first alarms at
    /// 0.66-0.78 m (n_skip 1, predicted 0.72) and 1.74-2.70 m (n_skip 3, predicted 2.16) and
    /// 63 of 64 sides right; 1 gives 27 and 36 alarms moving away, first alarms at 2.3-3.1 m
    /// and a third of the sides wrong.
    pub min_keypoints: usize,
}

impl Default for ScaleExpansionParams {
    fn default() -> Self {
        Self {
            n_skip: 1,
            // The paper does not state its SURF threshold. At OpenCV 2.x's default of 100 a
            // rendered 30 cm trunk gets 1-5 keypoints at 320x240 (the AR.Drone's noisy,
            // sharpened frames carry more contrast than 4-sample anti-aliased renders) and,
            // with four required, the sweep's approaches raise no alarm at all; at 5 it gets
            // 15-35.
            surf: SurfParams {
                hessian_threshold: 5.0,
                ..SurfParams::default()
            },
            max_distance: 0.25,
            confirm: Confirm::Template,
            tm_step: 0.1,
            min_scale: 1.2,
            tm_ratio: 0.8,
            tm_samples: 24,
            tm_shift_px: 0,
            template_frac: 1.0,
            max_shift_frac: 0.15,
            interior_min: true,
            gate_width_frac: 0.5,
            gate_height_frac: 0.5,
            min_keypoints: 4,
        }
    }
}

const COLUMNS: [&str; 6] = ["obstacle", "x_px", "y_px", "ttc_s", "keypoints", "expansion"];

fn variant_defaults(name: &str) -> ScaleExpansionParams {
    let mut d = ScaleExpansionParams::default();
    if name == "scale-expansion-ratio" {
        d.confirm = Confirm::SizeRatio;
    }
    d
}

/// Registry entries of `scale-expansion` and `scale-expansion-ratio`.
#[must_use]
pub fn specs() -> Vec<PipelineSpec> {
    [
        (
            "scale-expansion",
            "frontal obstacle from SURF matches confirmed by template expansion (Mori, Scherer)",
        ),
        (
            "scale-expansion-ratio",
            "ablation: scale-expansion with the SURF size ratio alone, no template",
        ),
    ]
    .iter()
    .map(|&(name, summary)| {
        let d = variant_defaults(name);
        PipelineSpec {
            name,
            summary,
            columns: COLUMNS.to_vec(),
            labels: vec!["side"],
            params: vec![
                ParamSpec::new(
                    "n_skip",
                    d.n_skip,
                    "compare frame k with frame k - n_skip (paper: 1)",
                ),
                ParamSpec::new(
                    "hessian_threshold",
                    ParamValue::Float(d.surf.hessian_threshold),
                    "SURF det(H) threshold (paper: unstated; OpenCV 2.x: 100)",
                ),
                ParamSpec::new("octaves", d.surf.octaves, "SURF octaves (OpenCV default 4)"),
                ParamSpec::new(
                    "init_step",
                    d.surf.init_step,
                    "first-octave sampling step, px (Bay: 2)",
                ),
                ParamSpec::new(
                    "max_distance",
                    d.max_distance,
                    "largest descriptor distance kept (paper: 0.25)",
                ),
                ParamSpec::new(
                    "confirm",
                    d.confirm.name(),
                    "template (Algorithm 2) or size-ratio (ablation)",
                ),
                ParamSpec::new("tm_step", d.tm_step, "template scale step from 1.0 to 1.5"),
                ParamSpec::new("min_scale", d.min_scale, "expansion threshold (paper: 1.2)"),
                ParamSpec::new(
                    "tm_ratio",
                    d.tm_ratio,
                    "TM(s_min) < tm_ratio TM(1.0) (paper: 0.8)",
                ),
                ParamSpec::new(
                    "tm_samples",
                    d.tm_samples,
                    "template grid samples per side at most",
                ),
                ParamSpec::new(
                    "tm_shift_px",
                    d.tm_shift_px,
                    "template shift search each way, px (beyond the paper; 0 = paper)",
                ),
                ParamSpec::new(
                    "interior_min",
                    d.interior_min,
                    "reject a TM minimum at s = 1.5 (beyond the paper)",
                ),
                ParamSpec::new(
                    "max_shift_frac",
                    d.max_shift_frac,
                    "largest match displacement / image width (beyond the paper)",
                ),
                ParamSpec::new(
                    "template_frac",
                    d.template_frac,
                    "template side / the paper's size*1.2/9*20",
                ),
                ParamSpec::new(
                    "gate_width_frac",
                    d.gate_width_frac,
                    "frontal gate width, fraction of the image",
                ),
                ParamSpec::new(
                    "gate_height_frac",
                    d.gate_height_frac,
                    "frontal gate height, fraction of the image",
                ),
                ParamSpec::new(
                    "min_keypoints",
                    d.min_keypoints,
                    "obstacle keypoints in the gate needed (paper: 1; 4 from tools/scale_expansion_sweep.py)",
                ),
            ],
        }
    })
    .collect()
}

/// Builds `scale-expansion` or `scale-expansion-ratio`.
pub fn build(name: &'static str, params: &ParamMap) -> Result<Box<dyn Pipeline>, MethodError> {
    let d = variant_defaults(name);
    let mut r = ParamReader::new(name, params);
    let p = ScaleExpansionParams {
        n_skip: r.usize("n_skip", d.n_skip, 1..=100)?,
        surf: SurfParams {
            hessian_threshold: r.float("hessian_threshold", d.surf.hessian_threshold, 0.0..=1e9)?,
            octaves: r.usize("octaves", d.surf.octaves, 1..=8)?,
            init_step: r.usize("init_step", d.surf.init_step, 1..=8)?,
        },
        max_distance: r.float("max_distance", d.max_distance, 0.0..=2.0)?,
        confirm: match r.choice("confirm", d.confirm.name(), &["template", "size-ratio"])? {
            "size-ratio" => Confirm::SizeRatio,
            _ => Confirm::Template,
        },
        tm_step: r.float("tm_step", d.tm_step, 0.005..=0.5)?,
        min_scale: r.float("min_scale", d.min_scale, 1.0..=1.5)?,
        tm_ratio: r.float("tm_ratio", d.tm_ratio, 0.0..=1.0)?,
        tm_samples: r.usize("tm_samples", d.tm_samples, 4..=256)?,
        tm_shift_px: r.usize("tm_shift_px", d.tm_shift_px, 0..=8)?,
        interior_min: r.bool("interior_min", d.interior_min)?,
        template_frac: r.float("template_frac", d.template_frac, 0.05..=4.0)?,
        max_shift_frac: r.float("max_shift_frac", d.max_shift_frac, 0.0..=1.0)?,
        gate_width_frac: r.float("gate_width_frac", d.gate_width_frac, 0.01..=1.0)?,
        gate_height_frac: r.float("gate_height_frac", d.gate_height_frac, 0.01..=1.0)?,
        min_keypoints: r.usize("min_keypoints", d.min_keypoints, 1..=10_000)?,
    };
    r.finish()?;
    Ok(Box::new(ScaleExpansion { name, params: p }))
}

/// The scale-expansion pipeline.
pub struct ScaleExpansion {
    name: &'static str,
    params: ScaleExpansionParams,
}

impl ScaleExpansion {
    /// The parameters in use.
    #[must_use]
    pub fn parameters(&self) -> &ScaleExpansionParams {
        &self.params
    }
}

impl Pipeline for ScaleExpansion {
    fn name(&self) -> &str {
        self.name
    }

    fn params(&self) -> ParamMap {
        let p = &self.params;
        let mut m = ParamMap::new();
        m.insert("n_skip".into(), ParamValue::Int(p.n_skip as i64));
        m.insert(
            "hessian_threshold".into(),
            ParamValue::Float(p.surf.hessian_threshold),
        );
        m.insert("octaves".into(), ParamValue::Int(p.surf.octaves as i64));
        m.insert("init_step".into(), ParamValue::Int(p.surf.init_step as i64));
        m.insert("max_distance".into(), ParamValue::Float(p.max_distance));
        m.insert("confirm".into(), ParamValue::Str(p.confirm.name().into()));
        m.insert("tm_step".into(), ParamValue::Float(p.tm_step));
        m.insert("min_scale".into(), ParamValue::Float(p.min_scale));
        m.insert("tm_ratio".into(), ParamValue::Float(p.tm_ratio));
        m.insert("tm_samples".into(), ParamValue::Int(p.tm_samples as i64));
        m.insert("tm_shift_px".into(), ParamValue::Int(p.tm_shift_px as i64));
        m.insert("interior_min".into(), ParamValue::Bool(p.interior_min));
        m.insert("template_frac".into(), ParamValue::Float(p.template_frac));
        m.insert("max_shift_frac".into(), ParamValue::Float(p.max_shift_frac));
        m.insert("gate_width_frac".into(), ParamValue::Float(p.gate_width_frac));
        m.insert("gate_height_frac".into(), ParamValue::Float(p.gate_height_frac));
        m.insert("min_keypoints".into(), ParamValue::Int(p.min_keypoints as i64));
        m
    }

    fn columns(&self) -> Vec<&'static str> {
        COLUMNS.to_vec()
    }

    fn start(&self, info: &SequenceInfo) -> Result<Box<dyn PipelineRun + '_>, MethodError> {
        super::check_sequence(self.name, info, self.params.n_skip + 1)?;
        Ok(Box::new(ScaleExpansionRun {
            params: &self.params,
            history: VecDeque::with_capacity(self.params.n_skip + 1),
            dt: 1.0 / info.fps,
            centre: [info.intrinsics.cx, info.intrinsics.cy],
        }))
    }
}

/// One processed frame.
struct Processed {
    image: GrayImage,
    keypoints: Vec<SurfKeypoint>,
    descriptors: Vec<SurfDescriptor>,
}

struct ScaleExpansionRun<'a> {
    params: &'a ScaleExpansionParams,
    history: VecDeque<Processed>,
    dt: f64,
    centre: [f64; 2],
}

/// A confirmed obstacle keypoint in the current frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExpandingKeypoint {
    pub x: f64,
    pub y: f64,
    /// The expansion ratio used for the TTC.
    pub scale: f64,
}

/// The result of one frame comparison.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// Every confirmed keypoint (all inside the gate).
    pub confirmed: Vec<ExpandingKeypoint>,
    /// Matches that survived the distance, displacement, growth and gate filters.
    pub growing_matches: usize,
}

impl PipelineRun for ScaleExpansionRun<'_> {
    fn push(&mut self, frame: &Frame) -> Result<Option<FrameEstimate>, MethodError> {
        let (keypoints, descriptors) = detect_and_describe(&frame.image, &self.params.surf);
        self.history.push_back(Processed {
            image: frame.image.clone(),
            keypoints,
            descriptors,
        });
        if self.history.len() > self.params.n_skip + 1 {
            self.history.pop_front();
        }
        if self.history.len() < self.params.n_skip + 1 {
            return Ok(None);
        }
        let prev = &self.history[0];
        let cur = &self.history[self.params.n_skip];
        MethodError::check_same_size("scale-expansion", &prev.image, &cur.image)?;
        let detection = detect_expansion(prev, cur, self.params);
        let (values, side) = self.obstacle_columns(&detection, cur.image.dimensions());
        Ok(Some(FrameEstimate {
            frame: frame.truth.index,
            t_s: frame.truth.t_s,
            values,
            labels: vec![("side".into(), side)],
        }))
    }
}

impl ScaleExpansionRun<'_> {
    fn obstacle_columns(&self, d: &Detection, (w, h): (usize, usize)) -> (Vec<Estimate>, String) {
        let p = self.params;
        let inside: Vec<&ExpandingKeypoint> = d
            .confirmed
            .iter()
            .filter(|k| in_gate(p, (w, h), k.x, k.y))
            .collect();
        let count = Estimate::Value(inside.len() as f64);
        if inside.len() < p.min_keypoints {
            let reason = format!(
                "no obstacle: {} expanding keypoint(s) in the gate, {} needed ({} growing matches)",
                inside.len(),
                p.min_keypoints,
                d.growing_matches
            );
            let missing = Estimate::Missing(reason);
            return (
                vec![
                    Estimate::Value(0.0),
                    missing.clone(),
                    missing.clone(),
                    missing.clone(),
                    count,
                    missing,
                ],
                String::new(),
            );
        }
        let n = inside.len() as f64;
        let x = inside.iter().map(|k| k.x).sum::<f64>() / n;
        let y = inside.iter().map(|k| k.y).sum::<f64>() / n;
        let s = inside.iter().map(|k| k.scale).sum::<f64>() / n;
        let ttc = if s > 1.0 {
            Estimate::finite_or(p.n_skip as f64 * self.dt / (s - 1.0), "expansion too small")
        } else {
            Estimate::Missing("expansion not above 1".into())
        };
        let side = if x < self.centre[0] { "right" } else { "left" };
        (
            vec![
                Estimate::Value(1.0),
                Estimate::Value(x),
                Estimate::Value(y),
                ttc,
                count,
                Estimate::Value(s),
            ],
            side.into(),
        )
    }
}

/// Whether (x, y) lies in the centred frontal gate of a `w` x `h` image.
fn in_gate(p: &ScaleExpansionParams, (w, h): (usize, usize), x: f64, y: f64) -> bool {
    let (gw, gh) = (
        p.gate_width_frac * w as f64 / 2.0,
        p.gate_height_frac * h as f64 / 2.0,
    );
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    (x - cx).abs() <= gw && (y - cy).abs() <= gh
}

fn detect_expansion(prev: &Processed, cur: &Processed, p: &ScaleExpansionParams) -> Detection {
    let matches = match_nearest(&cur.descriptors, &prev.descriptors, p.max_distance as f32);
    let size = cur.image.dimensions();
    let mut confirmed = Vec::new();
    let mut growing = 0;
    let max_shift = p.max_shift_frac * cur.image.width() as f64;
    for m in &matches {
        let (kc, kp) = (cur.keypoints[m.query], prev.keypoints[m.train]);
        if kc.size <= kp.size || f64::from((kc.x - kp.x).hypot(kc.y - kp.y)) > max_shift {
            continue;
        }
        // Only keypoints in the gate can make an obstacle; the template test is most of the
        // cost, so the others are not confirmed.
        if !in_gate(p, size, f64::from(kc.x), f64::from(kc.y)) {
            continue;
        }
        growing += 1;
        let scale = match p.confirm {
            Confirm::SizeRatio => {
                let s = f64::from(kc.size / kp.size);
                (s > p.min_scale).then_some(s)
            }
            Confirm::Template => confirm_by_template(&prev.image, &cur.image, &kp, &kc, p),
        };
        if let Some(scale) = scale {
            confirmed.push(ExpandingKeypoint {
                x: f64::from(kc.x),
                y: f64::from(kc.y),
                scale,
            });
        }
    }
    Detection {
        confirmed,
        growing_matches: growing,
    }
}

/// Bilinear sample of a gray image; `None` outside the pixel-centre rectangle.
#[inline]
fn sample(img: &GrayImage, x: f64, y: f64) -> Option<f64> {
    let (w, h) = img.dimensions();
    if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64) {
        return None;
    }
    // Truncation is the floor here (x, y >= 0), and `f64::floor` is a library call on
    // baseline x86-64.
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (tx, ty) = (x - x0 as f64, y - y0 as f64);
    let (r0, r1) = (img.row(y0), img.row(y1));
    let top = f64::from(r0[x0]) * (1.0 - tx) + f64::from(r0[x1]) * tx;
    let bottom = f64::from(r1[x0]) * (1.0 - tx) + f64::from(r1[x1]) * tx;
    Some(top * (1.0 - ty) + bottom * ty)
}

/// TM(s) of Algorithm 2 for one match at the scales 1.0, 1.0 + `tm_step`, ..., 1.5, with the
/// template's gray-level variance; `None` when less than half the template grid lies inside
/// both images.
#[must_use]
pub fn template_scores(
    prev: &GrayImage,
    cur: &GrayImage,
    kp: &SurfKeypoint,
    kc: &SurfKeypoint,
    p: &ScaleExpansionParams,
) -> Option<(Vec<f64>, Vec<f64>, f64)> {
    let side = f64::from(kp.size) * 1.2 / 9.0 * 20.0 * p.template_frac;
    let n = (side.round() as usize).clamp(4, p.tm_samples);
    let spacing = side / n as f64;
    let max_scale = 1.5;
    let steps = ((max_scale - 1.0) / p.tm_step + 1e-9).floor() as usize;
    let scales: Vec<f64> = (0..=steps).map(|i| 1.0 + i as f64 * p.tm_step).collect();
    let shift = p.tm_shift_px as f64;
    // The grid offsets (the same along both axes) and template 1, with a mask: only samples
    // inside both images at every scale and shift count, so that all TM(s) are means over the
    // same set. A sample inside at s = 1 and s = 1.5 is inside at every s between (the image is
    // convex), so the expanded samples need no further checks.
    let offsets: Vec<f64> = (0..n)
        .map(|i| (i as f64 - (n as f64 - 1.0) / 2.0) * spacing)
        .collect();
    let mut template = vec![0.0; n * n];
    let mut mask = vec![0.0; n * n];
    // `sample`'s domain: the pixel-centre rectangle.
    let (last_x, last_y) = ((cur.width() - 1) as f64, (cur.height() - 1) as f64);
    let mut count = 0usize;
    for (j, &oy) in offsets.iter().enumerate() {
        for (i, &ox) in offsets.iter().enumerate() {
            let Some(a) = sample(prev, f64::from(kp.x) + ox, f64::from(kp.y) + oy) else {
                continue;
            };
            let far = (f64::from(kc.x) + ox * max_scale, f64::from(kc.y) + oy * max_scale);
            let near = (f64::from(kc.x) + ox, f64::from(kc.y) + oy);
            let inside = |(x, y): (f64, f64)| {
                x - shift >= 0.0 && y - shift >= 0.0 && x + shift <= last_x && y + shift <= last_y
            };
            if !inside(far) || !inside(near) {
                continue;
            }
            template[j * n + i] = a;
            mask[j * n + i] = 1.0;
            count += 1;
        }
    }
    if count * 2 < n * n {
        return None;
    }
    let count = count as f64;
    let mean = template.iter().sum::<f64>() / count;
    let variance = template
        .iter()
        .zip(&mask)
        .map(|(a, m)| m * (a - mean) * (a - mean))
        .sum::<f64>()
        / count;
    let k = p.tm_shift_px as i64;
    let tm: Vec<f64> = scales
        .iter()
        .map(|&s| {
            let mut best = f64::INFINITY;
            for dy in -k..=k {
                for dx in -k..=k {
                    let centre = (f64::from(kc.x) + dx as f64, f64::from(kc.y) + dy as f64);
                    best = best.min(masked_ssd(cur, &template, &mask, &offsets, centre, s));
                }
            }
            best / count
        })
        .collect();
    Some((scales, tm, variance))
}

/// Bilinear taps of the grid coordinates `centre + offset * s` along one axis of length
/// `len`: (first index, second index, weight of the second). Coordinates outside are clamped:
/// they belong to masked samples.
fn axis_taps(offsets: &[f64], centre: f64, s: f64, len: usize) -> Vec<(usize, usize, f64)> {
    let last = (len - 1) as f64;
    offsets
        .iter()
        .map(|&o| {
            let c = (centre + o * s).clamp(0.0, last);
            // Truncation is the floor for c >= 0 (`f64::floor` is a library call here).
            let i0 = c as usize;
            (i0, (i0 + 1).min(len - 1), c - i0 as f64)
        })
        .collect()
}

/// Sum over the grid of mask * (template - cur(centre + offset * s))^2, the grid being
/// separable (x taps per column, y taps per row).
fn masked_ssd(
    cur: &GrayImage,
    template: &[f64],
    mask: &[f64],
    offsets: &[f64],
    centre: (f64, f64),
    s: f64,
) -> f64 {
    let (w, h) = cur.dimensions();
    let n = offsets.len();
    let xs = axis_taps(offsets, centre.0, s, w);
    let ys = axis_taps(offsets, centre.1, s, h);
    let mut ssd = 0.0;
    for (j, &(y0, y1, ty)) in ys.iter().enumerate() {
        let (r0, r1) = (cur.row(y0), cur.row(y1));
        let (t_row, m_row) = (&template[j * n..(j + 1) * n], &mask[j * n..(j + 1) * n]);
        for ((&(x0, x1, tx), &a), &m) in xs.iter().zip(t_row).zip(m_row) {
            let top = f64::from(r0[x0]) + (f64::from(r0[x1]) - f64::from(r0[x0])) * tx;
            let bottom = f64::from(r1[x0]) + (f64::from(r1[x1]) - f64::from(r1[x0])) * tx;
            let b = top + (bottom - top) * ty;
            ssd += m * (a - b) * (a - b);
        }
    }
    ssd
}

/// The paper's Algorithm 2 for one match: the refined expansion if confirmed.
#[must_use]
pub fn confirm_by_template(
    prev: &GrayImage,
    cur: &GrayImage,
    kp: &SurfKeypoint,
    kc: &SurfKeypoint,
    p: &ScaleExpansionParams,
) -> Option<f64> {
    let (scales, tm, _variance) = template_scores(prev, cur, kp, kc, p)?;
    let (i_min, &tm_min) = tm.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let s_min = scales[i_min];
    if !(s_min > p.min_scale + 1e-9 && tm_min < p.tm_ratio * tm[0]) {
        return None;
    }
    if p.interior_min && i_min + 1 == tm.len() {
        return None;
    }
    // Parabolic refinement of the minimum for the TTC.
    if i_min > 0 && i_min + 1 < tm.len() {
        let (a, b, c) = (tm[i_min - 1], tm[i_min], tm[i_min + 1]);
        let denom = a - 2.0 * b + c;
        if denom > 0.0 {
            let delta = (0.5 * (a - c) / denom).clamp(-0.5, 0.5);
            return Some(s_min + delta * p.tm_step);
        }
    }
    Some(s_min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::surf::tests::value_noise;

    /// `image` magnified by `s` about (cx, cy) (bilinear).
    fn magnify(image: &GrayImage, s: f64, cx: f64, cy: f64) -> GrayImage {
        GrayImage::from_fn(image.width(), image.height(), |x, y| {
            let (sx, sy) = (cx + (x as f64 - cx) / s, cy + (y as f64 - cy) / s);
            sample(image, sx, sy).unwrap_or(128.0).round() as u8
        })
    }

    fn processed(image: GrayImage, p: &ScaleExpansionParams) -> Processed {
        let (keypoints, descriptors) = detect_and_describe(&image, &p.surf);
        Processed {
            image,
            keypoints,
            descriptors,
        }
    }

    #[test]
    fn a_magnified_image_is_confirmed_at_its_scale_and_a_copy_is_not() {
        let p = ScaleExpansionParams::default();
        let base = value_noise(320, 240, 6.0, 3);
        let prev = processed(base.clone(), &p);
        for (s, expect) in [(1.35, true), (1.1, false), (1.0, false)] {
            let cur = processed(magnify(&base, s, 150.0, 125.0), &p);
            let d = detect_expansion(&prev, &cur, &p);
            if expect {
                assert!(d.confirmed.len() >= 3, "s {s}: {d:?}");
                let mean = d.confirmed.iter().map(|k| k.scale).sum::<f64>() / d.confirmed.len() as f64;
                assert!((mean - s).abs() < 0.06, "s {s}: mean {mean}");
            } else {
                assert!(d.confirmed.is_empty(), "s {s}: {d:?}");
            }
        }
    }

    /// A keypoint found two pixels off its true match (detection jitter) makes the unshifted
    /// template test see an expansion in an unmagnified copy; the shift search does not, and
    /// still confirms a real magnification at its scale.
    #[test]
    fn the_shift_search_absorbs_keypoint_jitter() {
        let base = value_noise(160, 160, 5.0, 11);
        let kp = SurfKeypoint {
            x: 80.0,
            y: 80.0,
            size: 15.0,
            response: 1.0,
            laplacian: 1,
        };
        let jittered = SurfKeypoint {
            x: 82.0,
            y: 79.0,
            ..kp
        };
        let paper = ScaleExpansionParams {
            tm_shift_px: 0,
            ..ScaleExpansionParams::default()
        };
        let shifted = ScaleExpansionParams {
            tm_shift_px: 2,
            ..ScaleExpansionParams::default()
        };
        let copy = base.clone();
        let (_, tm0, _) = template_scores(&base, &copy, &kp, &jittered, &paper).unwrap();
        let (_, tm2, _) = template_scores(&base, &copy, &kp, &jittered, &shifted).unwrap();
        // Unshifted, the jitter costs SSD at s = 1; with the search the copy matches exactly.
        assert!(tm0[0] > 100.0, "{tm0:?}");
        assert!(tm2[0] < 1e-9, "{tm2:?}");
        assert_eq!(confirm_by_template(&base, &copy, &kp, &jittered, &shifted), None);
        let magnified = magnify(&base, 1.3, 80.0, 80.0);
        let s = confirm_by_template(&base, &magnified, &kp, &jittered, &shifted);
        assert!(s.is_some_and(|s| (s - 1.3).abs() < 0.06), "{s:?}");
    }

    /// TM(s) straight from the definition: a bilinear sample per grid point, `None` outside.
    fn reference_scores(
        prev: &GrayImage,
        cur: &GrayImage,
        kp: &SurfKeypoint,
        kc: &SurfKeypoint,
        p: &ScaleExpansionParams,
    ) -> Vec<f64> {
        let side = f64::from(kp.size) * 1.2 / 9.0 * 20.0 * p.template_frac;
        let n = (side.round() as usize).clamp(4, p.tm_samples);
        let spacing = side / n as f64;
        let offset = |i: usize| (i as f64 - (n as f64 - 1.0) / 2.0) * spacing;
        let k = p.tm_shift_px as i64;
        let mut points = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let (ox, oy) = (offset(i), offset(j));
                let a = sample(prev, f64::from(kp.x) + ox, f64::from(kp.y) + oy);
                let ok = [1.0, 1.5].iter().all(|&s| {
                    [-k, k].iter().all(|&d| {
                        let d = d as f64;
                        sample(cur, f64::from(kc.x) + ox * s + d, f64::from(kc.y) + oy * s + d).is_some()
                    })
                });
                if let (Some(a), true) = (a, ok) {
                    points.push((ox, oy, a));
                }
            }
        }
        let steps = (0.5 / p.tm_step + 1e-9).floor() as usize;
        (0..=steps)
            .map(|i| {
                let s = 1.0 + i as f64 * p.tm_step;
                let mut best = f64::INFINITY;
                for dy in -k..=k {
                    for dx in -k..=k {
                        let ssd: f64 = points
                            .iter()
                            .map(|&(ox, oy, a)| {
                                let x = f64::from(kc.x) + dx as f64 + ox * s;
                                let y = f64::from(kc.y) + dy as f64 + oy * s;
                                let b = sample(cur, x, y).unwrap();
                                (a - b) * (a - b)
                            })
                            .sum();
                        best = best.min(ssd);
                    }
                }
                best / points.len() as f64
            })
            .collect()
    }

    /// The separable, masked TM agrees with the definition, also where the grid is cut by the
    /// image border and with the shift search.
    #[test]
    fn template_scores_match_their_reference_version() {
        let base = value_noise(200, 150, 5.0, 7);
        let magnified = magnify(&base, 1.25, 90.0, 70.0);
        let keypoint = |x: f32, y: f32, size: f32| SurfKeypoint {
            x,
            y,
            size,
            response: 1.0,
            laplacian: 1,
        };
        for shift in [0, 2] {
            let p = ScaleExpansionParams {
                tm_shift_px: shift,
                ..ScaleExpansionParams::default()
            };
            for (kp, kc) in [
                (keypoint(90.0, 70.0, 15.0), keypoint(90.4, 69.7, 18.0)),
                (keypoint(40.0, 126.0, 15.0), keypoint(39.0, 127.5, 18.0)),
            ] {
                let (_, fast, _) = template_scores(&base, &magnified, &kp, &kc, &p).unwrap();
                let reference = reference_scores(&base, &magnified, &kp, &kc, &p);
                for (a, b) in fast.iter().zip(&reference) {
                    assert!(
                        (a - b).abs() <= 1e-9 * b.max(1.0),
                        "shift {shift}: {fast:?} vs {reference:?}"
                    );
                }
            }
        }
    }
}
