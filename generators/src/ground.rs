//! Ground-plane scenes (forest, city, water) seen from the downward camera.

use datasets::Scenario;

use crate::error::GenError;
use crate::scene::SceneSequence;

/// Builds a ground-plane sequence.
pub fn build(scenario: &Scenario) -> Result<SceneSequence, GenError> {
    Err(GenError::invalid(
        "scene",
        format!("{}: ground scenes are not built yet", scenario.scene),
    ))
}
