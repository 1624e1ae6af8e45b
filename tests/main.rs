//! End-to-end tests of the `uavflow` binary.
mod estimate_cli;
mod flow_cli;
mod frontal_cli;
mod render_cli;
mod report_cli;
mod runner_cli;
