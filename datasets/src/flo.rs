//! Middlebury `.flo` files.
//!
//! Layout (little endian): the tag 202021.25 as f32 ("PIEH"), width and height as i32, then
//! width * height interleaved (u, v) f32 pairs, row-major. Unknown flow is stored as 1e10;
//! on read, components with |value| >= 1e9 or NaN are invalid. The header is checked against
//! the file's length before anything is allocated.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::Path;

use crate::MAX_IMAGE_SIDE;
use crate::error::DatasetError;
use crate::flow::FlowField;

/// The Middlebury tag.
pub const FLO_TAG: f32 = 202021.25;
/// The value written for invalid vectors.
pub const FLO_UNKNOWN: f32 = 1e10;

/// Reads a `.flo` file.
pub fn read_flo(path: &Path) -> Result<FlowField, DatasetError> {
    let mut file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let len = file.metadata().map_err(|e| DatasetError::io(path, e))?.len();
    let mut header = [0u8; 12];
    if len < 12 {
        return Err(DatasetError::WrongLength {
            path: path.into(),
            expected: 12,
            found: len,
        });
    }
    file.read_exact(&mut header)
        .map_err(|e| DatasetError::io(path, e))?;
    let tag = f32::from_le_bytes([header[0], header[1], header[2], header[3]]);
    if tag != FLO_TAG {
        return Err(DatasetError::BadFloTag {
            path: path.into(),
            found: tag,
        });
    }
    let width = i32::from_le_bytes([header[4], header[5], header[6], header[7]]);
    let height = i32::from_le_bytes([header[8], header[9], header[10], header[11]]);
    let max = MAX_IMAGE_SIDE as i32;
    if width <= 0 || height <= 0 || width > max || height > max {
        return Err(DatasetError::BadDimensions {
            path: path.into(),
            width: width.into(),
            height: height.into(),
            max: MAX_IMAGE_SIDE,
        });
    }
    let (w, h) = (width as usize, height as usize);
    let expected = 12 + 8 * (w as u64) * (h as u64);
    if len != expected {
        return Err(DatasetError::WrongLength {
            path: path.into(),
            expected,
            found: len,
        });
    }
    let mut bytes = vec![0u8; 8 * w * h];
    file.read_exact(&mut bytes)
        .map_err(|e| DatasetError::io(path, e))?;
    let mut u = Vec::with_capacity(w * h);
    let mut v = Vec::with_capacity(w * h);
    for pair in bytes.chunks_exact(8) {
        u.push(f32::from_le_bytes([pair[0], pair[1], pair[2], pair[3]]));
        v.push(f32::from_le_bytes([pair[4], pair[5], pair[6], pair[7]]));
    }
    Ok(FlowField::from_planes(w, h, u, v))
}

/// Writes a `.flo` file; invalid vectors are written as (1e10, 1e10).
pub fn write_flo(path: &Path, flow: &FlowField) -> Result<(), DatasetError> {
    let (w, h) = flow.dimensions();
    if w == 0 || h == 0 || w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(DatasetError::BadDimensions {
            path: path.into(),
            width: w as i64,
            height: h as i64,
            max: MAX_IMAGE_SIDE,
        });
    }
    let mut bytes = Vec::with_capacity(12 + 8 * w * h);
    bytes.extend_from_slice(&FLO_TAG.to_le_bytes());
    bytes.extend_from_slice(&(w as i32).to_le_bytes());
    bytes.extend_from_slice(&(h as i32).to_le_bytes());
    for i in 0..w * h {
        let (u, v) = if flow.valid()[i] {
            (flow.u()[i], flow.v()[i])
        } else {
            (FLO_UNKNOWN, FLO_UNKNOWN)
        };
        bytes.extend_from_slice(&u.to_le_bytes());
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let file = File::create(path).map_err(|e| DatasetError::io(path, e))?;
    let mut out = BufWriter::new(file);
    out.write_all(&bytes)
        .and_then(|()| out.flush())
        .map_err(|e| DatasetError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn write_raw(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    fn header(tag: f32, w: i32, h: i32) -> Vec<u8> {
        let mut b = tag.to_le_bytes().to_vec();
        b.extend_from_slice(&w.to_le_bytes());
        b.extend_from_slice(&h.to_le_bytes());
        b
    }

    #[test]
    fn round_trip_keeps_values_and_validity() {
        let dir = tempfile::tempdir().unwrap();
        let flow = FlowField::from_fn(5, 3, |x, y| {
            (x != 2).then(|| (x as f32 * 0.5 - 1.0, -(y as f32) * 0.25))
        });
        let p = dir.path().join("a.flo");
        write_flo(&p, &flow).unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().len(), 12 + 8 * 15);
        assert_eq!(read_flo(&p).unwrap(), flow);
    }

    #[test]
    fn corrupt_files_give_typed_errors_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let short = write_raw(d, "short.flo", &[1, 2, 3]);
        assert!(matches!(read_flo(&short), Err(DatasetError::WrongLength { .. })));
        let tag = write_raw(d, "tag.flo", &header(1.0, 1, 1));
        assert!(matches!(read_flo(&tag), Err(DatasetError::BadFloTag { .. })));
        let neg = write_raw(d, "neg.flo", &header(FLO_TAG, -4, 2));
        assert!(matches!(read_flo(&neg), Err(DatasetError::BadDimensions { .. })));
        let zero = write_raw(d, "zero.flo", &header(FLO_TAG, 0, 2));
        assert!(matches!(read_flo(&zero), Err(DatasetError::BadDimensions { .. })));
        // A header claiming a huge field must fail on the length check, not allocate.
        let huge = write_raw(d, "huge.flo", &header(FLO_TAG, 16384, 16384));
        assert!(matches!(read_flo(&huge), Err(DatasetError::WrongLength { .. })));
        let over = write_raw(d, "over.flo", &header(FLO_TAG, 16385, 1));
        assert!(matches!(read_flo(&over), Err(DatasetError::BadDimensions { .. })));
        let mut trunc = header(FLO_TAG, 2, 2);
        trunc.extend_from_slice(&[0u8; 20]);
        let trunc = write_raw(d, "trunc.flo", &trunc);
        let err = read_flo(&trunc).unwrap_err();
        assert!(err.to_string().contains("trunc.flo"), "{err}");
        let mut long = header(FLO_TAG, 1, 1);
        long.extend_from_slice(&[0u8; 12]);
        let long = write_raw(d, "long.flo", &long);
        assert!(matches!(read_flo(&long), Err(DatasetError::WrongLength { .. })));
        let missing = d.join("missing.flo");
        assert!(matches!(read_flo(&missing), Err(DatasetError::Io { .. })));
    }

    #[test]
    fn unknown_and_nan_read_as_invalid() {
        let dir = tempfile::tempdir().unwrap();
        let mut b = header(FLO_TAG, 3, 1);
        for (u, v) in [(1.5f32, 2.0f32), (1e10, 1e10), (f32::NAN, 0.0)] {
            b.extend_from_slice(&u.to_le_bytes());
            b.extend_from_slice(&v.to_le_bytes());
        }
        let p = write_raw(dir.path(), "nan.flo", &b);
        let f = read_flo(&p).unwrap();
        assert_eq!(f.get(0, 0), Some((1.5, 2.0)));
        assert!(!f.is_valid(1, 0) && !f.is_valid(2, 0));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn any_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
            let dir = tempfile::tempdir().unwrap();
            let p = write_raw(dir.path(), "fuzz.flo", &bytes);
            let _ = read_flo(&p);
        }
    }
}
