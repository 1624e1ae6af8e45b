//! The flow-method registry: every method by name, with its parameters and their defaults, so
//! suites, the CLI (`uavflow flow`, `uavflow list methods`) and users' code build methods the
//! same way.
//!
//! Each method module exposes `spec() -> MethodSpec` (its name, kind, parameters with their
//! defaults and aliases) and `build(&ParamMap) -> Result<FlowMethod, MethodError>`, which reads
//! the parameters with [`crate::params::ParamReader`], so unknown names, wrong types and
//! out-of-range values are errors naming the parameter. The registry is the list of those pairs.

use crate::error::MethodError;
use crate::flow::{DenseFlow, FlowMethod, SparseFlow};
use crate::params::{ParamMap, suggest};

/// One parameter of a method, as listed by `uavflow list methods`.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    /// The canonical name (OpenCV's where there is one).
    pub name: &'static str,
    /// The default value, as it would be typed after `--param name=`.
    pub default: String,
    /// What it means, and where the default comes from.
    pub help: &'static str,
}

impl ParamSpec {
    /// A parameter with a default printed by `Display`.
    #[must_use]
    pub fn new(name: &'static str, default: impl std::fmt::Display, help: &'static str) -> Self {
        Self {
            name,
            default: default.to_string(),
            help,
        }
    }
}

/// Whether a method gives a dense field or tracks points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MethodKind {
    Dense,
    Sparse,
}

impl MethodKind {
    /// `dense` or `sparse`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Dense => "dense",
            Self::Sparse => "sparse",
        }
    }
}

/// A method's registry entry.
#[derive(Clone, Debug)]
pub struct MethodSpec {
    /// The registry name (`farneback`, ...).
    pub name: &'static str,
    pub kind: MethodKind,
    /// One line on what it is.
    pub summary: &'static str,
    pub params: Vec<ParamSpec>,
    /// (alias, canonical name) pairs accepted as well, e.g. MATLAB's names.
    pub aliases: Vec<(&'static str, &'static str)>,
}

/// A registry entry: the spec and the builder of one method.
struct Entry {
    spec: fn() -> MethodSpec,
    build: fn(&ParamMap) -> Result<FlowMethod, MethodError>,
}

/// The registered methods, in listing order.
fn entries() -> Vec<Entry> {
    vec![
        Entry {
            spec: super::farneback::spec,
            build: super::farneback::build,
        },
        Entry {
            spec: super::horn_schunck::spec,
            build: super::horn_schunck::build,
        },
        Entry {
            spec: super::horn_schunck::pyramidal_spec,
            build: super::horn_schunck::build_pyramidal,
        },
        Entry {
            spec: super::block_matching::spec,
            build: super::block_matching::build,
        },
        // Lucas-Kanade and DIS (owned by their engineer) are registered here, one `Entry` each:
        Entry {
            spec: super::lucas_kanade::spec,
            build: super::lucas_kanade::build,
        },
        Entry {
            spec: super::dis::spec,
            build: super::dis::build,
        },
    ]
}

/// Every registered method's spec, in listing order.
#[must_use]
pub fn flow_method_specs() -> Vec<MethodSpec> {
    entries().iter().map(|e| (e.spec)()).collect()
}

/// The spec of the method called `name`, if any.
#[must_use]
pub fn flow_method_spec(name: &str) -> Option<MethodSpec> {
    flow_method_specs().into_iter().find(|s| s.name == name)
}

/// Builds the method called `name` with `params` (missing ones take their defaults).
pub fn build_flow(name: &str, params: &ParamMap) -> Result<FlowMethod, MethodError> {
    let entries = entries();
    for e in &entries {
        if (e.spec)().name == name {
            return (e.build)(params);
        }
    }
    let names: Vec<&str> = entries.iter().map(|e| (e.spec)().name).collect();
    Err(MethodError::UnknownMethod {
        kind: "flow method",
        name: name.to_string(),
        suggestion: suggest(name, &names),
    })
}

/// Builds a dense method; a sparse one is an error naming it.
pub fn build_dense(name: &str, params: &ParamMap) -> Result<Box<dyn DenseFlow>, MethodError> {
    match build_flow(name, params)? {
        FlowMethod::Dense(m) => Ok(m),
        FlowMethod::Sparse(_) => Err(MethodError::BadInput {
            method: name.to_string(),
            reason: "is a sparse method; a dense one is needed here".into(),
        }),
    }
}

/// Builds a sparse method; a dense one is an error naming it.
pub fn build_sparse(name: &str, params: &ParamMap) -> Result<Box<dyn SparseFlow>, MethodError> {
    match build_flow(name, params)? {
        FlowMethod::Sparse(m) => Ok(m),
        FlowMethod::Dense(_) => Err(MethodError::BadInput {
            method: name.to_string(),
            reason: "is a dense method; a sparse one is needed here".into(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::parse_key_values;

    #[test]
    fn every_listed_method_builds_with_its_defaults_and_reports_them() {
        for spec in flow_method_specs() {
            let m = build_flow(spec.name, &ParamMap::new()).unwrap();
            assert_eq!(m.name(), spec.name);
            let used = m.params();
            for p in &spec.params {
                let v = used
                    .get(p.name)
                    .unwrap_or_else(|| panic!("{} lacks {}", spec.name, p.name));
                // Equal as text, or as numbers (an f32 parameter widened to f64 prints longer).
                let same = v.to_string() == p.default
                    || matches!((v.to_string().parse::<f64>(), p.default.parse::<f64>()),
                        (Ok(a), Ok(b)) if (a - b).abs() <= 1e-6 * b.abs().max(1.0));
                assert!(same, "{}.{}: {v} vs {}", spec.name, p.name, p.default);
            }
            // Building from the listed defaults gives the same parameters back.
            let typed: Vec<String> = spec
                .params
                .iter()
                .map(|p| format!("{}={}", p.name, p.default))
                .collect();
            let again = build_flow(spec.name, &parse_key_values(&typed).unwrap()).unwrap();
            assert_eq!(again.params(), used, "{}", spec.name);
        }
    }

    #[test]
    fn every_dense_method_computes_into_a_reused_field_as_afresh() {
        use datasets::{FlowField, GrayImage};
        let (w, h) = (96usize, 72usize);
        let a = GrayImage::from_fn(w, h, |x, y| {
            (128.0 + 50.0 * ((x as f32) * 0.3).sin() * ((y as f32) * 0.23).cos()) as u8
        });
        let b = GrayImage::from_fn(w, h, |x, y| a.get((x + 1).min(w - 1), (y + 2).min(h - 1)));
        for spec in flow_method_specs()
            .into_iter()
            .filter(|s| s.kind == MethodKind::Dense)
        {
            let m = build_dense(spec.name, &ParamMap::new()).unwrap();
            let want = m.compute(&a, &b).unwrap();
            // Same size holding other vectors, larger, smaller, empty.
            for mut out in [
                FlowField::uniform(w, h, 3.0, -3.0),
                FlowField::uniform(w + 7, h + 1, 1.0, 1.0),
                FlowField::uniform(5, 4, 1.0, 1.0),
                FlowField::new(0, 0),
            ] {
                m.compute_into(&a, &b, &mut out).unwrap();
                assert!(out == want, "{}: compute_into differs from compute", spec.name);
            }
        }
    }

    #[test]
    fn unknown_method_suggests_a_near_miss() {
        let e = build_flow("farnback", &ParamMap::new())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("farnback") && e.contains("`farneback`"), "{e}");
    }

    #[test]
    fn unknown_parameter_is_named() {
        let map = parse_key_values(&["levles=2".into()]).unwrap();
        let e = build_flow("farneback", &map).err().unwrap().to_string();
        assert!(e.contains("levles") && e.contains("levels"), "{e}");
    }
}
