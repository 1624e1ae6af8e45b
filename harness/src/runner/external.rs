//! External-command flow methods: a user's Python, OpenCV or learned method scored without
//! writing Rust.
//!
//! The suite gives a command template with `{prev}`, `{next}` and `{out}`. For each frame pair
//! the runner writes both frames as 8-bit gray PNGs into a private temporary directory, runs the
//! template through `sh -c` with the placeholders replaced by the (single-quoted) paths, and
//! reads the Middlebury `.flo` the command wrote to `{out}`. A non-zero exit status, a missing or
//! malformed `.flo` or one of the wrong size is a [`MethodError::Failed`] carrying the command's
//! stderr (its last lines), which the runner turns into an error row.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};

use datasets::{FlowField, GrayImage, flo, png_io};

use crate::error::MethodError;
use crate::flow::DenseFlow;
use crate::params::{ParamMap, ParamValue};

/// A dense method run as an external command.
pub struct ExternalFlow {
    label: String,
    command: String,
}

/// A temporary directory removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> std::io::Result<Self> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("uavflow-external-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        Ok(Self(dir))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Quotes a path for `sh`: single quotes, with embedded ones closed and escaped.
fn shell_quote(path: &Path) -> String {
    format!("'{}'", path.display().to_string().replace('\'', r"'\''"))
}

impl ExternalFlow {
    /// A method labelled `label` running `command` (which must contain the three placeholders).
    #[must_use]
    pub fn new(label: &str, command: &str) -> Self {
        Self {
            label: label.to_string(),
            command: command.to_string(),
        }
    }

    fn failed(&self, message: impl Into<String>) -> MethodError {
        MethodError::Failed {
            method: self.label.clone(),
            message: message.into(),
        }
    }
}

impl DenseFlow for ExternalFlow {
    fn name(&self) -> &str {
        &self.label
    }

    fn params(&self) -> ParamMap {
        let mut p = ParamMap::new();
        p.insert("command".into(), ParamValue::Str(self.command.clone()));
        p
    }

    fn compute(&self, prev: &GrayImage, next: &GrayImage) -> Result<FlowField, MethodError> {
        MethodError::check_same_size(&self.label, prev, next)?;
        let dir =
            TempDir::new().map_err(|e| self.failed(format!("cannot create a temporary directory: {e}")))?;
        let (p, n, o) = (
            dir.0.join("prev.png"),
            dir.0.join("next.png"),
            dir.0.join("out.flo"),
        );
        png_io::write_gray_png(&p, prev)?;
        png_io::write_gray_png(&n, next)?;
        let command = self
            .command
            .replace("{prev}", &shell_quote(&p))
            .replace("{next}", &shell_quote(&n))
            .replace("{out}", &shell_quote(&o));
        let output = Command::new("sh")
            .arg("-c")
            .arg(&command)
            .output()
            .map_err(|e| self.failed(format!("cannot start `sh -c {command}`: {e}")))?;
        if !output.status.success() {
            let stderr = String::from_utf8_lossy(&output.stderr);
            let tail: Vec<&str> = stderr.lines().rev().take(5).collect();
            let tail: Vec<&str> = tail.into_iter().rev().collect();
            return Err(self.failed(format!(
                "command `{}` exited with {}: {}",
                self.command,
                output.status,
                tail.join(" | ")
            )));
        }
        let flow = flo::read_flo(&o).map_err(|e| self.failed(format!("command `{}`: {e}", self.command)))?;
        if flow.dimensions() != prev.dimensions() {
            return Err(self.failed(format!(
                "command `{}` wrote a {}x{} field for {}x{} frames",
                self.command,
                flow.width(),
                flow.height(),
                prev.width(),
                prev.height()
            )));
        }
        Ok(flow)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failing_command_is_an_error_with_its_stderr() {
        let m = ExternalFlow::new("ext", "echo broken >&2; exit 3 # {prev} {next} {out}");
        let img = GrayImage::new(4, 3);
        let e = m.compute(&img, &img).unwrap_err().to_string();
        assert!(
            e.contains("ext") && e.contains("broken") && e.contains('3'),
            "{e}"
        );
    }

    #[test]
    fn a_command_that_copies_a_flo_is_read_back() {
        // The command ignores the frames and writes a known field.
        let dir = TempDir::new().unwrap();
        let known = dir.0.join("known.flo");
        flo::write_flo(&known, &FlowField::uniform(4, 3, 1.5, -2.0)).unwrap();
        let m = ExternalFlow::new(
            "ext",
            &format!("cp {} {{out}} # {{prev}} {{next}}", shell_quote(&known)),
        );
        let img = GrayImage::new(4, 3);
        let flow = m.compute(&img, &img).unwrap();
        assert_eq!(flow.get(3, 2), Some((1.5, -2.0)));
        let e = m
            .compute(&GrayImage::new(5, 3), &GrayImage::new(5, 3))
            .unwrap_err()
            .to_string();
        assert!(e.contains("4x3"), "{e}");
    }
}
