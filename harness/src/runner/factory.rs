//! Where the runner gets its sequences and methods: the generators and the two registries, or
//! (in tests) doubles that stand in for them.

use datasets::{Scenario, Sequence};

use crate::error::MethodError;
use crate::flow::FlowMethod;
use crate::params::ParamMap;
use crate::pipelines::Pipeline;

/// Builds what one scenario needs.
pub trait MethodFactory: Sync {
    /// The streamed sequence a scenario describes.
    fn sequence(&self, scenario: &Scenario) -> Result<Box<dyn Sequence>, String>;
    /// A pipeline by registry name.
    fn pipeline(&self, name: &str, params: &ParamMap) -> Result<Box<dyn Pipeline>, MethodError>;
    /// A flow method by registry name.
    fn flow(&self, name: &str, params: &ParamMap) -> Result<FlowMethod, MethodError>;
}

/// The real thing: `generators::build_sequence`, the flow registry and the pipeline registry.
#[derive(Clone, Copy, Debug, Default)]
pub struct Registries;

impl MethodFactory for Registries {
    fn sequence(&self, scenario: &Scenario) -> Result<Box<dyn Sequence>, String> {
        generators::build_sequence(scenario)
            .map(|s| Box::new(s) as Box<dyn Sequence>)
            .map_err(|e| e.to_string())
    }

    fn pipeline(&self, name: &str, params: &ParamMap) -> Result<Box<dyn Pipeline>, MethodError> {
        crate::pipelines::build_pipeline(name, params)
    }

    fn flow(&self, name: &str, params: &ParamMap) -> Result<FlowMethod, MethodError> {
        crate::flow::registry::build_flow(name, params)
    }
}
