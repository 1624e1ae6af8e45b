//! Integral images (summed-area tables, Crow 1984; Viola and Jones 2001) for constant-time box
//! sums, as the SURF Fast-Hessian detector uses them.
//!
//! [`IntegralImage`] is a newtype so that it cannot be passed where the original image is meant.
//! Entry (x, y) of the table is the sum of all pixels with column < x and row < y, so the table
//! is (w + 1) x (h + 1) with a zero first row and column, and the sum over the half-open box
//! [x0, x1) x [y0, y1) is I(x1, y1) - I(x0, y1) - I(x1, y0) + I(x0, y0). Sums are exact (`u64`).

use datasets::GrayImage;

/// The summed-area table of a gray image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IntegralImage {
    width: usize,
    height: usize,
    /// (width + 1) * (height + 1) entries, row-major.
    table: Vec<u64>,
}

impl IntegralImage {
    /// Builds the table of `image`.
    #[must_use]
    pub fn new(image: &GrayImage) -> Self {
        let (w, h) = image.dimensions();
        let stride = w + 1;
        let mut table = vec![0u64; stride * (h + 1)];
        for y in 0..h {
            let mut row_sum = 0u64;
            let row = image.row(y);
            let (above, below) = table.split_at_mut((y + 1) * stride);
            let above = &above[y * stride..];
            let below = &mut below[..stride];
            for x in 0..w {
                row_sum += u64::from(row[x]);
                below[x + 1] = above[x + 1] + row_sum;
            }
        }
        Self {
            width: w,
            height: h,
            table,
        }
    }

    /// Width of the original image.
    #[must_use]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height of the original image.
    #[must_use]
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row `y` (0..=height) of the table: entry x is the sum over [0, x) x [0, y).
    ///
    /// # Panics
    /// When y > height.
    #[must_use]
    #[inline]
    pub fn table_row(&self, y: usize) -> &[u64] {
        let s = self.width + 1;
        &self.table[y * s..(y + 1) * s]
    }

    /// The sum over [x0, x1) x [y0, y1); the box must lie inside the image (x1 <= w, y1 <= h,
    /// x0 <= x1, y0 <= y1).
    ///
    /// # Panics
    /// When the box leaves the image (index out of bounds).
    #[must_use]
    #[inline]
    pub fn box_sum(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> u64 {
        let s = self.width + 1;
        let t = &self.table;
        (t[y1 * s + x1] + t[y0 * s + x0]) - (t[y0 * s + x1] + t[y1 * s + x0])
    }

    /// The sum over [x0, x1) x [y0, y1) clipped to the image (0 for a box wholly outside).
    #[must_use]
    #[inline]
    pub fn box_sum_clipped(&self, x0: i64, y0: i64, x1: i64, y1: i64) -> u64 {
        let cx = |x: i64| x.clamp(0, self.width as i64) as usize;
        let cy = |y: i64| y.clamp(0, self.height as i64) as usize;
        let (x0, x1, y0, y1) = (cx(x0), cx(x1), cy(y0), cy(y1));
        if x1 <= x0 || y1 <= y0 {
            return 0;
        }
        self.box_sum(x0, y0, x1, y1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_sums_match_a_direct_sum() {
        let img = GrayImage::from_fn(13, 7, |x, y| ((x * 31 + y * 17) % 256) as u8);
        let ii = IntegralImage::new(&img);
        for (x0, y0, x1, y1) in [(0, 0, 13, 7), (2, 1, 5, 6), (12, 6, 13, 7), (4, 4, 4, 6)] {
            let mut direct = 0u64;
            for y in y0..y1 {
                for x in x0..x1 {
                    direct += u64::from(img.get(x, y));
                }
            }
            assert_eq!(ii.box_sum(x0, y0, x1, y1), direct, "{x0},{y0},{x1},{y1}");
        }
        assert_eq!(ii.box_sum_clipped(-5, -5, 20, 20), ii.box_sum(0, 0, 13, 7));
        assert_eq!(ii.box_sum_clipped(-5, -5, -1, 3), 0);
    }
}
