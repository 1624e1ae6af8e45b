//! PNG reading and writing for gray frames, with decoder limits so that a corrupt or hostile
//! header cannot make the reader allocate more than a 16384 x 16384 image needs.

use std::io::BufReader;
use std::path::Path;

use image::{ImageDecoder, ImageReader, Limits};

use crate::MAX_IMAGE_SIDE;
use crate::error::DatasetError;
use crate::image::GrayImage;

/// Decoder limits shared by every reader here.
pub(crate) fn limits() -> Limits {
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE as u32);
    limits.max_image_height = Some(MAX_IMAGE_SIDE as u32);
    // 16-bit RGB at the largest size, plus slack for the decoder's own buffers.
    limits.max_alloc = Some((MAX_IMAGE_SIDE * MAX_IMAGE_SIDE * 6 + (64 << 20)) as u64);
    limits
}

/// Opens an image with limits applied, returning its decoder for the caller to inspect.
pub(crate) fn open_decoder(path: &Path) -> Result<image::DynamicImage, DatasetError> {
    let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut reader = ImageReader::new(BufReader::new(file))
        .with_guessed_format()
        .map_err(|e| DatasetError::io(path, e))?;
    reader.limits(limits());
    let mut decoder = reader.into_decoder().map_err(|e| image_error(path, e))?;
    decoder.set_limits(limits()).map_err(|e| image_error(path, e))?;
    let (w, h) = decoder.dimensions();
    if w == 0 || h == 0 {
        return Err(DatasetError::BadDimensions {
            path: path.into(),
            width: w.into(),
            height: h.into(),
            max: MAX_IMAGE_SIDE,
        });
    }
    image::DynamicImage::from_decoder(decoder).map_err(|e| image_error(path, e))
}

pub(crate) fn image_error(path: &Path, e: image::ImageError) -> DatasetError {
    DatasetError::Image {
        path: path.into(),
        message: e.to_string(),
    }
}

/// Reads a PNG (or any supported format) as an 8-bit gray frame; colour is converted to luma.
pub fn read_gray(path: &Path) -> Result<GrayImage, DatasetError> {
    let img = open_decoder(path)?;
    let gray = img.into_luma8();
    let (w, h) = gray.dimensions();
    GrayImage::from_vec(w as usize, h as usize, gray.into_raw())
}

/// Writes an 8-bit gray PNG.
pub fn write_gray_png(path: &Path, img: &GrayImage) -> Result<(), DatasetError> {
    let (w, h) = img.dimensions();
    image::save_buffer_with_format(
        path,
        img.as_slice(),
        w as u32,
        h as u32,
        image::ExtendedColorType::L8,
        image::ImageFormat::Png,
    )
    .map_err(|e| image_error(path, e))
}

/// Encodes an 8-bit gray PNG into memory.
pub fn encode_gray_png(img: &GrayImage) -> Vec<u8> {
    let mut out = Vec::new();
    let (w, h) = img.dimensions();
    let encoder = image::codecs::png::PngEncoder::new(&mut out);
    image::ImageEncoder::write_image(
        encoder,
        img.as_slice(),
        w as u32,
        h as u32,
        image::ExtendedColorType::L8,
    )
    .expect("encoding a gray buffer of matching size into memory cannot fail");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gray_png_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let img = GrayImage::from_fn(13, 7, |x, y| (x * 17 + y * 3) as u8);
        let p = dir.path().join("g.png");
        write_gray_png(&p, &img).unwrap();
        assert_eq!(read_gray(&p).unwrap(), img);
    }

    #[test]
    fn corrupt_png_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let img = GrayImage::from_fn(16, 16, |x, y| (x ^ y) as u8);
        let bytes = encode_gray_png(&img);
        let p = dir.path().join("cut.png");
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_gray(&p).unwrap_err().to_string();
        assert!(e.contains("cut.png"), "{e}");
        let p = dir.path().join("junk.png");
        std::fs::write(&p, b"not a png at all").unwrap();
        assert!(read_gray(&p).unwrap_err().to_string().contains("junk.png"));
    }

    #[test]
    fn oversized_header_is_refused_before_decoding() {
        // A valid PNG signature + IHDR claiming 100000 x 100000.
        let dir = tempfile::tempdir().unwrap();
        let mut bytes = encode_gray_png(&GrayImage::new(1, 1));
        // IHDR data starts at byte 16: width (4 bytes BE), height (4 bytes BE).
        bytes[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        bytes[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        // Fix the IHDR CRC so the decoder reads the dimensions rather than failing on the CRC.
        let crc = crc32(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
        let p = dir.path().join("huge.png");
        std::fs::write(&p, &bytes).unwrap();
        let e = read_gray(&p).unwrap_err().to_string();
        assert!(e.contains("huge.png"), "{e}");
    }

    pub(crate) fn crc32(data: &[u8]) -> u32 {
        let mut crc = 0xffff_ffffu32;
        for &b in data {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xedb8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
}
