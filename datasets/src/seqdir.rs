//! Sequence directories: `frame_0000.png`, `flow_0000.flo` (truth from frame k to k+1) and
//! `truth.json` (intrinsics, per-frame pose, velocity, altitude, TTC, FOE, obstacles).
//!
//! [`SequenceWriter`] streams frames to disk as they are produced; [`DirSequence`] streams
//! them back, so neither side holds the whole flight.

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::DatasetError;
use crate::flo::{read_flo, write_flo};
use crate::png_io::{read_gray, write_gray_png};
use crate::scenario::Scenario;
use crate::sequence::{Frame, Sequence, SequenceInfo};
use crate::truth::{FrameTruth, PairTruth};

/// Format name written into `truth.json`.
pub const FORMAT: &str = "uavflow-sequence";
/// Format version written into `truth.json`.
pub const FORMAT_VERSION: u32 = 1;

/// The contents of `truth.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthFile {
    pub format: String,
    pub version: u32,
    pub info: SequenceInfo,
    /// The scenario the sequence was rendered from, when it was rendered.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<Scenario>,
    pub frames: Vec<FrameTruth>,
}

/// The file name of frame `k`.
#[must_use]
pub fn frame_name(k: usize) -> String {
    format!("frame_{k:04}.png")
}

/// The file name of the flow from frame `k` to `k + 1`.
#[must_use]
pub fn flow_name(k: usize) -> String {
    format!("flow_{k:04}.flo")
}

/// Writes a sequence directory frame by frame.
pub struct SequenceWriter {
    dir: PathBuf,
    info: SequenceInfo,
    scenario: Option<Scenario>,
    truths: Vec<FrameTruth>,
}

impl SequenceWriter {
    /// Creates `dir` (and its parents) for a new sequence.
    pub fn create(dir: &Path, info: SequenceInfo, scenario: Option<Scenario>) -> Result<Self, DatasetError> {
        fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            info,
            scenario,
            truths: Vec::new(),
        })
    }

    /// Writes one frame's image and, when present, its flow truth.
    pub fn write_frame(&mut self, frame: &Frame) -> Result<(), DatasetError> {
        let k = self.truths.len();
        write_gray_png(&self.dir.join(frame_name(k)), &frame.image)?;
        if let Some(pair) = &frame.pair {
            write_flo(&self.dir.join(flow_name(k)), &pair.flow)?;
        }
        let mut truth = frame.truth.clone();
        truth.index = k;
        self.truths.push(truth);
        Ok(())
    }

    /// Writes `truth.json` and returns its path.
    pub fn finish(mut self) -> Result<PathBuf, DatasetError> {
        self.info.frames = self.truths.len();
        let file = TruthFile {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            info: self.info,
            scenario: self.scenario,
            frames: self.truths,
        };
        let path = self.dir.join("truth.json");
        let text = serde_json::to_string_pretty(&file).map_err(|e| DatasetError::Parse {
            path: path.clone(),
            message: e.to_string(),
        })?;
        fs::write(&path, text).map_err(|e| DatasetError::io(&path, e))?;
        Ok(path)
    }
}

/// Writes a whole sequence to `dir`, streaming; returns the number of frames written.
pub fn write_sequence(
    dir: &Path,
    seq: &mut dyn Sequence,
    scenario: Option<Scenario>,
) -> Result<usize, DatasetError> {
    let mut writer = SequenceWriter::create(dir, seq.info().clone(), scenario)?;
    while let Some(frame) = seq.next_frame() {
        writer.write_frame(&frame?)?;
    }
    let n = writer.truths.len();
    writer.finish()?;
    Ok(n)
}

/// Reads `truth.json` of a sequence directory.
pub fn read_truth_file(dir: &Path) -> Result<TruthFile, DatasetError> {
    let path = dir.join("truth.json");
    let text = fs::read_to_string(&path).map_err(|e| DatasetError::io(&path, e))?;
    let file: TruthFile = serde_json::from_str(&text).map_err(|e| DatasetError::Parse {
        path: path.clone(),
        message: e.to_string(),
    })?;
    if file.format != FORMAT {
        return Err(DatasetError::Parse {
            path,
            message: format!("format `{}` is not `{FORMAT}`", file.format),
        });
    }
    if file.version != FORMAT_VERSION {
        return Err(DatasetError::Parse {
            path,
            message: format!(
                "version {} is not supported (this build reads {FORMAT_VERSION})",
                file.version
            ),
        });
    }
    if file.frames.len() != file.info.frames {
        return Err(DatasetError::Parse {
            path,
            message: format!(
                "info.frames = {} but {} frame records",
                file.info.frames,
                file.frames.len()
            ),
        });
    }
    Ok(file)
}

/// A sequence streamed from a directory.
pub struct DirSequence {
    dir: PathBuf,
    info: SequenceInfo,
    scenario: Option<Scenario>,
    truths: std::vec::IntoIter<FrameTruth>,
    next: usize,
}

impl DirSequence {
    /// Opens a sequence directory and reads its `truth.json`.
    pub fn open(dir: &Path) -> Result<Self, DatasetError> {
        if !dir.is_dir() {
            return Err(DatasetError::Sequence {
                path: dir.into(),
                message: "not a directory".into(),
            });
        }
        let file = read_truth_file(dir)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            info: file.info,
            scenario: file.scenario,
            truths: file.frames.into_iter(),
            next: 0,
        })
    }

    /// The scenario recorded in `truth.json`, if any.
    #[must_use]
    pub fn scenario(&self) -> Option<&Scenario> {
        self.scenario.as_ref()
    }

    fn read_frame(&self, k: usize, truth: FrameTruth) -> Result<Frame, DatasetError> {
        let path = self.dir.join(frame_name(k));
        if !path.exists() {
            return Err(DatasetError::Sequence {
                path,
                message: format!("frame {k} listed in truth.json is missing"),
            });
        }
        let image = read_gray(&path)?;
        let cam = &self.info.intrinsics;
        if image.dimensions() != (cam.width, cam.height) {
            return Err(DatasetError::SizeMismatch {
                what: path.display().to_string(),
                expected_width: cam.width,
                expected_height: cam.height,
                found_width: image.width(),
                found_height: image.height(),
            });
        }
        let flow_path = self.dir.join(flow_name(k));
        let pair = if flow_path.exists() {
            let flow = read_flo(&flow_path)?;
            if flow.dimensions() != image.dimensions() {
                return Err(DatasetError::SizeMismatch {
                    what: flow_path.display().to_string(),
                    expected_width: image.width(),
                    expected_height: image.height(),
                    found_width: flow.width(),
                    found_height: flow.height(),
                });
            }
            Some(PairTruth {
                flow,
                depth: None,
                ttc: None,
                obstacle_ids: None,
            })
        } else {
            None
        };
        Ok(Frame { image, truth, pair })
    }
}

impl Sequence for DirSequence {
    fn info(&self) -> &SequenceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Option<Result<Frame, DatasetError>> {
        let truth = self.truths.next()?;
        let k = self.next;
        self.next += 1;
        Some(self.read_frame(k, truth))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FlowField, GrayImage, Intrinsics, VecSequence};

    fn sample_sequence(n: usize) -> VecSequence {
        let cam = Intrinsics::from_hfov(8, 6, 60.0).unwrap();
        let info = SequenceInfo {
            scene: "test".into(),
            intrinsics: cam,
            fps: 30.0,
            frames: n,
            seed: 7,
            degradations: vec![],
        };
        let frames = (0..n)
            .map(|k| Frame {
                image: GrayImage::from_fn(8, 6, |x, y| (x * 10 + y + k) as u8),
                truth: FrameTruth {
                    index: k,
                    t_s: k as f64 / 30.0,
                    altitude_m: 100.0,
                    foe_px: (k == 0).then_some([3.5, 2.5]),
                    ..FrameTruth::default()
                },
                pair: (k + 1 < n).then(|| PairTruth {
                    flow: FlowField::uniform(8, 6, k as f32, -1.0),
                    depth: None,
                    ttc: None,
                    obstacle_ids: None,
                }),
            })
            .collect();
        VecSequence::new(info, frames)
    }

    #[test]
    fn write_then_read_streams_the_same_frames() {
        let dir = tempfile::tempdir().unwrap();
        let mut seq = sample_sequence(3);
        assert_eq!(write_sequence(dir.path(), &mut seq, None).unwrap(), 3);
        let mut back = DirSequence::open(dir.path()).unwrap();
        assert_eq!(back.info().frames, 3);
        let mut expected = sample_sequence(3);
        while let Some(want) = expected.next_frame() {
            let want = want.unwrap();
            let got = back.next_frame().unwrap().unwrap();
            assert_eq!(got.image, want.image);
            assert_eq!(got.truth, want.truth);
            assert_eq!(got.pair.map(|p| p.flow), want.pair.map(|p| p.flow));
        }
        assert!(back.next_frame().is_none());
    }

    #[test]
    fn damaged_directories_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut seq = sample_sequence(3);
        write_sequence(dir.path(), &mut seq, None).unwrap();
        fs::remove_file(dir.path().join(frame_name(1))).unwrap();
        let mut back = DirSequence::open(dir.path()).unwrap();
        assert!(back.next_frame().unwrap().is_ok());
        let e = back.next_frame().unwrap().unwrap_err().to_string();
        assert!(e.contains("frame_0001.png"), "{e}");

        fs::write(dir.path().join("truth.json"), "{ not json").unwrap();
        let e = DirSequence::open(dir.path()).err().unwrap().to_string();
        assert!(e.contains("truth.json"), "{e}");
        assert!(DirSequence::open(&dir.path().join("nowhere")).is_err());
    }
}
