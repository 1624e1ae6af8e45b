//! End-to-end tests of the `uavflow` binary.
mod frontal_cli;
mod render_cli;
mod runner_cli;
