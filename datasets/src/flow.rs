//! Dense optical flow with a validity mask.
//!
//! Flow is forward flow from frame t to frame t+1 in pixels: the point seen at pixel (x, y)
//! in frame t is seen at (x + u, y + v) in frame t+1. Invalid vectors (out of view,
//! occluded, or not estimated) are marked in the mask; their stored (u, v) is zero.

use rayon::prelude::*;

/// A dense flow field: u and v as f32 with a per-pixel validity flag.
#[derive(Clone, Debug, PartialEq)]
pub struct FlowField {
    width: usize,
    height: usize,
    u: Vec<f32>,
    v: Vec<f32>,
    valid: Vec<bool>,
}

impl FlowField {
    /// A field of the given size with every vector invalid.
    #[must_use]
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            u: vec![0.0; n],
            v: vec![0.0; n],
            valid: vec![false; n],
        }
    }

    /// This field's buffers as a field of `width` x `height`, for a caller that overwrites
    /// every vector (a stream refilling last frame's truth): no zero-filling when the size is
    /// unchanged. The vectors keep whatever the buffers held (new entries are invalid zeros),
    /// so the caller must write each one, keeping invalid ones at zero.
    #[must_use]
    pub fn reuse(mut self, width: usize, height: usize) -> Self {
        let n = width * height;
        self.u.resize(n, 0.0);
        self.v.resize(n, 0.0);
        self.valid.resize(n, false);
        self.width = width;
        self.height = height;
        self
    }

    /// A field where every vector is valid and equal to (u, v).
    #[must_use]
    pub fn uniform(width: usize, height: usize, u: f32, v: f32) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            u: vec![u; n],
            v: vec![v; n],
            valid: vec![true; n],
        }
    }

    /// Builds a field from `f(x, y)`, `None` meaning invalid.
    #[must_use]
    pub fn from_fn(
        width: usize,
        height: usize,
        mut f: impl FnMut(usize, usize) -> Option<(f32, f32)>,
    ) -> Self {
        let mut field = Self::new(width, height);
        for y in 0..height {
            for x in 0..width {
                if let Some((u, v)) = f(x, y) {
                    field.set(x, y, u, v);
                }
            }
        }
        field
    }

    /// Builds a field from u and v planes; non-finite or |component| >= 1e9 vectors are
    /// invalid (the Middlebury convention for unknown flow).
    ///
    /// Runs in parallel over blocks of the planes, and the mask is written as it is computed
    /// (no zero-filled buffer first): producers hand over freshly computed planes, and a
    /// serial pass over them is a large share of a fast method's time on two threads.
    ///
    /// # Panics
    /// When the planes do not both hold `width * height` values.
    #[must_use]
    pub fn from_planes(width: usize, height: usize, mut u: Vec<f32>, mut v: Vec<f32>) -> Self {
        assert_eq!(u.len(), width * height, "u plane size");
        assert_eq!(v.len(), width * height, "v plane size");
        let mut valid = vec![false; u.len()];
        // Blocks of plain loops (they vectorise; a per-element collect did not).
        u.par_chunks_mut(FROM_PLANES_BLOCK)
            .zip(v.par_chunks_mut(FROM_PLANES_BLOCK))
            .zip(valid.par_chunks_mut(FROM_PLANES_BLOCK))
            .for_each(|((u, v), valid)| {
                for ((a, b), ok) in u.iter_mut().zip(v.iter_mut()).zip(valid.iter_mut()) {
                    let known = is_known(*a) & is_known(*b);
                    *a = if known { *a } else { 0.0 };
                    *b = if known { *b } else { 0.0 };
                    *ok = known;
                }
            });
        Self {
            width,
            height,
            u,
            v,
            valid,
        }
    }

    /// Refills this field as `width` x `height` from interleaved `(u, v)` pairs (OpenCV's
    /// two-channel flow layout), with [`Self::from_planes`]'s validity rule, reusing its
    /// buffers: a caller computing pair after pair keeps one field and pays no allocation,
    /// zero-filling or page faults per call. One parallel pass writes every vector and flag.
    ///
    /// # Panics
    /// When `uv` does not hold `2 * width * height` values.
    pub fn fill_from_interleaved(&mut self, width: usize, height: usize, uv: &[f32]) {
        let n = width * height;
        assert_eq!(uv.len(), 2 * n, "interleaved flow size");
        // Every entry is overwritten below, so the resized buffers' old values never show.
        let field = std::mem::replace(self, Self::new(0, 0));
        *self = field.reuse(width, height);
        self.u
            .par_chunks_mut(FROM_PLANES_BLOCK)
            .zip(self.v.par_chunks_mut(FROM_PLANES_BLOCK))
            .zip(self.valid.par_chunks_mut(FROM_PLANES_BLOCK))
            .zip(uv.par_chunks(2 * FROM_PLANES_BLOCK))
            .for_each(|(((u, v), valid), uv)| {
                for (((a, b), ok), pair) in u
                    .iter_mut()
                    .zip(v.iter_mut())
                    .zip(valid.iter_mut())
                    .zip(uv.chunks_exact(2))
                {
                    let known = is_known(pair[0]) & is_known(pair[1]);
                    *a = if known { pair[0] } else { 0.0 };
                    *b = if known { pair[1] } else { 0.0 };
                    *ok = known;
                }
            });
    }

    /// Width in pixels.
    #[must_use]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    #[must_use]
    pub fn height(&self) -> usize {
        self.height
    }
    /// (width, height).
    #[must_use]
    pub fn dimensions(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The vector at (x, y), `None` when invalid or outside the field.
    #[must_use]
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> Option<(f32, f32)> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = y * self.width + x;
        self.valid[i].then(|| (self.u[i], self.v[i]))
    }

    /// Sets a valid vector; non-finite values mark the pixel invalid instead.
    ///
    /// # Panics
    /// When (x, y) is outside the field.
    #[inline]
    pub fn set(&mut self, x: usize, y: usize, u: f32, v: f32) {
        assert!(x < self.width && y < self.height, "({x}, {y}) outside flow field");
        let i = y * self.width + x;
        if u.is_finite() && v.is_finite() {
            self.u[i] = u;
            self.v[i] = v;
            self.valid[i] = true;
        } else {
            self.set_invalid(x, y);
        }
    }

    /// Marks (x, y) invalid.
    ///
    /// # Panics
    /// When (x, y) is outside the field.
    #[inline]
    pub fn set_invalid(&mut self, x: usize, y: usize) {
        assert!(x < self.width && y < self.height, "({x}, {y}) outside flow field");
        let i = y * self.width + x;
        self.u[i] = 0.0;
        self.v[i] = 0.0;
        self.valid[i] = false;
    }

    /// Whether (x, y) holds a valid vector.
    #[must_use]
    pub fn is_valid(&self, x: usize, y: usize) -> bool {
        x < self.width && y < self.height && self.valid[y * self.width + x]
    }

    /// The u plane (zero where invalid).
    #[must_use]
    pub fn u(&self) -> &[f32] {
        &self.u
    }
    /// The v plane (zero where invalid).
    #[must_use]
    pub fn v(&self) -> &[f32] {
        &self.v
    }
    /// The validity mask.
    #[must_use]
    pub fn valid(&self) -> &[bool] {
        &self.valid
    }

    /// Mutable access to the three planes at once, for methods that fill rows in parallel.
    /// Callers keep invalid vectors at zero.
    pub fn planes_mut(&mut self) -> (&mut [f32], &mut [f32], &mut [bool]) {
        (&mut self.u, &mut self.v, &mut self.valid)
    }

    /// Number of valid vectors.
    #[must_use]
    pub fn valid_count(&self) -> usize {
        self.valid.iter().filter(|&&b| b).count()
    }

    /// Share of valid vectors, 0..=1 (0 for an empty field).
    #[must_use]
    pub fn density(&self) -> f64 {
        if self.valid.is_empty() {
            0.0
        } else {
            self.valid_count() as f64 / self.valid.len() as f64
        }
    }

    /// Iterates over valid vectors as (x, y, u, v).
    pub fn iter_valid(&self) -> impl Iterator<Item = (usize, usize, f32, f32)> + '_ {
        let w = self.width.max(1);
        self.valid
            .iter()
            .enumerate()
            .filter(|(_, ok)| **ok)
            .map(move |(i, _)| (i % w, i / w, self.u[i], self.v[i]))
    }
}

/// Values per parallel block of [`FlowField::from_planes`] and [`FlowField::fill_from_interleaved`].
const FROM_PLANES_BLOCK: usize = 1 << 14;

/// Whether a stored component is a known value (Middlebury stores unknown as >= 1e9).
#[inline]
fn is_known(c: f32) -> bool {
    // `abs() < 1e9` is false for NaN and the infinities too.
    c.abs() < 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_components_become_invalid() {
        let f = FlowField::from_planes(3, 1, vec![1.0, 1e10, f32::NAN], vec![2.0, 0.0, 0.0]);
        assert_eq!(f.get(0, 0), Some((1.0, 2.0)));
        assert_eq!(f.get(1, 0), None);
        assert_eq!(f.get(2, 0), None);
        assert_eq!(f.valid_count(), 1);
        assert_eq!(f.get(3, 0), None);
    }

    #[test]
    fn from_planes_over_many_blocks_matches_the_per_vector_rule() {
        // Several parallel blocks and a partial last one, unknown values scattered through.
        let (w, h) = (301, 170);
        let value = |i: usize| match i % 97 {
            3 => f32::NAN,
            17 => 2e9,
            40 => f32::NEG_INFINITY,
            _ => i as f32 * 0.25 - 900.0,
        };
        let u: Vec<f32> = (0..w * h).map(value).collect();
        let v: Vec<f32> = (0..w * h).map(|i| value(i + 50)).collect();
        let f = FlowField::from_planes(w, h, u.clone(), v.clone());
        for i in 0..w * h {
            let known = is_known(u[i]) && is_known(v[i]);
            assert_eq!(f.valid()[i], known, "vector {i}");
            let want = if known { (u[i], v[i]) } else { (0.0, 0.0) };
            assert_eq!((f.u()[i], f.v()[i]), want, "vector {i}");
        }
    }

    #[test]
    fn fill_from_interleaved_equals_from_planes_whatever_the_field_held() {
        let (w, h) = (301, 170);
        let value = |i: usize| match i % 89 {
            5 => f32::NAN,
            30 => -3e9,
            61 => f32::INFINITY,
            _ => i as f32 * 0.125 - 3000.0,
        };
        let u: Vec<f32> = (0..w * h).map(value).collect();
        let v: Vec<f32> = (0..w * h).map(|i| value(i + 44)).collect();
        let uv: Vec<f32> = u.iter().zip(&v).flat_map(|(&a, &b)| [a, b]).collect();
        let want = FlowField::from_planes(w, h, u, v);
        // Same size holding other vectors, larger, smaller and empty: all overwritten alike.
        for before in [
            FlowField::uniform(w, h, 7.0, -7.0),
            FlowField::uniform(w + 40, h + 3, 1.0, 2.0),
            FlowField::uniform(20, 10, 1.0, 2.0),
            FlowField::new(0, 0),
        ] {
            let mut f = before;
            f.fill_from_interleaved(w, h, &uv);
            assert!(f == want, "refilled field differs from from_planes");
        }
    }

    #[test]
    fn reuse_resizes_and_keeps_the_buffers_values() {
        let f = FlowField::uniform(3, 2, 1.5, -2.0);
        let same = f.clone().reuse(3, 2);
        assert_eq!(same, f);
        let grown = f.clone().reuse(4, 2);
        assert_eq!(grown.dimensions(), (4, 2));
        assert_eq!((grown.u().len(), grown.v().len(), grown.valid().len()), (8, 8, 8));
        assert_eq!(grown.valid_count(), 6, "new entries are invalid");
        let shrunk = f.reuse(1, 1);
        assert_eq!(shrunk.get(0, 0), Some((1.5, -2.0)));
        assert_eq!(shrunk.u().len(), 1);
    }

    #[test]
    fn set_rejects_non_finite() {
        let mut f = FlowField::uniform(2, 2, 1.0, 1.0);
        f.set(1, 1, f32::INFINITY, 0.0);
        assert!(!f.is_valid(1, 1));
        assert_eq!(f.density(), 0.75);
        let listed: Vec<_> = f.iter_valid().map(|(x, y, _, _)| (x, y)).collect();
        assert_eq!(listed, vec![(0, 0), (1, 0), (0, 1)]);
    }
}
