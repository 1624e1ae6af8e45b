//! Frontal scenes (walls, poles, trees, the obstacle course) seen from the forward camera.

use datasets::Scenario;

use crate::error::GenError;
use crate::scene::SceneSequence;

/// Builds a frontal sequence.
pub fn build(scenario: &Scenario) -> Result<SceneSequence, GenError> {
    Err(GenError::invalid(
        "scene",
        format!("{}: frontal scenes are not built yet", scenario.scene),
    ))
}
