//! One module per subcommand.

pub mod estimate;
pub mod flow;
pub mod list;
pub mod merge;
pub mod regress;
pub mod render;
pub mod report;
pub mod run;
