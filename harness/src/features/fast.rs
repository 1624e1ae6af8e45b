//! FAST corners (Rosten and Drummond, ECCV 2006), the 9-of-16 segment test as OpenCV's
//! `FAST(image, keypoints, threshold, nonmaxSuppression, TYPE_9_16)` (features2d/src/fast.cpp).
//!
//! A pixel p is a corner when at least 9 contiguous pixels of the Bresenham circle of radius 3
//! are all brighter than `p + threshold` or all darker than `p - threshold`. Its score is
//! OpenCV's `cornerScore`: the largest threshold for which it is still a corner, i.e.
//! `max over 9-arcs of (min over the arc of |I - p|, all of one sign) - 1`. With non-maximum
//! suppression a corner is kept when its score is strictly greater than the scores of its 8
//! neighbours (non-corners score 0). Pixels closer than 3 to the edge are never tested, as in
//! OpenCV. Keypoints come out in raster order; rows run in parallel (order-preserving).

use datasets::GrayImage;
use rayon::prelude::*;

/// The circle of radius 3, clockwise from the top, as OpenCV's `makeOffsets` (x, y).
const CIRCLE: [(isize, isize); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// Parameters of [`fast_corners`] (OpenCV's `FastFeatureDetector` defaults).
#[derive(Clone, Debug, PartialEq)]
pub struct FastParams {
    /// Intensity difference to the centre (OpenCV default 10).
    pub threshold: u8,
    /// Keep only local maxima of the score (OpenCV default `true`).
    pub nonmax_suppression: bool,
}

impl Default for FastParams {
    fn default() -> Self {
        Self {
            threshold: 10,
            nonmax_suppression: true,
        }
    }
}

/// One FAST keypoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FastKeypoint {
    pub x: usize,
    pub y: usize,
    /// OpenCV's `cornerScore` (the keypoint's `response`).
    pub score: i32,
}

/// The segment-test score at (x, y), or `None` when the pixel is not a corner at `threshold`.
/// (x, y) must be at least 3 pixels from every edge.
#[must_use]
pub fn fast_score(image: &GrayImage, x: usize, y: usize, threshold: u8) -> Option<i32> {
    let w = image.width() as isize;
    let data = image.as_slice();
    let centre = (y as isize) * w + x as isize;
    let p = i32::from(data[centre as usize]);
    let mut d = [0i32; 16];
    for (k, &(ox, oy)) in CIRCLE.iter().enumerate() {
        d[k] = i32::from(data[(centre + oy * w + ox) as usize]) - p;
    }
    // Quick rejection as OpenCV: among pixels 0, 4, 8, 12 at least two adjacent must pass.
    let t = i32::from(threshold);
    let bright = |k: usize| d[k] > t;
    let dark = |k: usize| d[k] < -t;
    if !((bright(0) || bright(8)) && (bright(4) || bright(12))
        || (dark(0) || dark(8)) && (dark(4) || dark(12)))
    {
        // A 9-arc always covers at least two of the four compass points, adjacent ones.
        return None;
    }
    let mut best = i32::MIN;
    for start in 0..16 {
        let (mut min_bright, mut min_dark) = (i32::MAX, i32::MAX);
        for k in 0..9 {
            let v = d[(start + k) % 16];
            min_bright = min_bright.min(v);
            min_dark = min_dark.min(-v);
        }
        best = best.max(min_bright).max(min_dark);
    }
    (best > t).then_some(best - 1)
}

/// FAST-9 corners of `image` in raster order.
#[must_use]
pub fn fast_corners(image: &GrayImage, params: &FastParams) -> Vec<FastKeypoint> {
    let (w, h) = image.dimensions();
    if w < 7 || h < 7 {
        return Vec::new();
    }
    let t = params.threshold;
    let scores: Vec<i32> = (0..h)
        .into_par_iter()
        .flat_map_iter(|y| {
            (0..w).map(move |x| {
                if (3..h - 3).contains(&y) && (3..w - 3).contains(&x) {
                    fast_score(image, x, y, t).map_or(0, |s| s.max(1))
                } else {
                    0
                }
            })
        })
        .collect();
    (3..h - 3)
        .into_par_iter()
        .flat_map_iter(|y| {
            let scores = &scores;
            (3..w - 3).filter_map(move |x| {
                let s = scores[y * w + x];
                if s == 0 {
                    return None;
                }
                if params.nonmax_suppression {
                    for yy in y - 1..=y + 1 {
                        for xx in x - 1..=x + 1 {
                            if (xx, yy) != (x, y) && scores[yy * w + xx] >= s {
                                return None;
                            }
                        }
                    }
                }
                Some(FastKeypoint { x, y, score: s })
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Plain reference of the segment test: a corner iff 9 contiguous pass at `t`.
    fn is_corner_reference(image: &GrayImage, x: usize, y: usize, t: i32) -> bool {
        let p = i32::from(image.get(x, y));
        let ring: Vec<i32> = CIRCLE
            .iter()
            .map(|&(ox, oy)| i32::from(image.get((x as isize + ox) as usize, (y as isize + oy) as usize)) - p)
            .collect();
        (0..16).any(|s| (0..9).all(|k| ring[(s + k) % 16] > t) || (0..9).all(|k| ring[(s + k) % 16] < -t))
    }

    #[test]
    fn score_agrees_with_the_plain_segment_test_at_every_threshold() {
        let img = GrayImage::from_fn(30, 30, |x, y| ((x * 37 + y * 91 + x * y * 13) % 251) as u8);
        for y in 3..27 {
            for x in 3..27 {
                for t in [0u8, 5, 20, 60] {
                    let corner = is_corner_reference(&img, x, y, i32::from(t));
                    let score = fast_score(&img, x, y, t);
                    assert_eq!(score.is_some(), corner, "({x},{y}) t={t}");
                    if let Some(s) = score {
                        // The score is the largest threshold at which the pixel is still a corner.
                        assert!(s >= i32::from(t) && is_corner_reference(&img, x, y, s));
                        assert!(!is_corner_reference(&img, x, y, s + 1));
                    }
                }
            }
        }
    }

    #[test]
    fn a_bright_square_corner_is_found_and_flat_images_give_none() {
        // A bright quadrant fading away from its corner, so the corner pixel is the strict
        // maximum of the score (a perfectly flat quadrant ties, and OpenCV keeps no tie).
        let img = GrayImage::from_fn(32, 32, |x, y| {
            if x >= 16 && y >= 16 {
                (220 - 3 * (x + y - 32)) as u8
            } else {
                30
            }
        });
        let kps = fast_corners(&img, &FastParams::default());
        assert!(kps.iter().any(|k| (k.x, k.y) == (16, 16)), "{kps:?}");
        assert!(
            kps.iter()
                .all(|k| (k.x as i32 - 16).abs() <= 3 && (k.y as i32 - 16).abs() <= 3),
            "{kps:?}"
        );
        assert!(fast_corners(&GrayImage::filled(32, 32, 77), &FastParams::default()).is_empty());
    }
}
