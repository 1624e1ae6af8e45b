//! `uavflow render`: a scene to `frame_0000.png`, `flow_0000.flo` and `truth.json`.

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow};
use clap::Args;
use datasets::{DatasetError, Scenario, SceneKind};

use crate::Outcome;

/// Flags of `uavflow render`. Flags override the scenario file, which overrides the scene's
/// defaults.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Scene kind (see `uavflow list scenes`).
    #[arg(long)]
    pub scene: Option<String>,
    /// Reference altitude above the ground, metres (ground scenes).
    #[arg(long, allow_hyphen_values = true)]
    pub altitude: Option<f64>,
    /// True altitude minus the reference, metres.
    #[arg(long, allow_hyphen_values = true)]
    pub altitude_error: Option<f64>,
    /// Forward body speed, m/s.
    #[arg(long, allow_hyphen_values = true)]
    pub speed: Option<f64>,
    /// Downward-camera tilt about body y, degrees (positive: axis forward).
    #[arg(long, allow_hyphen_values = true)]
    pub tilt: Option<f64>,
    /// Distance to the wall or first obstacle, metres (frontal scenes).
    #[arg(long, allow_hyphen_values = true)]
    pub distance: Option<f64>,
    /// Frame rate, Hz.
    #[arg(long, allow_hyphen_values = true)]
    pub fps: Option<f64>,
    /// Number of frames.
    #[arg(long, allow_hyphen_values = true)]
    pub frames: Option<i64>,
    /// Image size WxH.
    #[arg(long)]
    pub size: Option<String>,
    /// Horizontal field of view, degrees.
    #[arg(long, allow_hyphen_values = true)]
    pub hfov: Option<f64>,
    /// Seed of every random choice.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Supersamples per pixel.
    #[arg(long, allow_hyphen_values = true)]
    pub samples: Option<i64>,
    /// Scenario file (TOML); flags override its values.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
}

/// Maps a scenario field to the flag that sets it, for error messages.
fn flag_of(field: &str) -> Option<&'static str> {
    Some(match field {
        "scene" => "--scene",
        "altitude_m" => "--altitude",
        "altitude_error_m" => "--altitude-error",
        "speed_mps" => "--speed",
        "tilt_deg" => "--tilt",
        "distance_m" => "--distance",
        "fps" => "--fps",
        "frames" => "--frames",
        "width" | "height" => "--size",
        "hfov_deg" => "--hfov",
        "samples" => "--samples",
        _ => return None,
    })
}

/// Parses `WxH`.
pub fn parse_size(text: &str) -> Result<(usize, usize)> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| anyhow!("--size: `{text}` is not WxH"))?;
    let w: usize = w
        .trim()
        .parse()
        .map_err(|_| anyhow!("--size: `{text}` is not WxH"))?;
    let h: usize = h
        .trim()
        .parse()
        .map_err(|_| anyhow!("--size: `{text}` is not WxH"))?;
    let max = datasets::MAX_IMAGE_SIDE;
    if w == 0 || h == 0 || w > max || h > max {
        return Err(anyhow!("--size: {w}x{h}: each side must be 1..={max}"));
    }
    Ok((w, h))
}

/// Builds the scenario the flags describe.
pub fn scenario_from_args(args: &RenderArgs) -> Result<Scenario> {
    let mut table = match &args.scenario {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("--scenario: cannot read {}", path.display()))?;
            text.parse::<toml::Table>()
                .map_err(|e| anyhow!("--scenario: {}: {e}", path.display()))?
        }
        None => toml::Table::new(),
    };
    if let Some(scene) = &args.scene {
        let kind: SceneKind = scene.parse().map_err(|e: DatasetError| anyhow!("--{e}"))?;
        table.insert("scene".into(), toml::Value::String(kind.name().into()));
    }
    let mut set = |key: &str, v: toml::Value| {
        table.insert(key.into(), v);
    };
    let float = toml::Value::Float;
    if let Some(v) = args.altitude {
        set("altitude_m", float(v));
    }
    if let Some(v) = args.altitude_error {
        set("altitude_error_m", float(v));
    }
    if let Some(v) = args.speed {
        set("speed_mps", float(v));
    }
    if let Some(v) = args.tilt {
        set("tilt_deg", float(v));
    }
    if let Some(v) = args.distance {
        set("distance_m", float(v));
    }
    if let Some(v) = args.fps {
        set("fps", float(v));
    }
    if let Some(v) = args.hfov {
        set("hfov_deg", float(v));
    }
    if let Some(v) = args.frames {
        if v < 2 {
            return Err(anyhow!("--frames: {v}: a sequence needs at least 2 frames"));
        }
        set("frames", toml::Value::Integer(v));
    }
    if let Some(v) = args.samples {
        if v < 1 {
            return Err(anyhow!("--samples: {v}: must be at least 1"));
        }
        set("samples", toml::Value::Integer(v));
    }
    if let Some(v) = args.seed {
        set("seed", toml::Value::Integer(v as i64));
    }
    if let Some(size) = &args.size {
        let (w, h) = parse_size(size)?;
        set("width", toml::Value::Integer(w as i64));
        set("height", toml::Value::Integer(h as i64));
    }
    let origin = args
        .scenario
        .as_ref()
        .map_or_else(|| "render flags".to_string(), |p| p.display().to_string());
    Scenario::from_table(table, &origin).map_err(|e| explain(e, args))
}

/// Rewrites a field error into one naming the flag, when a flag set that field.
fn explain(e: DatasetError, args: &RenderArgs) -> anyhow::Error {
    let text = e.to_string();
    let field = match &e {
        DatasetError::InvalidParameter { field, .. } => Some(field.clone()),
        DatasetError::Parse { message, .. } => message.split(':').next().map(str::to_string),
        _ => None,
    };
    match field.as_deref().and_then(flag_of) {
        Some(flag) => anyhow!("{flag}: {text}"),
        None if args.scenario.is_some() => anyhow!("--scenario: {text}"),
        None => anyhow!("{text}"),
    }
}

/// Runs `uavflow render`.
pub fn run(args: &RenderArgs) -> Result<Outcome> {
    let scenario = scenario_from_args(args)?;
    let mut sequence = generators::build_sequence(&scenario).map_err(|e| {
        let field = match &e {
            generators::GenError::InvalidParameter { field, .. } => Some(field.clone()),
            _ => None,
        };
        match field.as_deref().and_then(flag_of) {
            Some(flag) => anyhow!("{flag}: {e}"),
            None => anyhow!("{e}"),
        }
    })?;
    let n = datasets::seqdir::write_sequence(&args.out, &mut sequence, Some(scenario.clone()))?;
    eprintln!(
        "uavflow: rendered {n} frames of `{}` to {}",
        scenario.scene,
        args.out.display()
    );
    Ok(Outcome::Success)
}
