//! Sample frames shown three ways, one PNG per scene kind of the suite:
//! `plots/sample-SCENE.png` = [texture sample | truth flow | estimated flow | error heat map].
//!
//! The runner keeps no frames, so the report step renders a small pair itself: the scene of
//! the suite's first scenario of that kind, with its seed, altitude, tilt, speed and field of
//! view, at 160 px wide (height kept in proportion), 2 frames, through
//! `generators::build_sequence`; the estimate is Farneback with its registry defaults
//! (`harness::flow::registry`). The images are raster only (no SVG).
//!
//! - Flow colour: the Middlebury colour wheel (Baker et al., "A Database and Evaluation
//!   Methodology for Optical Flow", IJCV 2011; the `colorcode` of the Middlebury flow code):
//!   hue = direction over the 55-colour RY/YG/GC/CB/BM/MR wheel, saturation = magnitude
//!   normalised by the largest truth magnitude; invalid pixels black.
//! - Error heat map: end-point error |f - f_gt| from 0 (black) through red and yellow to
//!   white at 2 px and above; invalid truth gray.

use std::path::{Path, PathBuf};

use datasets::{FlowField, GrayImage, Scenario, SceneKind, Sequence};
use harness::ParamMap;

use crate::error::ReportError;
use crate::plots::encode_png_rgb;
use crate::results_io::write_atomic;

/// Width of the rendered sample, pixels.
pub const SAMPLE_WIDTH: usize = 160;

/// End-point error shown as white, pixels.
pub const HEAT_MAX_PX: f32 = 2.0;

/// The Middlebury colour wheel: 55 RGB colours (RY 15, YG 6, GC 4, CB 11, BM 13, MR 6).
#[must_use]
pub fn color_wheel() -> Vec<[f32; 3]> {
    let (ry, yg, gc, cb, bm, mr) = (15, 6, 4, 11, 13, 6);
    let mut w = Vec::with_capacity(55);
    for i in 0..ry {
        w.push([255.0, 255.0 * i as f32 / ry as f32, 0.0]);
    }
    for i in 0..yg {
        w.push([255.0 - 255.0 * i as f32 / yg as f32, 255.0, 0.0]);
    }
    for i in 0..gc {
        w.push([0.0, 255.0, 255.0 * i as f32 / gc as f32]);
    }
    for i in 0..cb {
        w.push([0.0, 255.0 - 255.0 * i as f32 / cb as f32, 255.0]);
    }
    for i in 0..bm {
        w.push([255.0 * i as f32 / bm as f32, 0.0, 255.0]);
    }
    for i in 0..mr {
        w.push([255.0, 0.0, 255.0 - 255.0 * i as f32 / mr as f32]);
    }
    w
}

/// The Middlebury colour of a flow vector already divided by the normalising magnitude.
#[must_use]
pub fn flow_color(u: f32, v: f32, wheel: &[[f32; 3]]) -> [u8; 3] {
    let n = wheel.len();
    let rad = (u * u + v * v).sqrt();
    let a = (-v).atan2(-u) / std::f32::consts::PI;
    let fk = (a + 1.0) / 2.0 * (n as f32 - 1.0);
    let k0 = (fk.floor() as usize).min(n - 1);
    let k1 = (k0 + 1) % n;
    let f = fk - k0 as f32;
    let mut out = [0u8; 3];
    for c in 0..3 {
        let col = ((1.0 - f) * wheel[k0][c] + f * wheel[k1][c]) / 255.0;
        let col = if rad <= 1.0 {
            1.0 - rad * (1.0 - col)
        } else {
            col * 0.75
        };
        out[c] = (255.0 * col).round().clamp(0.0, 255.0) as u8;
    }
    out
}

/// Flow as Middlebury colours, normalised by `max_rad` (pixels).
#[must_use]
pub fn flow_to_rgb(flow: &FlowField, max_rad: f32) -> Vec<[u8; 3]> {
    let wheel = color_wheel();
    let (w, h) = flow.dimensions();
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            out.push(match flow.get(x, y) {
                Some((u, v)) if u.is_finite() && v.is_finite() => {
                    flow_color(u / max_rad.max(1e-6), v / max_rad.max(1e-6), &wheel)
                }
                _ => [0, 0, 0],
            });
        }
    }
    out
}

/// The heat colour of an end-point error: black, red, yellow, white at [`HEAT_MAX_PX`].
#[must_use]
pub fn heat_color(epe: f32) -> [u8; 3] {
    let t = (epe / HEAT_MAX_PX).clamp(0.0, 1.0) * 3.0;
    let c = |x: f32| (255.0 * x.clamp(0.0, 1.0)).round() as u8;
    [c(t), c(t - 1.0), c(t - 2.0)]
}

/// The error heat map of an estimate against the truth.
#[must_use]
pub fn error_heat_map(estimate: &FlowField, truth: &FlowField) -> Vec<[u8; 3]> {
    let (w, h) = truth.dimensions();
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            out.push(match (truth.get(x, y), estimate.get(x, y)) {
                (Some((tu, tv)), Some((eu, ev))) => {
                    heat_color(((eu - tu).powi(2) + (ev - tv).powi(2)).sqrt())
                }
                (Some(_), None) => [0, 0, 255],
                _ => [128, 128, 128],
            });
        }
    }
    out
}

/// The four panels side by side as one RGB image (width 4 w + 3 gaps of 4 px).
#[must_use]
pub fn compose(image: &GrayImage, truth: &FlowField, estimate: &FlowField) -> (u32, u32, Vec<u8>) {
    let (w, h) = image.dimensions();
    let max_rad = truth
        .iter_valid()
        .map(|(_, _, u, v)| (u * u + v * v).sqrt())
        .fold(0.0f32, f32::max);
    let gray: Vec<[u8; 3]> = image.as_slice().iter().map(|&g| [g, g, g]).collect();
    let panels = [
        gray,
        flow_to_rgb(truth, max_rad),
        flow_to_rgb(estimate, max_rad),
        error_heat_map(estimate, truth),
    ];
    let gap = 4;
    let total_w = 4 * w + 3 * gap;
    let mut buf = vec![255u8; total_w * h * 3];
    for (p, panel) in panels.iter().enumerate() {
        for y in 0..h {
            for x in 0..w {
                let o = (y * total_w + p * (w + gap) + x) * 3;
                buf[o..o + 3].copy_from_slice(&panel[y * w + x]);
            }
        }
    }
    (total_w as u32, h as u32, buf)
}

/// Renders the sample pair of `scene` with the parameters of a results scenario.
fn render_pair(row: &harness::results::ScenarioRow) -> Result<(GrayImage, FlowField, FlowField), String> {
    let kind: SceneKind = row
        .scene
        .parse()
        .map_err(|e: datasets::DatasetError| e.to_string())?;
    let mut s = Scenario::for_scene(kind);
    s.seed = row.seed;
    let aspect = if row.width > 0 {
        row.height as f64 / row.width as f64
    } else {
        0.75
    };
    s.width = SAMPLE_WIDTH;
    s.height = ((SAMPLE_WIDTH as f64 * aspect).round() as usize).max(16);
    s.frames = 2;
    s.samples = 1;
    if row.hfov_deg > 0.0 {
        s.hfov_deg = row.hfov_deg;
    }
    if row.fps > 0.0 {
        s.fps = row.fps;
    }
    s.altitude_m = row.altitude_m;
    s.altitude_error_m = row.altitude_error_m;
    s.tilt_deg = row.tilt_deg;
    s.speed_mps = row.speed_mps;
    s.distance_m = row.distance_m;
    let mut seq = generators::build_sequence(&s).map_err(|e| e.to_string())?;
    let first = seq
        .next_frame()
        .ok_or("no first frame")?
        .map_err(|e| e.to_string())?;
    let second = seq
        .next_frame()
        .ok_or("no second frame")?
        .map_err(|e| e.to_string())?;
    let truth = first.pair.ok_or("no truth flow")?.flow;
    let method =
        harness::flow::registry::build_dense("farneback", &ParamMap::new()).map_err(|e| e.to_string())?;
    let estimate = method
        .compute(&first.image, &second.image)
        .map_err(|e| e.to_string())?;
    Ok((first.image, truth, estimate))
}

/// Writes `plots/sample-SCENE.png` for each scene kind of the suite (first scenario of each);
/// returns the written paths and, per scene that could not be rendered, the reason.
pub fn write_samples(
    plots_dir: &Path,
    scenarios: &[harness::results::ScenarioRow],
) -> Result<(Vec<PathBuf>, Vec<String>), ReportError> {
    let mut seen: Vec<&str> = Vec::new();
    let mut written = Vec::new();
    let mut failed = Vec::new();
    for row in scenarios {
        if seen.contains(&row.scene.as_str()) {
            continue;
        }
        seen.push(&row.scene);
        match render_pair(row) {
            Ok((image, truth, estimate)) => {
                let (w, h, buf) = compose(&image, &truth, &estimate);
                let path = plots_dir.join(format!("sample-{}.png", row.scene));
                let png = encode_png_rgb(w, h, buf).map_err(|message| ReportError::Plot {
                    path: path.clone(),
                    message,
                })?;
                write_atomic(&path, &png)?;
                written.push(path);
            }
            Err(why) => failed.push(format!("sample frames of `{}`: {why}", row.scene)),
        }
    }
    Ok((written, failed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wheel_has_55_colours_and_codes_directions_like_middlebury() {
        let w = color_wheel();
        assert_eq!(w.len(), 55);
        // Zero flow is white. As in Middlebury's computeColor, a = atan2(-v, -u) / pi: flow to
        // the right (a = -1) takes wheel index 0, pure red; flow to the left (a = 0) index 27,
        // the third colour of the cyan-blue run, [0, 255 - 255*2/11, 255].
        assert_eq!(flow_color(0.0, 0.0, &w), [255, 255, 255]);
        assert_eq!(flow_color(1.0, 0.0, &w), [255, 0, 0]);
        assert_eq!(flow_color(-1.0, 0.0, &w), [0, 209, 255]);
        // Half magnitude is halfway to white.
        assert_eq!(flow_color(0.5, 0.0, &w), [255, 128, 128]);
    }

    #[test]
    fn heat_map_runs_black_to_white() {
        assert_eq!(heat_color(0.0), [0, 0, 0]);
        assert_eq!(heat_color(HEAT_MAX_PX), [255, 255, 255]);
        assert_eq!(heat_color(HEAT_MAX_PX / 3.0), [255, 0, 0]);
    }
}
