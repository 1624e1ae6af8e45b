//! SAD block matching on a grid, as the low-cost optical-flow sensors do it (PX4FLOW:
//! Honegger et al., "An open source and open hardware embedded metric optical flow CMOS
//! camera for indoor and outdoor applications", ICRA 2013): 8x8 blocks, an exhaustive
//! integer search of +-4 px minimising the sum of absolute differences, then a half-pixel
//! refinement over the 8 half-pixel neighbours of the best integer match.
//!
//! Conventions:
//! - Blocks tile the image from the top-left corner with a stride of `step` pixels; each block's
//!   vector is written to every pixel of its `step x step` cell ("filled per block"). Pixels
//!   right of or below the last whole cell are invalid.
//! - Only displacements that keep the displaced block inside the next frame are searched (as
//!   the sensor does, which never reads outside its window); near the edges the search shrinks.
//! - A block whose texture (mean absolute difference between horizontal and vertical
//!   neighbours, in gray levels) is below `min_texture` is invalid, as PX4FLOW skips
//!   featureless blocks; uniform frames therefore give an all-invalid field.
//! - Half-pixel candidates are bilinear averages of the 2 or 4 neighbouring pixels; all SADs
//!   are exact integers (scaled by 4), so the output does not depend on rounding or threads.
//! - Ties keep the candidate met first: zero displacement first, then raster order.

use datasets::{FlowField, GrayImage};
use rayon::prelude::*;

use crate::error::MethodError;
use crate::flow::registry::{MethodKind, MethodSpec, ParamSpec};
use crate::flow::{DenseFlow, FlowMethod};
use crate::params::{ParamMap, ParamReader, ParamValue};

/// The registry name.
pub const NAME: &str = "block-matching";

/// Block-matching parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct BlockMatchingParams {
    /// Block side in pixels (PX4FLOW: 8).
    pub block_size: usize,
    /// Search radius in whole pixels (PX4FLOW: 4).
    pub search_radius: usize,
    /// Grid stride in pixels (PX4FLOW samples a sparse grid; 8 tiles the image).
    pub step: usize,
    /// Half-pixel refinement (PX4FLOW: on).
    pub half_pixel: bool,
    /// Minimum mean absolute neighbour difference of a block, in gray levels (our choice: 2,
    /// which rejects flat and nearly flat blocks such as sky or a blank wall).
    pub min_texture: f64,
}

impl Default for BlockMatchingParams {
    fn default() -> Self {
        Self {
            block_size: 8,
            search_radius: 4,
            step: 8,
            half_pixel: true,
            min_texture: 2.0,
        }
    }
}

/// The registry entry.
#[must_use]
pub fn spec() -> MethodSpec {
    let d = BlockMatchingParams::default();
    MethodSpec {
        name: NAME,
        kind: MethodKind::Dense,
        summary: "SAD block matching on a grid with half-pixel refinement (PX4FLOW-like sensor)",
        params: vec![
            ParamSpec::new("block_size", d.block_size, "block side in pixels (PX4FLOW: 8)"),
            ParamSpec::new(
                "search_radius",
                d.search_radius,
                "integer search radius in pixels (PX4FLOW: 4)",
            ),
            ParamSpec::new("step", d.step, "grid stride in pixels; each block fills its cell"),
            ParamSpec::new("half_pixel", d.half_pixel, "half-pixel refinement (PX4FLOW: on)"),
            ParamSpec::new(
                "min_texture",
                ParamValue::Float(d.min_texture),
                "minimum mean absolute neighbour difference of a block (gray levels)",
            ),
        ],
        aliases: Vec::new(),
    }
}

/// Builds the method from parameters.
pub fn build(params: &ParamMap) -> Result<FlowMethod, MethodError> {
    let d = BlockMatchingParams::default();
    let mut r = ParamReader::new(NAME, params);
    let p = BlockMatchingParams {
        block_size: r.usize("block_size", d.block_size, 2..=64)?,
        search_radius: r.usize("search_radius", d.search_radius, 1..=32)?,
        step: r.usize("step", d.step, 1..=128)?,
        half_pixel: r.bool("half_pixel", d.half_pixel)?,
        min_texture: r.float("min_texture", d.min_texture, 0.0..=255.0)?,
    };
    r.finish()?;
    Ok(FlowMethod::Dense(Box::new(BlockMatching::new(p))))
}

/// SAD block matching.
#[derive(Clone, Debug, Default)]
pub struct BlockMatching {
    params: BlockMatchingParams,
}

impl BlockMatching {
    #[must_use]
    pub fn new(params: BlockMatchingParams) -> Self {
        Self { params }
    }

    /// One block's vector, `None` when the block lacks texture.
    fn match_block(&self, prev: &GrayImage, next: &GrayImage, bx: usize, by: usize) -> Option<(f32, f32)> {
        let b = self.params.block_size;
        let (w, h) = prev.dimensions();
        let texture = block_texture(prev, bx, by, b);
        if texture < self.params.min_texture {
            return None;
        }
        let r = self.params.search_radius as isize;
        // Displacements keeping the block inside `next`.
        let lo_x = (-r).max(-(bx as isize));
        let hi_x = r.min(w as isize - (bx + b) as isize);
        let lo_y = (-r).max(-(by as isize));
        let hi_y = r.min(h as isize - (by + b) as isize);
        if lo_x > hi_x || lo_y > hi_y {
            return None;
        }
        let sad = |dx: isize, dy: isize| -> u32 {
            let mut s = 0u32;
            for y in 0..b {
                let p = &prev.row(by + y)[bx..bx + b];
                let n = next.row(((by + y) as isize + dy) as usize);
                let start = (bx as isize + dx) as usize;
                for (a, c) in p.iter().zip(&n[start..start + b]) {
                    s += u32::from(a.abs_diff(*c));
                }
            }
            s
        };
        let mut best = (0isize, 0isize);
        let mut best_sad = if (lo_x..=hi_x).contains(&0) && (lo_y..=hi_y).contains(&0) {
            sad(0, 0)
        } else {
            u32::MAX
        };
        for dy in lo_y..=hi_y {
            for dx in lo_x..=hi_x {
                let s = sad(dx, dy);
                if s < best_sad {
                    best_sad = s;
                    best = (dx, dy);
                }
            }
        }
        if best_sad == u32::MAX {
            return None;
        }
        let (mut fx, mut fy) = (best.0 as f32, best.1 as f32);
        if self.params.half_pixel {
            // SADs scaled by 4: 4*prev against the sum of 4 taps forming the half-pixel value.
            let mut best4 = best_sad * 4;
            let mut best_half = (0isize, 0isize);
            for (hx, hy) in [
                (0, -1),
                (-1, 0),
                (1, 0),
                (0, 1),
                (-1, -1),
                (1, -1),
                (-1, 1),
                (1, 1),
            ] {
                // The half-pixel taps reach one pixel further, which must stay inside `next`.
                let (tx, ty) = (best.0 + hx, best.1 + hy);
                if tx < -(bx as isize)
                    || ty < -(by as isize)
                    || tx > w as isize - (bx + b) as isize
                    || ty > h as isize - (by + b) as isize
                {
                    continue;
                }
                let mut s = 0u32;
                for y in 0..b {
                    let p = &prev.row(by + y)[bx..bx + b];
                    let y0 = (by + y) as isize + best.1;
                    let y1 = y0
                        + if hy > 0 {
                            1
                        } else if hy < 0 {
                            -1
                        } else {
                            0
                        };
                    let r0 = next.row(y0 as usize);
                    let r1 = next.row(y1 as usize);
                    let x0 = bx as isize + best.0;
                    let ox = if hx > 0 {
                        1
                    } else if hx < 0 {
                        -1
                    } else {
                        0
                    };
                    for (i, &a) in p.iter().enumerate() {
                        let xa = (x0 + i as isize) as usize;
                        let xb = (x0 + i as isize + ox) as usize;
                        let sum =
                            u32::from(r0[xa]) + u32::from(r0[xb]) + u32::from(r1[xa]) + u32::from(r1[xb]);
                        s += (4 * u32::from(a)).abs_diff(sum);
                    }
                }
                if s < best4 {
                    best4 = s;
                    best_half = (hx, hy);
                }
            }
            fx += 0.5 * best_half.0 as f32;
            fy += 0.5 * best_half.1 as f32;
        }
        Some((fx, fy))
    }
}

/// Mean absolute difference between horizontal and vertical neighbours inside a block.
fn block_texture(img: &GrayImage, bx: usize, by: usize, b: usize) -> f64 {
    let mut sum = 0u32;
    let mut count = 0u32;
    for y in by..by + b {
        let row = &img.row(y)[bx..bx + b];
        for x in 0..b {
            if x + 1 < b {
                sum += u32::from(row[x].abs_diff(row[x + 1]));
                count += 1;
            }
            if y + 1 < by + b {
                sum += u32::from(row[x].abs_diff(img.row(y + 1)[bx + x]));
                count += 1;
            }
        }
    }
    f64::from(sum) / f64::from(count.max(1))
}

impl DenseFlow for BlockMatching {
    fn name(&self) -> &str {
        NAME
    }

    fn params(&self) -> ParamMap {
        let p = &self.params;
        ParamMap::from([
            ("block_size".into(), ParamValue::Int(p.block_size as i64)),
            ("search_radius".into(), ParamValue::Int(p.search_radius as i64)),
            ("step".into(), ParamValue::Int(p.step as i64)),
            ("half_pixel".into(), ParamValue::Bool(p.half_pixel)),
            ("min_texture".into(), ParamValue::Float(p.min_texture)),
        ])
    }

    fn compute(&self, prev: &GrayImage, next: &GrayImage) -> Result<FlowField, MethodError> {
        MethodError::check_same_size(NAME, prev, next)?;
        let (w, h) = prev.dimensions();
        let p = &self.params;
        let cell = p.step.max(p.block_size);
        if w < cell || h < cell {
            return Err(MethodError::ImageTooSmall {
                method: NAME.into(),
                width: w,
                height: h,
                reason: format!(
                    "block_size {} and step {} need at least {cell}x{cell}",
                    p.block_size, p.step
                ),
            });
        }
        // Block origins: the block is centred in its cell.
        let cells_x = (w - cell) / p.step + 1;
        let cells_y = (h - cell) / p.step + 1;
        let offset = (p.step.saturating_sub(p.block_size)) / 2;
        let vectors: Vec<Option<(f32, f32)>> = (0..cells_x * cells_y)
            .into_par_iter()
            .map(|i| {
                let (cx, cy) = (i % cells_x, i / cells_x);
                let cell_x = cx * p.step;
                let cell_y = cy * p.step;
                let bx = (cell_x + offset).min(w - p.block_size);
                let by = (cell_y + offset).min(h - p.block_size);
                self.match_block(prev, next, bx, by)
            })
            .collect();
        let mut flow = FlowField::new(w, h);
        for (i, v) in vectors.iter().enumerate() {
            let Some((u, v)) = *v else { continue };
            let (cx, cy) = (i % cells_x, i / cells_x);
            for y in cy * p.step..((cy + 1) * p.step).min(h) {
                for x in cx * p.step..((cx + 1) * p.step).min(w) {
                    flow.set(x, y, u, v);
                }
            }
        }
        Ok(flow)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texture(w: usize, h: usize, shift_x: isize, shift_y: isize) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let (x, y) = (x as isize - shift_x, y as isize - shift_y);
            let v = (x.wrapping_mul(7919) ^ y.wrapping_mul(104_729)).rem_euclid(251);
            v as u8
        })
    }

    #[test]
    fn integer_shift_is_found_exactly() {
        let prev = texture(64, 48, 0, 0);
        let next = texture(64, 48, 3, -2);
        let flow = BlockMatching::default().compute(&prev, &next).unwrap();
        // Interior cells, whose search is not clipped.
        for y in 8..40 {
            for x in 8..56 {
                assert_eq!(flow.get(x, y), Some((3.0, -2.0)), "({x}, {y})");
            }
        }
        let zero = BlockMatching::default().compute(&prev, &prev).unwrap();
        assert!(zero.iter_valid().all(|(_, _, u, v)| u == 0.0 && v == 0.0));
        assert_eq!(zero.valid_count(), 64 * 48);
    }

    #[test]
    fn half_pixel_shift_is_refined() {
        // A smooth texture shifted by half a pixel: the average of two neighbours.
        let f = |x: f32, y: f32| {
            128.0 + 60.0 * (x * 0.7).sin() * (y * 0.45).cos() + 40.0 * (0.31 * x + 0.53 * y).sin()
        };
        let prev = GrayImage::from_fn(48, 48, |x, y| f(x as f32, y as f32).round() as u8);
        let next = GrayImage::from_fn(48, 48, |x, y| f(x as f32 - 1.5, y as f32).round() as u8);
        let flow = BlockMatching::default().compute(&prev, &next).unwrap();
        let (u, v) = flow.get(20, 20).unwrap();
        assert_eq!((u, v), (1.5, 0.0));
    }

    #[test]
    fn uniform_frames_are_invalid_and_bad_input_errors() {
        let flat = GrayImage::filled(32, 32, 90);
        let flow = BlockMatching::default().compute(&flat, &flat).unwrap();
        assert_eq!(flow.valid_count(), 0);
        let small = GrayImage::filled(4, 4, 0);
        assert!(matches!(
            BlockMatching::default().compute(&small, &small),
            Err(MethodError::ImageTooSmall { .. })
        ));
        assert!(matches!(
            BlockMatching::default().compute(&flat, &GrayImage::filled(32, 31, 0)),
            Err(MethodError::SizeMismatch { .. })
        ));
    }
}
