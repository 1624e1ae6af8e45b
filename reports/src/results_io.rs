//! Results rows to polars DataFrames to CSV and Parquet, and back.
//!
//! [`write_results`] writes a suite's output directory:
//! `frames.{parquet,csv}`, `summary.{parquet,csv}`, `scenarios.csv` and `timings.csv`, with
//! the columns of [`harness::results`] in field order. Rows are written in the order given
//! (the runner sorts them), floats in the shortest form that reads back to the same `f64`,
//! missing values as empty cells, and Parquet uncompressed with one row group per file and no
//! timestamps, so the same rows give the same bytes. Each file is written to a temporary name
//! and renamed, so a reader never sees half a file.
//!
//! [`read_results`] reads the CSVs back (Parquet is read when a CSV is absent); a file that
//! does not parse, lacks a column or holds a wrong type is an error naming the file.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use harness::results::{FrameRow, RunResults, ScenarioRow, SummaryRow, TimingRow};
use polars::prelude::*;

use crate::error::ReportError;

/// The kind of one column, for the schema used when reading.
#[derive(Clone, Copy)]
enum Kind {
    Str,
    U64,
    U32,
    F64,
}

impl Kind {
    fn dtype(self) -> DataType {
        match self {
            Kind::Str => DataType::String,
            Kind::U64 => DataType::UInt64,
            Kind::U32 => DataType::UInt32,
            Kind::F64 => DataType::Float64,
        }
    }
}

const FRAME_COLUMNS: [(&str, Kind); 9] = [
    ("suite", Kind::Str),
    ("scenario", Kind::Str),
    ("method", Kind::Str),
    ("frame", Kind::U64),
    ("t_s", Kind::F64),
    ("quantity", Kind::Str),
    ("estimate", Kind::F64),
    ("truth", Kind::F64),
    ("note", Kind::Str),
];

const SUMMARY_COLUMNS: [(&str, Kind); 11] = [
    ("suite", Kind::Str),
    ("scenario", Kind::Str),
    ("scene", Kind::Str),
    ("method", Kind::Str),
    ("metric", Kind::Str),
    ("version", Kind::U32),
    ("aggregation", Kind::Str),
    ("value", Kind::F64),
    ("count", Kind::U64),
    ("status", Kind::Str),
    ("message", Kind::Str),
];

const SCENARIO_COLUMNS: [(&str, Kind); 16] = [
    ("suite", Kind::Str),
    ("scenario", Kind::Str),
    ("scene", Kind::Str),
    ("seed", Kind::U64),
    ("width", Kind::U64),
    ("height", Kind::U64),
    ("fps", Kind::F64),
    ("frames", Kind::U64),
    ("hfov_deg", Kind::F64),
    ("altitude_m", Kind::F64),
    ("altitude_error_m", Kind::F64),
    ("tilt_deg", Kind::F64),
    ("speed_mps", Kind::F64),
    ("distance_m", Kind::F64),
    ("sweep", Kind::Str),
    ("spec_hash", Kind::Str),
];

const TIMING_COLUMNS: [(&str, Kind); 7] = [
    ("suite", Kind::Str),
    ("scenario", Kind::Str),
    ("method", Kind::Str),
    ("frames", Kind::U64),
    ("median_ms", Kind::F64),
    ("total_ms", Kind::F64),
    ("threads", Kind::U64),
];

fn schema(columns: &[(&str, Kind)]) -> Schema {
    columns
        .iter()
        .map(|(name, kind)| Field::new((*name).into(), kind.dtype()))
        .collect()
}

fn str_col<T>(name: &str, rows: &[T], get: impl Fn(&T) -> &str) -> Column {
    Column::new(name.into(), rows.iter().map(get).collect::<Vec<&str>>())
}

fn u64_col<T>(name: &str, rows: &[T], get: impl Fn(&T) -> u64) -> Column {
    Column::new(name.into(), rows.iter().map(get).collect::<Vec<u64>>())
}

fn f64_col<T>(name: &str, rows: &[T], get: impl Fn(&T) -> f64) -> Column {
    Column::new(name.into(), rows.iter().map(get).collect::<Vec<f64>>())
}

fn opt_col<T>(name: &str, rows: &[T], get: impl Fn(&T) -> Option<f64>) -> Column {
    Column::new(name.into(), rows.iter().map(get).collect::<Vec<Option<f64>>>())
}

fn frame(table: &str, height: usize, columns: Vec<Column>) -> Result<DataFrame, ReportError> {
    DataFrame::new(height, columns).map_err(|e| ReportError::table(table, e))
}

/// The `frames` rows as a DataFrame (columns in [`FrameRow`] field order).
pub fn frames_dataframe(rows: &[FrameRow]) -> Result<DataFrame, ReportError> {
    frame(
        "frames",
        rows.len(),
        vec![
            str_col("suite", rows, |r| &r.suite),
            str_col("scenario", rows, |r| &r.scenario),
            str_col("method", rows, |r| &r.method),
            u64_col("frame", rows, |r| r.frame),
            f64_col("t_s", rows, |r| r.t_s),
            str_col("quantity", rows, |r| &r.quantity),
            opt_col("estimate", rows, |r| r.estimate),
            opt_col("truth", rows, |r| r.truth),
            str_col("note", rows, |r| &r.note),
        ],
    )
}

/// The `summary` rows as a DataFrame (columns in [`SummaryRow`] field order).
pub fn summary_dataframe(rows: &[SummaryRow]) -> Result<DataFrame, ReportError> {
    frame(
        "summary",
        rows.len(),
        vec![
            str_col("suite", rows, |r| &r.suite),
            str_col("scenario", rows, |r| &r.scenario),
            str_col("scene", rows, |r| &r.scene),
            str_col("method", rows, |r| &r.method),
            str_col("metric", rows, |r| &r.metric),
            Column::new(
                "version".into(),
                rows.iter().map(|r| r.version).collect::<Vec<u32>>(),
            ),
            str_col("aggregation", rows, |r| &r.aggregation),
            opt_col("value", rows, |r| r.value),
            u64_col("count", rows, |r| r.count),
            str_col("status", rows, |r| &r.status),
            str_col("message", rows, |r| &r.message),
        ],
    )
}

/// The `scenarios` rows as a DataFrame (columns in [`ScenarioRow`] field order).
pub fn scenarios_dataframe(rows: &[ScenarioRow]) -> Result<DataFrame, ReportError> {
    frame(
        "scenarios",
        rows.len(),
        vec![
            str_col("suite", rows, |r| &r.suite),
            str_col("scenario", rows, |r| &r.scenario),
            str_col("scene", rows, |r| &r.scene),
            u64_col("seed", rows, |r| r.seed),
            u64_col("width", rows, |r| r.width),
            u64_col("height", rows, |r| r.height),
            f64_col("fps", rows, |r| r.fps),
            u64_col("frames", rows, |r| r.frames),
            f64_col("hfov_deg", rows, |r| r.hfov_deg),
            f64_col("altitude_m", rows, |r| r.altitude_m),
            f64_col("altitude_error_m", rows, |r| r.altitude_error_m),
            f64_col("tilt_deg", rows, |r| r.tilt_deg),
            f64_col("speed_mps", rows, |r| r.speed_mps),
            f64_col("distance_m", rows, |r| r.distance_m),
            str_col("sweep", rows, |r| &r.sweep),
            str_col("spec_hash", rows, |r| &r.spec_hash),
        ],
    )
}

/// The `timings` rows as a DataFrame (columns in [`TimingRow`] field order).
pub fn timings_dataframe(rows: &[TimingRow]) -> Result<DataFrame, ReportError> {
    frame(
        "timings",
        rows.len(),
        vec![
            str_col("suite", rows, |r| &r.suite),
            str_col("scenario", rows, |r| &r.scenario),
            str_col("method", rows, |r| &r.method),
            u64_col("frames", rows, |r| r.frames),
            f64_col("median_ms", rows, |r| r.median_ms),
            f64_col("total_ms", rows, |r| r.total_ms),
            u64_col("threads", rows, |r| r.threads),
        ],
    )
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    fs::write(&tmp, bytes).map_err(|e| ReportError::io(&tmp, e))?;
    fs::rename(&tmp, path).map_err(|e| ReportError::io(path, e))
}

/// The CSV bytes of a DataFrame: header, comma separated, `\n` line ends, quotes only where
/// needed, shortest round-trip floats.
pub fn csv_bytes(df: &mut DataFrame, name: &str) -> Result<Vec<u8>, ReportError> {
    let mut out = Vec::new();
    CsvWriter::new(&mut out)
        .include_header(true)
        .with_separator(b',')
        .n_threads(1)
        .finish(df)
        .map_err(|e| ReportError::table(name, e))?;
    Ok(out)
}

/// The Parquet bytes of a DataFrame: uncompressed, one row group, written on one thread.
pub fn parquet_bytes(df: &mut DataFrame, name: &str) -> Result<Vec<u8>, ReportError> {
    let mut out = Vec::new();
    ParquetWriter::new(&mut out)
        .with_compression(ParquetCompression::Uncompressed)
        .with_row_group_size(Some(df.height().max(1)))
        .set_parallel(false)
        .finish(df)
        .map_err(|e| ReportError::table(name, e))?;
    Ok(out)
}

/// Writes a DataFrame as `DIR/NAME.csv` (and `DIR/NAME.parquet` when `parquet`).
pub fn write_dataframe(dir: &Path, name: &str, df: &mut DataFrame, parquet: bool) -> Result<(), ReportError> {
    let csv = csv_bytes(df, name)?;
    write_atomic(&dir.join(format!("{name}.csv")), &csv)?;
    if parquet {
        let pq = parquet_bytes(df, name)?;
        write_atomic(&dir.join(format!("{name}.parquet")), &pq)?;
    }
    Ok(())
}

/// Writes a suite's results to `dir` (created if needed): `frames.{parquet,csv}`,
/// `summary.{parquet,csv}`, `scenarios.csv` and `timings.csv`. Rows keep the order given.
pub fn write_results(dir: &Path, results: &RunResults) -> Result<(), ReportError> {
    fs::create_dir_all(dir).map_err(|e| ReportError::io(dir, e))?;
    write_dataframe(dir, "frames", &mut frames_dataframe(&results.frames)?, true)?;
    write_dataframe(dir, "summary", &mut summary_dataframe(&results.summary)?, true)?;
    write_dataframe(
        dir,
        "scenarios",
        &mut scenarios_dataframe(&results.scenarios)?,
        false,
    )?;
    write_dataframe(dir, "timings", &mut timings_dataframe(&results.timings)?, false)?;
    Ok(())
}

/// Reads a CSV with the given columns, checking the header names and order.
fn read_csv(path: &Path, columns: &[(&str, Kind)]) -> Result<DataFrame, ReportError> {
    let text = fs::read(path).map_err(|e| ReportError::io(path, e))?;
    let header_end = text.iter().position(|&b| b == b'\n').unwrap_or(text.len());
    let header = String::from_utf8_lossy(&text[..header_end]);
    let header = header.trim_end_matches('\r');
    let expected: Vec<&str> = columns.iter().map(|(n, _)| *n).collect();
    if header.split(',').collect::<Vec<_>>() != expected {
        return Err(ReportError::corrupt(
            path,
            format!("header is `{header}`, expected `{}`", expected.join(",")),
        ));
    }
    CsvReadOptions::default()
        .with_has_header(true)
        .with_schema(Some(Arc::new(schema(columns))))
        .with_n_threads(Some(1))
        .into_reader_with_file_handle(std::io::Cursor::new(text))
        .finish()
        .map_err(|e| ReportError::corrupt(path, e))
}

fn read_parquet(path: &Path, columns: &[(&str, Kind)]) -> Result<DataFrame, ReportError> {
    let file = fs::File::open(path).map_err(|e| ReportError::io(path, e))?;
    let df = ParquetReader::new(file)
        .finish()
        .map_err(|e| ReportError::corrupt(path, e))?;
    let names: Vec<&str> = df.get_column_names().iter().map(|n| n.as_str()).collect();
    let expected: Vec<&str> = columns.iter().map(|(n, _)| *n).collect();
    if names != expected {
        return Err(ReportError::corrupt(
            path,
            format!(
                "columns are `{}`, expected `{}`",
                names.join(","),
                expected.join(",")
            ),
        ));
    }
    Ok(df)
}

/// Reads `DIR/NAME.csv`, or `DIR/NAME.parquet` when the CSV is absent and `parquet` allows it.
/// `None` when neither exists and the table is optional.
fn read_table(
    dir: &Path,
    name: &str,
    columns: &[(&str, Kind)],
    required: bool,
) -> Result<Option<(PathBuf, DataFrame)>, ReportError> {
    let csv = dir.join(format!("{name}.csv"));
    if csv.exists() {
        return Ok(Some((csv.clone(), read_csv(&csv, columns)?)));
    }
    let pq = dir.join(format!("{name}.parquet"));
    if pq.exists() {
        return Ok(Some((pq.clone(), read_parquet(&pq, columns)?)));
    }
    if required {
        Err(ReportError::NoResults {
            path: dir.to_path_buf(),
            message: format!("no {name}.csv or {name}.parquet"),
        })
    } else {
        Ok(None)
    }
}

/// Typed access to the columns of one read table, with errors naming the file and column.
struct Cols<'a> {
    path: &'a Path,
    df: &'a DataFrame,
}

impl Cols<'_> {
    fn series(&self, name: &str) -> Result<&Series, ReportError> {
        self.df
            .column(name)
            .map(|c| c.as_materialized_series())
            .map_err(|e| ReportError::corrupt(self.path, e))
    }

    fn bad(&self, name: &str, message: impl std::fmt::Display) -> ReportError {
        ReportError::BadField {
            path: self.path.to_path_buf(),
            field: name.to_string(),
            message: message.to_string(),
        }
    }

    /// Strings; a missing cell reads as the empty string.
    fn strings(&self, name: &str) -> Result<Vec<String>, ReportError> {
        let s = self.series(name)?;
        let ca = s.str().map_err(|e| self.bad(name, e))?;
        Ok(ca.iter().map(|v| v.unwrap_or("").to_string()).collect())
    }

    fn u64s(&self, name: &str) -> Result<Vec<u64>, ReportError> {
        let s = self
            .series(name)?
            .cast(&DataType::UInt64)
            .map_err(|e| self.bad(name, e))?;
        let ca = s.u64().map_err(|e| self.bad(name, e))?;
        ca.iter()
            .enumerate()
            .map(|(i, v)| v.ok_or_else(|| self.bad(name, format!("row {}: empty or not a count", i + 1))))
            .collect()
    }

    fn opt_f64s(&self, name: &str) -> Result<Vec<Option<f64>>, ReportError> {
        let s = self
            .series(name)?
            .cast(&DataType::Float64)
            .map_err(|e| self.bad(name, e))?;
        let ca = s.f64().map_err(|e| self.bad(name, e))?;
        Ok(ca.iter().collect())
    }

    fn f64s(&self, name: &str) -> Result<Vec<f64>, ReportError> {
        self.opt_f64s(name)?
            .into_iter()
            .enumerate()
            .map(|(i, v)| {
                v.ok_or_else(|| self.bad(name, format!("row {}: empty, a number is required", i + 1)))
            })
            .collect()
    }
}

fn frames_from(path: &Path, df: &DataFrame) -> Result<Vec<FrameRow>, ReportError> {
    let c = Cols { path, df };
    let (suite, scenario, method) = (c.strings("suite")?, c.strings("scenario")?, c.strings("method")?);
    let (frame, t_s, quantity) = (c.u64s("frame")?, c.f64s("t_s")?, c.strings("quantity")?);
    let (estimate, truth, note) = (c.opt_f64s("estimate")?, c.opt_f64s("truth")?, c.strings("note")?);
    Ok((0..df.height())
        .map(|i| FrameRow {
            suite: suite[i].clone(),
            scenario: scenario[i].clone(),
            method: method[i].clone(),
            frame: frame[i],
            t_s: t_s[i],
            quantity: quantity[i].clone(),
            estimate: estimate[i],
            truth: truth[i],
            note: note[i].clone(),
        })
        .collect())
}

fn summary_from(path: &Path, df: &DataFrame) -> Result<Vec<SummaryRow>, ReportError> {
    let c = Cols { path, df };
    let (suite, scenario, scene) = (c.strings("suite")?, c.strings("scenario")?, c.strings("scene")?);
    let (method, metric, version) = (c.strings("method")?, c.strings("metric")?, c.u64s("version")?);
    let (aggregation, value, count) = (c.strings("aggregation")?, c.opt_f64s("value")?, c.u64s("count")?);
    let (status, message) = (c.strings("status")?, c.strings("message")?);
    (0..df.height())
        .map(|i| {
            Ok(SummaryRow {
                suite: suite[i].clone(),
                scenario: scenario[i].clone(),
                scene: scene[i].clone(),
                method: method[i].clone(),
                metric: metric[i].clone(),
                version: u32::try_from(version[i])
                    .map_err(|_| c.bad("version", format!("row {}: too large", i + 1)))?,
                aggregation: aggregation[i].clone(),
                value: value[i],
                count: count[i],
                status: status[i].clone(),
                message: message[i].clone(),
            })
        })
        .collect()
}

fn scenarios_from(path: &Path, df: &DataFrame) -> Result<Vec<ScenarioRow>, ReportError> {
    let c = Cols { path, df };
    let (suite, scenario, scene) = (c.strings("suite")?, c.strings("scenario")?, c.strings("scene")?);
    let (seed, width, height) = (c.u64s("seed")?, c.u64s("width")?, c.u64s("height")?);
    let (fps, frames, hfov) = (c.f64s("fps")?, c.u64s("frames")?, c.f64s("hfov_deg")?);
    let (alt, alt_err, tilt) = (
        c.f64s("altitude_m")?,
        c.f64s("altitude_error_m")?,
        c.f64s("tilt_deg")?,
    );
    let (speed, distance) = (c.f64s("speed_mps")?, c.f64s("distance_m")?);
    let (sweep, spec_hash) = (c.strings("sweep")?, c.strings("spec_hash")?);
    Ok((0..df.height())
        .map(|i| ScenarioRow {
            suite: suite[i].clone(),
            scenario: scenario[i].clone(),
            scene: scene[i].clone(),
            seed: seed[i],
            width: width[i],
            height: height[i],
            fps: fps[i],
            frames: frames[i],
            hfov_deg: hfov[i],
            altitude_m: alt[i],
            altitude_error_m: alt_err[i],
            tilt_deg: tilt[i],
            speed_mps: speed[i],
            distance_m: distance[i],
            sweep: sweep[i].clone(),
            spec_hash: spec_hash[i].clone(),
        })
        .collect())
}

fn timings_from(path: &Path, df: &DataFrame) -> Result<Vec<TimingRow>, ReportError> {
    let c = Cols { path, df };
    let (suite, scenario, method) = (c.strings("suite")?, c.strings("scenario")?, c.strings("method")?);
    let (frames, median_ms, total_ms) = (c.u64s("frames")?, c.f64s("median_ms")?, c.f64s("total_ms")?);
    let threads = c.u64s("threads")?;
    Ok((0..df.height())
        .map(|i| TimingRow {
            suite: suite[i].clone(),
            scenario: scenario[i].clone(),
            method: method[i].clone(),
            frames: frames[i],
            median_ms: median_ms[i],
            total_ms: total_ms[i],
            threads: threads[i],
        })
        .collect())
}

/// Reads a suite's results back from `dir`. `summary` is required; `frames`, `scenarios`
/// and `timings` are empty when their files are absent. A file that does not parse is an
/// error naming it. The suite name is taken from the rows (else the directory name).
pub fn read_results(dir: &Path) -> Result<RunResults, ReportError> {
    let (spath, sdf) = read_table(dir, "summary", &SUMMARY_COLUMNS, true)?.expect("required table");
    let summary = summary_from(&spath, &sdf)?;
    let frames = match read_table(dir, "frames", &FRAME_COLUMNS, false)? {
        Some((p, df)) => frames_from(&p, &df)?,
        None => Vec::new(),
    };
    let scenarios = match read_table(dir, "scenarios", &SCENARIO_COLUMNS, false)? {
        Some((p, df)) => scenarios_from(&p, &df)?,
        None => Vec::new(),
    };
    let timings = match read_table(dir, "timings", &TIMING_COLUMNS, false)? {
        Some((p, df)) => timings_from(&p, &df)?,
        None => Vec::new(),
    };
    let suite = summary
        .first()
        .map(|r| r.suite.clone())
        .or_else(|| scenarios.first().map(|r| r.suite.clone()))
        .unwrap_or_else(|| {
            dir.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        });
    Ok(RunResults {
        suite,
        frames,
        summary,
        scenarios,
        timings,
    })
}

/// Whether `dir` holds a suite's results (a `summary.csv` or `summary.parquet`).
#[must_use]
pub fn is_suite_dir(dir: &Path) -> bool {
    dir.join("summary.csv").is_file() || dir.join("summary.parquet").is_file()
}
