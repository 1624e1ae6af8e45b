//! Scenario descriptions: everything a generator needs to render one sequence, as a
//! serde/TOML struct.
//!
//! A scenario file is a flat TOML table (plus a few sub-tables). Fields the file leaves out
//! take the defaults of its `scene` ([`Scenario::for_scene`]): a forest flight defaults to the
//! speed paper's 100 m, 25 m/s, 30 Hz, a wall to the TTC paper's approach from 2 m. Unknown
//! keys are errors that name the key.
//!
//! Altitude convention: `altitude_m` is the reference altitude an estimator is told and the
//! true altitude is `altitude_m + altitude_error_m`.

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::DatasetError;

/// The kinds of scene the generators render.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "kebab-case")]
pub enum SceneKind {
    /// Downward camera over a forest canopy (rich texture).
    Forest,
    /// Downward camera over a city block (moderate texture).
    City,
    /// Downward camera over water with sun glints (poor texture).
    Water,
    /// Forward camera approaching a fronto-parallel textured wall.
    Wall,
    /// The wall with a nearly uniform painted surface.
    WallPainted,
    /// Forward camera approaching one trunk straight ahead, far trees behind.
    Pole,
    /// The pole painted nearly uniform.
    PolePainted,
    /// Forward camera through a Poisson-disc forest of trunks.
    Trees,
    /// The frontal-obstacle paper's straight course with 8 obstacles.
    Course,
}

impl SceneKind {
    /// Every scene, in listing order.
    pub const ALL: [SceneKind; 9] = [
        Self::Forest,
        Self::City,
        Self::Water,
        Self::Wall,
        Self::WallPainted,
        Self::Pole,
        Self::PolePainted,
        Self::Trees,
        Self::Course,
    ];

    /// The name used on the command line and in files.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Forest => "forest",
            Self::City => "city",
            Self::Water => "water",
            Self::Wall => "wall",
            Self::WallPainted => "wall-painted",
            Self::Pole => "pole",
            Self::PolePainted => "pole-painted",
            Self::Trees => "trees",
            Self::Course => "course",
        }
    }

    /// Whether the scene is seen by the downward camera over a ground plane.
    #[must_use]
    pub fn is_ground(self) -> bool {
        matches!(self, Self::Forest | Self::City | Self::Water)
    }
}

impl fmt::Display for SceneKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SceneKind {
    type Err = DatasetError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            let names: Vec<_> = Self::ALL.iter().map(|k| k.name()).collect();
            DatasetError::invalid(
                "scene",
                format!("unknown scene `{s}` (known: {})", names.join(", ")),
            )
        })
    }
}

/// Flapping vibration: sinusoidal pitch and heave added to the motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vibration {
    /// Flapping frequency, Hz (19 for the TTC paper's FWMAV).
    pub frequency_hz: f64,
    /// Pitch amplitude, degrees.
    pub pitch_amplitude_deg: f64,
    /// Heave (vertical) amplitude, metres.
    pub heave_amplitude_m: f64,
}

impl Default for Vibration {
    fn default() -> Self {
        Self {
            frequency_hz: 19.0,
            pitch_amplitude_deg: 0.0,
            heave_amplitude_m: 0.0,
        }
    }
}

/// Layout of the `trees` scene.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TreeLayout {
    /// Trunks per 100 m^2.
    pub density_per_100m2: f64,
    /// Smallest trunk radius, metres.
    pub radius_min_m: f64,
    /// Largest trunk radius, metres.
    pub radius_max_m: f64,
    /// Half-width of the corridor kept free around the flight path, metres.
    pub corridor_m: f64,
}

impl Default for TreeLayout {
    fn default() -> Self {
        Self {
            density_per_100m2: 4.0,
            radius_min_m: 0.1,
            radius_max_m: 0.3,
            corridor_m: 0.0,
        }
    }
}

/// A user-placed obstacle in a frontal scene, in world NED (north ahead of the start).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "kebab-case")]
pub enum ObstacleSpec {
    /// A vertical cylinder standing on the ground.
    Cylinder {
        north_m: f64,
        east_m: f64,
        radius_m: f64,
        height_m: f64,
    },
    /// An axis-aligned box standing on the ground.
    Box {
        north_m: f64,
        east_m: f64,
        size_north_m: f64,
        size_east_m: f64,
        height_m: f64,
    },
}

/// One waypoint of a trajectory: a position in world NED reached at a time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    pub t_s: f64,
    pub north_m: f64,
    pub east_m: f64,
    pub down_m: f64,
}

/// A step of a velocity profile: body velocity held from `t_s` on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityStep {
    pub t_s: f64,
    pub speed_mps: f64,
    #[serde(default)]
    pub lateral_mps: f64,
    #[serde(default)]
    pub vertical_mps: f64,
}

/// Image degradations applied after rendering. They change the images, never the truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "kebab-case")]
pub enum Degradation {
    /// Gaussian read noise with standard deviation `sigma` in gray levels.
    Noise { sigma: f64 },
    /// Motion blur by temporal supersampling over `exposure_s` with `samples` sub-frames.
    MotionBlur {
        exposure_s: f64,
        #[serde(default = "default_blur_samples")]
        samples: usize,
    },
    /// JPEG compression at `quality` 1..=100.
    Jpeg { quality: u8 },
    /// Downscale by `factor` (> 1) then upscale back.
    LowRes { factor: f64 },
    /// Analog FPV link artefacts, as probabilities per frame.
    Fpv {
        #[serde(default)]
        tear_probability: f64,
        #[serde(default)]
        drop_probability: f64,
        #[serde(default)]
        freeze_probability: f64,
    },
    /// Brightness flicker (relative amplitude) and auto-exposure steps.
    Flicker {
        #[serde(default)]
        amplitude: f64,
        #[serde(default)]
        step_probability: f64,
        #[serde(default)]
        step_size: f64,
    },
    /// Radial vignetting: brightness falls by `strength` at the image corners.
    Vignetting { strength: f64 },
}

fn default_blur_samples() -> usize {
    8
}

impl Degradation {
    /// The names of every degradation kind.
    pub const KINDS: [&'static str; 7] = [
        "noise",
        "motion-blur",
        "jpeg",
        "low-res",
        "fpv",
        "flicker",
        "vignetting",
    ];

    /// The kind's name.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Noise { .. } => "noise",
            Self::MotionBlur { .. } => "motion-blur",
            Self::Jpeg { .. } => "jpeg",
            Self::LowRes { .. } => "low-res",
            Self::Fpv { .. } => "fpv",
            Self::Flicker { .. } => "flicker",
            Self::Vignetting { .. } => "vignetting",
        }
    }

    /// Checks the parameters; `field` names the degradation in the message.
    pub fn validate(&self, field: &str) -> Result<(), DatasetError> {
        let nonneg = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(DatasetError::invalid(
                    format!("{field}.{name}"),
                    format!("{v}: must be finite and >= 0"),
                ))
            }
        };
        let prob = |name: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(DatasetError::invalid(
                    format!("{field}.{name}"),
                    format!("{v}: a probability must lie in 0..=1"),
                ))
            }
        };
        match *self {
            Self::Noise { sigma } => nonneg("sigma", sigma),
            Self::MotionBlur { exposure_s, samples } => {
                nonneg("exposure_s", exposure_s)?;
                if samples == 0 || samples > 256 {
                    return Err(DatasetError::invalid(
                        format!("{field}.samples"),
                        format!("{samples}: must be 1..=256"),
                    ));
                }
                Ok(())
            }
            Self::Jpeg { quality } => {
                if (1..=100).contains(&quality) {
                    Ok(())
                } else {
                    Err(DatasetError::invalid(
                        format!("{field}.quality"),
                        format!("{quality}: JPEG quality must be 1..=100"),
                    ))
                }
            }
            Self::LowRes { factor } => {
                if (1.0..=64.0).contains(&factor) {
                    Ok(())
                } else {
                    Err(DatasetError::invalid(
                        format!("{field}.factor"),
                        format!("{factor}: must be 1..=64"),
                    ))
                }
            }
            Self::Fpv {
                tear_probability,
                drop_probability,
                freeze_probability,
            } => {
                prob("tear_probability", tear_probability)?;
                prob("drop_probability", drop_probability)?;
                prob("freeze_probability", freeze_probability)
            }
            Self::Flicker {
                amplitude,
                step_probability,
                step_size,
            } => {
                nonneg("amplitude", amplitude)?;
                prob("step_probability", step_probability)?;
                nonneg("step_size", step_size)
            }
            Self::Vignetting { strength } => {
                if (0.0..=1.0).contains(&strength) {
                    Ok(())
                } else {
                    Err(DatasetError::invalid(
                        format!("{field}.strength"),
                        format!("{strength}: must lie in 0..=1"),
                    ))
                }
            }
        }
    }
}

/// One scene, camera, motion and set of degradations: the input of a generator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Scenario id within its suite (empty for ad-hoc renders).
    #[serde(default)]
    pub id: String,
    pub scene: SceneKind,
    /// Seed of every random choice (textures, layouts, noise).
    pub seed: u64,
    /// Image width and height, pixels.
    pub width: usize,
    pub height: usize,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Frame rate, Hz.
    pub fps: f64,
    /// Number of frames (at least 2).
    pub frames: usize,
    /// Supersamples per pixel (a square number is laid out as a grid, others stratified).
    pub samples: usize,
    /// Reference altitude above the ground plane, metres (what an estimator is told).
    pub altitude_m: f64,
    /// True altitude minus the reference, metres.
    pub altitude_error_m: f64,
    /// Downward-camera tilt about body y, degrees; positive turns the axis forward.
    pub tilt_deg: f64,
    /// Body velocity (u, v, w) in FRD: forward, right, down, m/s.
    pub speed_mps: f64,
    pub lateral_mps: f64,
    pub vertical_mps: f64,
    /// Initial attitude, degrees (ZYX Euler, NED -> body).
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
    /// Body rates p, q, r, degrees per second.
    pub roll_rate_dps: f64,
    pub pitch_rate_dps: f64,
    pub yaw_rate_dps: f64,
    /// Frontal scenes: distance from the camera to the wall or first obstacle, metres.
    pub distance_m: f64,
    /// Frontal scenes: initial lateral offset of the camera (east), metres.
    pub lateral_offset_m: f64,
    /// Frontal scenes: camera height above the ground, metres.
    pub camera_height_m: f64,
    /// Flapping vibration.
    pub vibration: Vibration,
    /// `trees` layout.
    pub trees: TreeLayout,
    /// Extra obstacles placed by hand (frontal scenes).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<ObstacleSpec>,
    /// Optional waypoint trajectory (overrides the constant body velocity).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub waypoints: Vec<Waypoint>,
    /// Optional velocity profile (overrides the constant body velocity).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub velocity_profile: Vec<VelocityStep>,
    /// Degradations applied in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub degradations: Vec<Degradation>,
}

impl Default for Scenario {
    fn default() -> Self {
        Self::for_scene(SceneKind::Forest)
    }
}

impl Scenario {
    /// The defaults of a scene: the speed paper's flight for ground scenes (1280x720 at 30 Hz,
    /// 100 m, 25 m/s, 60 deg HFOV), the TTC paper's wall approach (640x480, 62 deg, 15 Hz,
    /// from 2 m), the frontal-obstacle paper's camera (320x240, 92 deg, 10 Hz, 1.2 m/s).
    #[must_use]
    pub fn for_scene(scene: SceneKind) -> Self {
        let base = Self {
            id: String::new(),
            scene,
            seed: 1,
            width: 1280,
            height: 720,
            hfov_deg: 60.0,
            fps: 30.0,
            frames: 30,
            samples: 4,
            altitude_m: 100.0,
            altitude_error_m: 0.0,
            tilt_deg: 0.0,
            speed_mps: 25.0,
            lateral_mps: 0.0,
            vertical_mps: 0.0,
            roll_deg: 0.0,
            pitch_deg: 0.0,
            yaw_deg: 0.0,
            roll_rate_dps: 0.0,
            pitch_rate_dps: 0.0,
            yaw_rate_dps: 0.0,
            distance_m: 2.0,
            lateral_offset_m: 0.0,
            camera_height_m: 1.0,
            vibration: Vibration::default(),
            trees: TreeLayout::default(),
            obstacles: Vec::new(),
            waypoints: Vec::new(),
            velocity_profile: Vec::new(),
            degradations: Vec::new(),
        };
        match scene {
            SceneKind::Forest | SceneKind::City | SceneKind::Water => base,
            SceneKind::Wall | SceneKind::WallPainted => Self {
                width: 640,
                height: 480,
                hfov_deg: 62.0,
                fps: 15.0,
                frames: 20,
                speed_mps: 0.5,
                distance_m: 2.0,
                ..base
            },
            SceneKind::Pole | SceneKind::PolePainted | SceneKind::Trees => Self {
                width: 320,
                height: 240,
                hfov_deg: 92.0,
                fps: 10.0,
                frames: 20,
                speed_mps: 1.2,
                distance_m: 3.0,
                ..base
            },
            SceneKind::Course => Self {
                width: 320,
                height: 240,
                hfov_deg: 92.0,
                fps: 10.0,
                frames: 250,
                speed_mps: 1.2,
                distance_m: 3.0,
                ..base
            },
        }
    }

    /// True altitude above the ground, metres.
    #[must_use]
    pub fn true_altitude_m(&self) -> f64 {
        self.altitude_m + self.altitude_error_m
    }

    /// Parses a scenario from TOML text; `origin` names the source in errors. Keys left out
    /// take the defaults of the file's `scene` (forest when absent).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, DatasetError> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| DatasetError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        Self::from_table(table, origin)
    }

    /// Builds a scenario from a TOML table laid over the scene's defaults.
    pub fn from_table(table: toml::Table, origin: &str) -> Result<Self, DatasetError> {
        let scene = match table.get("scene") {
            None => SceneKind::Forest,
            Some(toml::Value::String(s)) => s.parse::<SceneKind>().map_err(|e| DatasetError::Parse {
                path: origin.into(),
                message: e.to_string(),
            })?,
            Some(other) => {
                return Err(DatasetError::Parse {
                    path: origin.into(),
                    message: format!("scene: expected a string, found {}", other.type_str()),
                });
            }
        };
        let defaults = Self::for_scene(scene).to_table();
        let mut merged = defaults.clone();
        overlay(&mut merged, table.clone());
        let scenario: Scenario = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| DatasetError::Parse {
                path: origin.into(),
                message: culprit_message(&defaults, &table, e.message()),
            })?;
        scenario.validate().map_err(|e| DatasetError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        Ok(scenario)
    }

    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, DatasetError> {
        let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The scenario as a TOML table (every field present).
    ///
    /// # Panics
    /// Never in practice: every field of a scenario has a TOML form.
    #[must_use]
    pub fn to_table(&self) -> toml::Table {
        match toml::Value::try_from(self).expect("a scenario always serialises to TOML") {
            toml::Value::Table(t) => t,
            _ => unreachable!("a struct serialises to a table"),
        }
    }

    /// Checks the values that do not need the scene geometry; the generators check the rest
    /// (horizon in view, obstacles behind the camera). Errors name the field.
    pub fn validate(&self) -> Result<(), DatasetError> {
        let max = crate::MAX_IMAGE_SIDE;
        if self.width == 0 || self.width > max {
            return Err(DatasetError::invalid(
                "width",
                format!("{}: must be 1..={max}", self.width),
            ));
        }
        if self.height == 0 || self.height > max {
            return Err(DatasetError::invalid(
                "height",
                format!("{}: must be 1..={max}", self.height),
            ));
        }
        finite_in("hfov_deg", self.hfov_deg, 1.0, 170.0)?;
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(DatasetError::invalid("fps", format!("{}: must be > 0", self.fps)));
        }
        if self.frames < 2 {
            return Err(DatasetError::invalid(
                "frames",
                format!("{}: a sequence needs at least 2 frames", self.frames),
            ));
        }
        if self.samples == 0 || self.samples > 256 {
            return Err(DatasetError::invalid(
                "samples",
                format!("{}: must be 1..=256", self.samples),
            ));
        }
        for (name, v) in [
            ("altitude_error_m", self.altitude_error_m),
            ("speed_mps", self.speed_mps),
            ("lateral_mps", self.lateral_mps),
            ("vertical_mps", self.vertical_mps),
            ("roll_rate_dps", self.roll_rate_dps),
            ("pitch_rate_dps", self.pitch_rate_dps),
            ("yaw_rate_dps", self.yaw_rate_dps),
            ("lateral_offset_m", self.lateral_offset_m),
        ] {
            if !v.is_finite() {
                return Err(DatasetError::invalid(name, format!("{v}: must be finite")));
            }
        }
        finite_in("tilt_deg", self.tilt_deg, -89.0, 89.0)?;
        finite_in("roll_deg", self.roll_deg, -89.0, 89.0)?;
        finite_in("pitch_deg", self.pitch_deg, -89.0, 89.0)?;
        finite_in("yaw_deg", self.yaw_deg, -360.0, 360.0)?;
        if self.scene.is_ground() {
            if !(self.altitude_m.is_finite() && self.altitude_m > 0.0) {
                return Err(DatasetError::invalid(
                    "altitude_m",
                    format!("{}: must be > 0", self.altitude_m),
                ));
            }
            if self.true_altitude_m() <= 0.0 {
                return Err(DatasetError::invalid(
                    "altitude_error_m",
                    format!(
                        "{}: puts the true altitude at {} m, which must be > 0",
                        self.altitude_error_m,
                        self.true_altitude_m()
                    ),
                ));
            }
        } else {
            if !(self.distance_m.is_finite() && self.distance_m > 0.0) {
                return Err(DatasetError::invalid(
                    "distance_m",
                    format!("{}: must be > 0", self.distance_m),
                ));
            }
            if !(self.camera_height_m.is_finite() && self.camera_height_m > 0.0) {
                return Err(DatasetError::invalid(
                    "camera_height_m",
                    format!("{}: must be > 0", self.camera_height_m),
                ));
            }
        }
        let v = &self.vibration;
        for (name, value) in [
            ("vibration.frequency_hz", v.frequency_hz),
            ("vibration.pitch_amplitude_deg", v.pitch_amplitude_deg),
            ("vibration.heave_amplitude_m", v.heave_amplitude_m),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(DatasetError::invalid(
                    name,
                    format!("{value}: must be finite and >= 0"),
                ));
            }
        }
        let t = &self.trees;
        if !(t.density_per_100m2.is_finite() && t.density_per_100m2 >= 0.0 && t.density_per_100m2 <= 100.0) {
            return Err(DatasetError::invalid(
                "trees.density_per_100m2",
                format!("{}: must be 0..=100", t.density_per_100m2),
            ));
        }
        if !(t.radius_min_m > 0.0 && t.radius_max_m >= t.radius_min_m && t.radius_max_m.is_finite()) {
            return Err(DatasetError::invalid(
                "trees.radius_min_m",
                format!(
                    "{}..{}: radii must satisfy 0 < min <= max",
                    t.radius_min_m, t.radius_max_m
                ),
            ));
        }
        for (i, d) in self.degradations.iter().enumerate() {
            d.validate(&format!("degradations[{i}]"))?;
        }
        Ok(())
    }
}

fn finite_in(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), DatasetError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(DatasetError::invalid(
            field,
            format!("{v}: must lie in {lo}..={hi}"),
        ))
    }
}

/// Names the key behind a deserialisation error: serde's message for a wrong type does not
/// say which field it was, so each of the user's keys is tried alone over the defaults.
fn culprit_message(defaults: &toml::Table, user: &toml::Table, message: &str) -> String {
    for (key, value) in user {
        let mut single = defaults.clone();
        let mut one = toml::Table::new();
        one.insert(key.clone(), value.clone());
        overlay(&mut single, one);
        if toml::Value::Table(single).try_into::<Scenario>().is_err() {
            return format!("{key}: {message}");
        }
    }
    message.to_string()
}

/// Lays `top` over `base`: sub-tables merge key by key, everything else replaces.
pub fn overlay(base: &mut toml::Table, top: toml::Table) {
    for (key, value) in top {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => overlay(b, t),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_keys_override_scene_defaults() {
        let s = Scenario::from_toml_str(
            "scene = \"wall\"\ndistance_m = 3.5\n[vibration]\npitch_amplitude_deg = 2\n",
            "t",
        )
        .unwrap();
        assert_eq!(s.scene, SceneKind::Wall);
        assert_eq!(s.distance_m, 3.5);
        assert_eq!(s.width, 640);
        assert_eq!(s.vibration.pitch_amplitude_deg, 2.0);
        assert_eq!(s.vibration.frequency_hz, 19.0);
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_field() {
        let e = Scenario::from_toml_str("altitud_m = 3\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("s.toml") && e.contains("altitud_m"), "{e}");
        let e = Scenario::from_toml_str("altitude_m = -3\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("altitude_m"), "{e}");
        let e = Scenario::from_toml_str("frames = 1\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("frames"), "{e}");
        let e = Scenario::from_toml_str("seed = 2\naltitude_m = \"high\"\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("altitude_m: invalid type"), "{e}");
        let e = Scenario::from_toml_str("scene = \"moon\"\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("moon"), "{e}");
        let e = Scenario::from_toml_str("[[degradations]]\nkind = \"jpeg\"\nquality = 0\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("degradations[0].quality"), "{e}");
        let e = Scenario::from_toml_str("[[degradations]]\nkind = \"sepia\"\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sepia"), "{e}");
    }

    #[test]
    fn table_round_trip() {
        let mut s = Scenario::for_scene(SceneKind::Trees);
        s.degradations.push(Degradation::MotionBlur {
            exposure_s: 0.01,
            samples: 4,
        });
        s.obstacles.push(ObstacleSpec::Cylinder {
            north_m: 3.0,
            east_m: 0.0,
            radius_m: 0.2,
            height_m: 4.0,
        });
        let back = Scenario::from_table(s.to_table(), "t").unwrap();
        assert_eq!(back, s);
    }
}
