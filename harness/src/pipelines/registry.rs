//! The pipeline registry: every seed pipeline by name with its output columns and parameters
//! (defaults and help), so suites, `uavflow estimate` and `uavflow list pipelines` build
//! pipelines the same way. Parameters are read with [`crate::params::ParamReader`]: unknown
//! names, wrong types and out-of-range values are errors naming the parameter.

use super::{ParamSpec, Pipeline};
use crate::error::MethodError;
use crate::params::{ParamMap, suggest};

/// A pipeline's registry entry, as `uavflow list pipelines` prints it.
#[derive(Clone, Debug)]
pub struct PipelineSpec {
    /// The registry name (`ttc-foe`, ...).
    pub name: &'static str,
    /// One line on what it is.
    pub summary: &'static str,
    /// Numeric output columns after `frame,t_s`, in order.
    pub columns: Vec<&'static str>,
    /// Text output columns (e.g. `side`), written after the numeric ones.
    pub labels: Vec<&'static str>,
    pub params: Vec<ParamSpec>,
}

/// Every registered pipeline's spec, in listing order.
#[must_use]
pub fn pipeline_specs() -> Vec<PipelineSpec> {
    let mut specs = super::ttc_foe::specs();
    specs.push(super::divergence::spec());
    specs.extend(super::scale_expansion::specs());
    specs.extend(super::speed::specs());
    specs.push(super::geometric::spec());
    specs
}

/// The spec of the pipeline called `name`, if any.
#[must_use]
pub fn pipeline_spec(name: &str) -> Option<PipelineSpec> {
    pipeline_specs().into_iter().find(|s| s.name == name)
}

/// Builds the pipeline called `name` with `params` (missing ones take their defaults).
pub fn build_pipeline(name: &str, params: &ParamMap) -> Result<Box<dyn Pipeline>, MethodError> {
    match name {
        "ttc-foe" => super::ttc_foe::build("ttc-foe", params),
        "ttc-foe-robust" => super::ttc_foe::build("ttc-foe-robust", params),
        "ttc-foe-mean" => super::ttc_foe::build("ttc-foe-mean", params),
        "ttc-divergence" => super::divergence::build(params),
        "scale-expansion" => super::scale_expansion::build("scale-expansion", params),
        "scale-expansion-ratio" => super::scale_expansion::build("scale-expansion-ratio", params),
        "speed-median" => super::speed::build("speed-median", params),
        "speed-mean" => super::speed::build("speed-mean", params),
        "speed-geometric" => super::geometric::build(params),
        _ => {
            let names: Vec<&str> = pipeline_specs().iter().map(|s| s.name).collect();
            Err(MethodError::UnknownMethod {
                kind: "pipeline",
                name: name.to_string(),
                suggestion: suggest(name, &names),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::parse_key_values;

    /// Options that make every pipeline buildable without the flow methods other engineers
    /// may still be adding (the truth flow needs no method).
    fn truth_flow() -> ParamMap {
        parse_key_values(&["flow=truth".into()]).unwrap()
    }

    #[test]
    fn every_listed_pipeline_builds_and_reports_its_listed_params_and_columns() {
        for spec in pipeline_specs() {
            let params = if spec.params.iter().any(|p| p.name == "flow") {
                truth_flow()
            } else {
                ParamMap::new()
            };
            let p = build_pipeline(spec.name, &params).unwrap_or_else(|e| panic!("{}: {e}", spec.name));
            assert_eq!(p.name(), spec.name);
            assert_eq!(p.columns(), spec.columns, "{}", spec.name);
            let used = p.params();
            for ps in &spec.params {
                let v = used
                    .get(ps.name)
                    .unwrap_or_else(|| panic!("{} lacks {}", spec.name, ps.name));
                if ps.name != "flow" {
                    assert_eq!(v.to_string(), ps.default, "{}.{}", spec.name, ps.name);
                }
            }
            assert_eq!(used.len(), spec.params.len(), "{}: {used:?}", spec.name);
        }
    }

    #[test]
    fn unknown_pipeline_suggests_a_near_miss() {
        let e = build_pipeline("ttc-fo", &ParamMap::new())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("ttc-fo") && e.contains("`ttc-foe`"), "{e}");
    }

    #[test]
    fn unknown_and_out_of_range_parameters_are_named() {
        let e = build_pipeline("ttc-foe", &parse_key_values(&["filter_m=3".into()]).unwrap())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("filter_m") && e.contains("filter_n"), "{e}");
        let e = build_pipeline(
            "speed-median",
            &parse_key_values(&["altitude_m=-5".into()]).unwrap(),
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("altitude_m"), "{e}");
        let e = build_pipeline(
            "scale-expansion",
            &parse_key_values(&["n_skip=0".into()]).unwrap(),
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("n_skip"), "{e}");
    }
}
