//! `uavflow list [suites|methods|pipelines|scenes]`.

use anyhow::Result;
use clap::{Args, ValueEnum};
use datasets::{Scenario, SceneKind};

use crate::Outcome;

/// What to list.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ListWhat {
    Scenes,
    Suites,
    Pipelines,
    Methods,
}

/// Flags of `uavflow list`.
#[derive(Args, Debug)]
pub struct ListArgs {
    /// What to list.
    #[arg(value_enum, default_value = "scenes")]
    pub what: ListWhat,
}

/// Runs `uavflow list`.
pub fn run(args: &ListArgs) -> Result<Outcome> {
    match args.what {
        ListWhat::Scenes => list_scenes(),
        ListWhat::Suites => list_suites()?,
        ListWhat::Pipelines => super::estimate::list_pipelines(),
        ListWhat::Methods => super::flow::list_methods(),
    }
    Ok(Outcome::Success)
}

fn list_suites() -> Result<()> {
    for (name, _) in datasets::suite::BUILTIN_SUITES {
        let suite = datasets::suite::Suite::resolve(name)?;
        let what = if suite.include.is_empty() {
            format!(
                "{} scenarios, {} methods",
                suite.expand(Default::default())?.len(),
                suite.methods.len()
            )
        } else {
            format!("includes {}", suite.include.join(", "))
        };
        let line = suite.description.split_whitespace().collect::<Vec<_>>().join(" ");
        println!("{name:<15} {what}\n                {line}");
    }
    Ok(())
}

fn list_scenes() {
    for kind in SceneKind::ALL {
        let d = Scenario::for_scene(kind);
        let camera = if kind.is_ground() { "downward" } else { "forward" };
        println!(
            "{:<13} {camera:<8} {}",
            kind.name(),
            generators::describe_scene(kind)
        );
        if kind.is_ground() {
            println!(
                "              defaults: --altitude {} --speed {} --tilt {} --fps {} --size {}x{} --hfov {}",
                d.altitude_m, d.speed_mps, d.tilt_deg, d.fps, d.width, d.height, d.hfov_deg
            );
        } else {
            println!(
                "              defaults: --distance {} --speed {} --fps {} --frames {} --size {}x{} --hfov {} --camera-height {}",
                d.distance_m, d.speed_mps, d.fps, d.frames, d.width, d.height, d.hfov_deg, d.camera_height_m
            );
            println!(
                "              motion:   --lateral-speed --lateral-offset --roll-rate --pitch-rate --yaw-rate \\"
            );
            println!(
                "                        --vibration-frequency (default {} Hz) --vibration-pitch --vibration-heave; \\",
                d.vibration.frequency_hz
            );
            println!(
                "                        scenario file: waypoints, velocity_profile, obstacles (cylinder/box)"
            );
        }
        match kind {
            SceneKind::Trees => println!(
                "              layout:   [trees] density_per_100m2 = {}, radius_min_m = {}, radius_max_m = {}, corridor_m = {}",
                d.trees.density_per_100m2, d.trees.radius_min_m, d.trees.radius_max_m, d.trees.corridor_m
            ),
            SceneKind::Course => println!(
                "              layout:   {} obstacles {} m wide, the first at --distance, 3-4 m apart, seeded by --seed",
                generators::frontal::layouts::COURSE_OBSTACLES,
                generators::frontal::layouts::COURSE_OBSTACLE_WIDTH_M
            ),
            _ => {}
        }
    }
    println!();
    println!("degradations (every scene; recorded in truth.json, never applied to the truth):");
    println!("  --exposure S [--exposure-samples N]   motion blur by temporal supersampling");
    println!("  --vignetting STRENGTH                 corners lose STRENGTH (0..=1)");
    println!("  --flicker AMP --exposure-step-prob P --exposure-step-size SIZE");
    println!("  --low-res FACTOR   --noise SIGMA   --jpeg Q (1..=100)");
    println!("  --fpv-tear P --fpv-drop P --fpv-freeze P");
    println!(
        "  --degrade 'kind=K,key=value,...'      kinds: {}",
        datasets::Degradation::KINDS.join(", ")
    );
}
