//! KITTI 16-bit flow PNGs.
//!
//! Each pixel is RGB16: R = u * 64 + 2^15, G = v * 64 + 2^15, B = 1 for a valid vector and 0
//! otherwise. Components are quantised to 1/64 px and limited to about +-512 px.

use std::path::Path;

use crate::error::DatasetError;
use crate::flow::FlowField;
use crate::png_io::{image_error, open_decoder};

/// Reads a KITTI flow PNG; it must be 16-bit RGB.
pub fn read_kitti_flow(path: &Path) -> Result<FlowField, DatasetError> {
    let img = open_decoder(path)?;
    let image::DynamicImage::ImageRgb16(rgb) = img else {
        return Err(DatasetError::Image {
            path: path.into(),
            message: format!("a KITTI flow PNG must be 16-bit RGB, found {:?}", img.color()),
        });
    };
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let mut flow = FlowField::new(w, h);
    for (x, y, p) in rgb.enumerate_pixels() {
        if p.0[2] > 0 {
            let u = (f32::from(p.0[0]) - 32768.0) / 64.0;
            let v = (f32::from(p.0[1]) - 32768.0) / 64.0;
            flow.set(x as usize, y as usize, u, v);
        }
    }
    Ok(flow)
}

/// Writes a KITTI flow PNG; vectors outside the representable range are written invalid.
pub fn write_kitti_flow(path: &Path, flow: &FlowField) -> Result<(), DatasetError> {
    let (w, h) = flow.dimensions();
    let mut data = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let encoded = flow.get(x, y).and_then(|(u, v)| Some((encode(u)?, encode(v)?)));
            match encoded {
                Some((u, v)) => data.extend_from_slice(&[u, v, 1]),
                None => data.extend_from_slice(&[32768, 32768, 0]),
            }
        }
    }
    let buffer = image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(w as u32, h as u32, data)
        .ok_or_else(|| DatasetError::invalid("flow", "buffer size does not match the field"))?;
    buffer
        .save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| image_error(path, e))
}

fn encode(c: f32) -> Option<u16> {
    let q = (c * 64.0 + 32768.0).round();
    (0.0..=65535.0).contains(&q).then_some(q as u16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_quantises_to_a_64th() {
        let dir = tempfile::tempdir().unwrap();
        let flow = FlowField::from_fn(6, 4, |x, y| {
            ((x + y) % 3 != 0).then(|| (x as f32 * 1.3 - 2.0, y as f32 * -0.77))
        });
        let p = dir.path().join("k.png");
        write_kitti_flow(&p, &flow).unwrap();
        let back = read_kitti_flow(&p).unwrap();
        assert_eq!(back.valid(), flow.valid());
        for (x, y, u, v) in flow.iter_valid() {
            let (bu, bv) = back.get(x, y).unwrap();
            assert!((bu - u).abs() <= 1.0 / 128.0 + 1e-6 && (bv - v).abs() <= 1.0 / 128.0 + 1e-6);
        }
    }

    #[test]
    fn out_of_range_vectors_are_written_invalid() {
        let dir = tempfile::tempdir().unwrap();
        let flow = FlowField::uniform(2, 1, 600.0, 0.0);
        let p = dir.path().join("far.png");
        write_kitti_flow(&p, &flow).unwrap();
        assert_eq!(read_kitti_flow(&p).unwrap().valid_count(), 0);
    }

    #[test]
    fn gray_png_and_garbage_are_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("gray.png");
        crate::png_io::write_gray_png(&p, &crate::GrayImage::new(3, 3)).unwrap();
        let e = read_kitti_flow(&p).unwrap_err().to_string();
        assert!(e.contains("gray.png") && e.contains("16-bit"), "{e}");
        let p = dir.path().join("bad.png");
        std::fs::write(&p, [0x89, b'P', b'N', b'G', 0, 0]).unwrap();
        assert!(read_kitti_flow(&p).unwrap_err().to_string().contains("bad.png"));
    }
}
