//! Frames shared by the flow benches.

use datasets::GrayImage;

/// A textured frame: a sum of sinusoids at several scales, translated by (dx, dy).
pub fn frame(w: usize, h: usize, dx: f64, dy: f64) -> GrayImage {
    GrayImage::from_fn(w, h, |x, y| {
        let (x, y) = (x as f64 - dx, y as f64 - dy);
        let v = 128.0
            + 40.0 * (x * 0.23 + 0.4).sin() * (y * 0.19).cos()
            + 30.0 * (0.051 * x - 0.037 * y).sin()
            + 20.0 * (0.61 * x + 0.17 * y + 1.0).cos()
            + 15.0 * (0.013 * x * y.sqrt()).sin();
        v.round().clamp(0.0, 255.0) as u8
    })
}
