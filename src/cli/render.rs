//! `uavflow render`: a scene to `frame_0000.png`, `flow_0000.flo` and `truth.json`.

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow};
use clap::Args;
use datasets::{DatasetError, Degradation, Scenario, SceneKind};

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
    /// Frontal scenes: sideways body speed, m/s (positive right).
    #[arg(long, allow_hyphen_values = true)]
    pub lateral_speed: Option<f64>,
    /// Frontal scenes: initial sideways offset of the camera (east), metres.
    #[arg(long, allow_hyphen_values = true)]
    pub lateral_offset: Option<f64>,
    /// Frontal scenes: camera height above the ground, metres.
    #[arg(long, allow_hyphen_values = true)]
    pub camera_height: Option<f64>,
    /// Body roll rate, degrees per second.
    #[arg(long, allow_hyphen_values = true)]
    pub roll_rate: Option<f64>,
    /// Body pitch rate, degrees per second.
    #[arg(long, allow_hyphen_values = true)]
    pub pitch_rate: Option<f64>,
    /// Body yaw rate, degrees per second.
    #[arg(long, allow_hyphen_values = true)]
    pub yaw_rate: Option<f64>,
    /// Flapping vibration frequency, Hz (19 for the TTC paper's FWMAV).
    #[arg(long, allow_hyphen_values = true)]
    pub vibration_frequency: Option<f64>,
    /// Flapping vibration pitch amplitude, degrees.
    #[arg(long, allow_hyphen_values = true)]
    pub vibration_pitch: Option<f64>,
    /// Flapping vibration heave amplitude, metres.
    #[arg(long, allow_hyphen_values = true)]
    pub vibration_heave: Option<f64>,
    /// Degradation: motion blur over an exposure of S seconds (temporal supersampling).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub exposure: Option<f64>,
    /// Sub-frames of the motion blur (default 8).
    #[arg(long, value_name = "N", allow_hyphen_values = true)]
    pub exposure_samples: Option<i64>,
    /// Degradation: radial vignetting, brightness loss at the corners (0..=1).
    #[arg(long, value_name = "STRENGTH", allow_hyphen_values = true)]
    pub vignetting: Option<f64>,
    /// Degradation: brightness flicker, relative amplitude.
    #[arg(long, value_name = "AMP", allow_hyphen_values = true)]
    pub flicker: Option<f64>,
    /// Degradation: probability per frame of an auto-exposure step.
    #[arg(long, value_name = "P", allow_hyphen_values = true)]
    pub exposure_step_prob: Option<f64>,
    /// Relative size of an auto-exposure step (default 0.1).
    #[arg(long, value_name = "SIZE", allow_hyphen_values = true)]
    pub exposure_step_size: Option<f64>,
    /// Degradation: downscale by FACTOR then upscale back.
    #[arg(long, value_name = "FACTOR", allow_hyphen_values = true)]
    pub low_res: Option<f64>,
    /// Degradation: Gaussian read noise, SIGMA gray levels.
    #[arg(long, value_name = "SIGMA", allow_hyphen_values = true)]
    pub noise: Option<f64>,
    /// Degradation: JPEG compression at quality Q (1..=100).
    #[arg(long, value_name = "Q", allow_hyphen_values = true)]
    pub jpeg: Option<i64>,
    /// Degradation: analog FPV line tearing, probability per frame.
    #[arg(long, value_name = "P", allow_hyphen_values = true)]
    pub fpv_tear: Option<f64>,
    /// Degradation: analog FPV dropped frames, probability per frame.
    #[arg(long, value_name = "P", allow_hyphen_values = true)]
    pub fpv_drop: Option<f64>,
    /// Degradation: analog FPV frozen frames, probability per frame.
    #[arg(long, value_name = "P", allow_hyphen_values = true)]
    pub fpv_freeze: Option<f64>,
    /// Degradation in generic form, 'kind=K,key=value,...' (kinds: noise, motion-blur, jpeg,
    /// low-res, fpv, flicker, vignetting; keys as in scenario files). Repeatable; applied after
    /// the scenario file's and the flags' degradations, in the order given.
    #[arg(long, value_name = "SPEC")]
    pub degrade: Vec<String>,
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
        "lateral_mps" => "--lateral-speed",
        "lateral_offset_m" => "--lateral-offset",
        "camera_height_m" => "--camera-height",
        "roll_rate_dps" => "--roll-rate",
        "pitch_rate_dps" => "--pitch-rate",
        "yaw_rate_dps" => "--yaw-rate",
        "vibration.frequency_hz" => "--vibration-frequency",
        "vibration.pitch_amplitude_deg" => "--vibration-pitch",
        "vibration.heave_amplitude_m" => "--vibration-heave",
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
    // Keys whose value comes from the file and not from a flag: errors in them name --scenario.
    let mut from_file: std::collections::BTreeSet<String> = table.keys().cloned().collect();
    if let Some(scene) = &args.scene {
        let kind: SceneKind = scene.parse().map_err(|e: DatasetError| anyhow!("--{e}"))?;
        table.insert("scene".into(), toml::Value::String(kind.name().into()));
        from_file.remove("scene");
    }
    let mut set = |key: &str, v: toml::Value| {
        from_file.remove(key);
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
    set_frontal_flags(args, &mut table)?;
    let origin = args
        .scenario
        .as_ref()
        .map_or_else(|| "render flags".to_string(), |p| p.display().to_string());
    Scenario::from_table(table, &origin).map_err(|e| explain(e, &from_file))
}

/// Sets the frontal-motion fields and appends the degradations the flags ask for: those of
/// the scenario file first, then the flags in capture order (exposure, vignetting, flicker,
/// low resolution, noise, JPEG, FPV link), then each `--degrade` in the order given.
fn set_frontal_flags(args: &RenderArgs, table: &mut toml::Table) -> Result<()> {
    for (key, value) in [
        ("lateral_mps", args.lateral_speed),
        ("lateral_offset_m", args.lateral_offset),
        ("camera_height_m", args.camera_height),
        ("roll_rate_dps", args.roll_rate),
        ("pitch_rate_dps", args.pitch_rate),
        ("yaw_rate_dps", args.yaw_rate),
    ] {
        if let Some(v) = value {
            table.insert(key.into(), toml::Value::Float(v));
        }
    }
    for (key, value) in [
        ("frequency_hz", args.vibration_frequency),
        ("pitch_amplitude_deg", args.vibration_pitch),
        ("heave_amplitude_m", args.vibration_heave),
    ] {
        if let Some(v) = value {
            let entry = table
                .entry("vibration")
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            match entry {
                toml::Value::Table(t) => {
                    t.insert(key.into(), toml::Value::Float(v));
                }
                _ => return Err(anyhow!("--scenario: vibration: expected a table")),
            }
        }
    }
    let nonneg = |flag: &str, v: f64| -> Result<f64> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(anyhow!("{flag}: {v}: must be finite and >= 0"))
        }
    };
    let mut added: Vec<Degradation> = Vec::new();
    if let Some(e) = args.exposure {
        let samples = match args.exposure_samples {
            Some(n) if (1..=256).contains(&n) => n as usize,
            Some(n) => return Err(anyhow!("--exposure-samples: {n}: must be 1..=256")),
            None => 8,
        };
        added.push(Degradation::MotionBlur {
            exposure_s: nonneg("--exposure", e)?,
            samples,
        });
    } else if args.exposure_samples.is_some() {
        return Err(anyhow!("--exposure-samples: needs --exposure"));
    }
    if let Some(v) = args.vignetting {
        added.push(Degradation::Vignetting {
            strength: nonneg("--vignetting", v)?,
        });
    }
    if args.flicker.is_some() || args.exposure_step_prob.is_some() || args.exposure_step_size.is_some() {
        added.push(Degradation::Flicker {
            amplitude: nonneg("--flicker", args.flicker.unwrap_or(0.0))?,
            step_probability: nonneg("--exposure-step-prob", args.exposure_step_prob.unwrap_or(0.0))?,
            step_size: nonneg("--exposure-step-size", args.exposure_step_size.unwrap_or(0.1))?,
        });
    }
    if let Some(v) = args.low_res {
        added.push(Degradation::LowRes {
            factor: nonneg("--low-res", v)?,
        });
    }
    if let Some(v) = args.noise {
        added.push(Degradation::Noise {
            sigma: nonneg("--noise", v)?,
        });
    }
    if let Some(q) = args.jpeg {
        if !(1..=100).contains(&q) {
            return Err(anyhow!("--jpeg: {q}: JPEG quality must be 1..=100"));
        }
        added.push(Degradation::Jpeg { quality: q as u8 });
    }
    if args.fpv_tear.is_some() || args.fpv_drop.is_some() || args.fpv_freeze.is_some() {
        added.push(Degradation::Fpv {
            tear_probability: nonneg("--fpv-tear", args.fpv_tear.unwrap_or(0.0))?,
            drop_probability: nonneg("--fpv-drop", args.fpv_drop.unwrap_or(0.0))?,
            freeze_probability: nonneg("--fpv-freeze", args.fpv_freeze.unwrap_or(0.0))?,
        });
    }
    for spec in &args.degrade {
        added.push(parse_degradation(spec)?);
    }
    for (i, d) in added.iter().enumerate() {
        d.validate(&format!("degradation {}", i + 1))
            .map_err(|e| anyhow!("{}: {e}", degradation_flag(d)))?;
    }
    if added.is_empty() {
        return Ok(());
    }
    let list = table
        .entry("degradations")
        .or_insert_with(|| toml::Value::Array(Vec::new()));
    let toml::Value::Array(list) = list else {
        return Err(anyhow!("--scenario: degradations: expected an array of tables"));
    };
    for d in added {
        list.push(toml::Value::try_from(&d).map_err(|e| anyhow!("degradation {d:?}: {e}"))?);
    }
    Ok(())
}

/// The flag that makes a degradation of this kind, for messages.
fn degradation_flag(d: &Degradation) -> &'static str {
    match d {
        Degradation::Noise { .. } => "--noise",
        Degradation::MotionBlur { .. } => "--exposure",
        Degradation::Jpeg { .. } => "--jpeg",
        Degradation::LowRes { .. } => "--low-res",
        Degradation::Fpv { .. } => "--fpv-*",
        Degradation::Flicker { .. } => "--flicker",
        Degradation::Vignetting { .. } => "--vignetting",
    }
}

/// Parses `kind=K,key=value,...` into a degradation; values are integers, floats or booleans.
pub fn parse_degradation(spec: &str) -> Result<Degradation> {
    let mut table = toml::Table::new();
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (key, value) = part
            .split_once('=')
            .ok_or_else(|| anyhow!("--degrade: `{part}` in `{spec}` is not key=value"))?;
        let (key, value) = (key.trim(), value.trim());
        let value = if key == "kind" {
            toml::Value::String(value.to_string())
        } else if let Ok(i) = value.parse::<i64>() {
            toml::Value::Integer(i)
        } else if let Ok(f) = value.parse::<f64>() {
            toml::Value::Float(f)
        } else if let Ok(b) = value.parse::<bool>() {
            toml::Value::Boolean(b)
        } else {
            return Err(anyhow!("--degrade: {key}: `{value}` is not a number"));
        };
        table.insert(key.to_string(), value);
    }
    match table.get("kind") {
        Some(toml::Value::String(kind)) if !Degradation::KINDS.contains(&kind.as_str()) => {
            return Err(anyhow!(
                "--degrade: unknown degradation `{kind}` (known: {})",
                Degradation::KINDS.join(", ")
            ));
        }
        None => return Err(anyhow!("--degrade: `{spec}` has no kind=...")),
        _ => {}
    }
    toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| anyhow!("--degrade: `{spec}`: {}", e.message()))
}

/// Rewrites a field error into one naming the flag, when a flag set that field.
fn explain(e: DatasetError, from_file: &std::collections::BTreeSet<String>) -> anyhow::Error {
    let text = e.to_string();
    let field = match &e {
        DatasetError::InvalidParameter { field, .. } => Some(field.clone()),
        DatasetError::Parse { message, .. } => message.split(':').next().map(str::to_string),
        _ => None,
    };
    let top_key = field.as_deref().map(|f| f.split(['.', '[']).next().unwrap_or(f));
    if top_key.is_some_and(|k| from_file.contains(k)) || (field.is_none() && !from_file.is_empty()) {
        return anyhow!("--scenario: {text}");
    }
    match field.as_deref().and_then(flag_of) {
        Some(flag) => anyhow!("{flag}: {text}"),
        None if !from_file.is_empty() => anyhow!("--scenario: {text}"),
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
