//! `uavflow list [suites|methods|pipelines|scenes]`.

use anyhow::Result;
use clap::{Args, ValueEnum};
use datasets::{Scenario, SceneKind};

use crate::Outcome;

/// What to list.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ListWhat {
    Scenes,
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
    }
    Ok(Outcome::Success)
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
                "              defaults: --distance {} --speed {} --fps {} --size {}x{} --hfov {}",
                d.distance_m, d.speed_mps, d.fps, d.width, d.height, d.hfov_deg
            );
        }
    }
}
