//! Method and pipeline parameters: a name -> value map read from `--param KEY=VALUE`, from
//! suite files, or from code, and a reader that turns it into a typed parameter struct with
//! errors that name the parameter (and suggest a near-miss name).

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::error::MethodError;

/// One parameter value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ParamValue {
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    /// A nested method with its own parameters, e.g. `flow = { method = "farneback", levels = 3 }`.
    Table(BTreeMap<String, ParamValue>),
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Bool(b) => write!(f, "{b}"),
            Self::Int(i) => write!(f, "{i}"),
            Self::Float(x) => write!(f, "{x}"),
            Self::Str(s) => f.write_str(s),
            Self::Table(t) => {
                f.write_str("{")?;
                for (i, (k, v)) in t.iter().enumerate() {
                    if i > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "{k}={v}")?;
                }
                f.write_str("}")
            }
        }
    }
}

impl ParamValue {
    /// Parses a command-line value: `true`/`false`, an integer, a float, else a string.
    #[must_use]
    pub fn parse_cli(text: &str) -> Self {
        if let Ok(b) = text.parse::<bool>() {
            Self::Bool(b)
        } else if let Ok(i) = text.parse::<i64>() {
            Self::Int(i)
        } else if let Ok(x) = text.parse::<f64>() {
            Self::Float(x)
        } else {
            Self::Str(text.to_string())
        }
    }

    /// Converts a TOML value; arrays and dates are not parameters.
    pub fn from_toml(value: &toml::Value, name: &str) -> Result<Self, MethodError> {
        Ok(match value {
            toml::Value::Boolean(b) => Self::Bool(*b),
            toml::Value::Integer(i) => Self::Int(*i),
            toml::Value::Float(x) => Self::Float(*x),
            toml::Value::String(s) => Self::Str(s.clone()),
            toml::Value::Table(t) => {
                let mut map = BTreeMap::new();
                for (k, v) in t {
                    map.insert(k.clone(), Self::from_toml(v, &format!("{name}.{k}"))?);
                }
                Self::Table(map)
            }
            other => {
                return Err(MethodError::BadParameter {
                    method: String::new(),
                    name: name.to_string(),
                    reason: format!("a {} is not a parameter value", other.type_str()),
                });
            }
        })
    }
}

/// Parameters by name.
pub type ParamMap = BTreeMap<String, ParamValue>;

/// Parses `KEY=VALUE` strings into a map; a repeated key is an error. Keys may be dotted
/// (`flow.levels=4`) to reach a nested method's parameters.
pub fn parse_key_values(items: &[String]) -> Result<ParamMap, MethodError> {
    let mut map = ParamMap::new();
    for item in items {
        let Some((key, value)) = item.split_once('=') else {
            return Err(MethodError::BadParameter {
                method: String::new(),
                name: item.clone(),
                reason: "expected KEY=VALUE".into(),
            });
        };
        let key = key.trim();
        if key.is_empty() {
            return Err(MethodError::BadParameter {
                method: String::new(),
                name: item.clone(),
                reason: "empty parameter name".into(),
            });
        }
        insert_dotted(&mut map, key, ParamValue::parse_cli(value.trim()))?;
    }
    Ok(map)
}

fn insert_dotted(map: &mut ParamMap, key: &str, value: ParamValue) -> Result<(), MethodError> {
    match key.split_once('.') {
        None => {
            if map.insert(key.to_string(), value).is_some() {
                return Err(MethodError::BadParameter {
                    method: String::new(),
                    name: key.to_string(),
                    reason: "given twice".into(),
                });
            }
            Ok(())
        }
        Some((head, rest)) => {
            let entry = map
                .entry(head.to_string())
                .or_insert_with(|| ParamValue::Table(ParamMap::new()));
            match entry {
                ParamValue::Table(t) => insert_dotted(t, rest, value),
                // `flow=lucas-kanade flow.win_size=15`: the bare value names the method.
                ParamValue::Str(name) => {
                    let mut t = ParamMap::new();
                    t.insert("method".into(), ParamValue::Str(name.clone()));
                    insert_dotted(&mut t, rest, value)?;
                    *entry = ParamValue::Table(t);
                    Ok(())
                }
                _ => Err(MethodError::BadParameter {
                    method: String::new(),
                    name: head.to_string(),
                    reason: "is not a table of parameters".into(),
                }),
            }
        }
    }
}

/// Reads typed values out of a [`ParamMap`], tracking which keys were used so that
/// [`ParamReader::finish`] can reject unknown ones (with a suggestion).
pub struct ParamReader<'a> {
    method: &'a str,
    map: &'a ParamMap,
    known: Vec<&'static str>,
    aliases: Vec<(&'static str, &'static str)>,
}

impl<'a> ParamReader<'a> {
    /// A reader for `method`'s parameters.
    #[must_use]
    pub fn new(method: &'a str, map: &'a ParamMap) -> Self {
        Self {
            method,
            map,
            known: Vec::new(),
            aliases: Vec::new(),
        }
    }

    /// Declares `alias` as another name of `name` (e.g. MATLAB's `NumPyramidLevels`). Call
    /// before reading `name`.
    pub fn alias(&mut self, alias: &'static str, name: &'static str) -> &mut Self {
        self.aliases.push((alias, name));
        self
    }

    fn lookup(&mut self, name: &'static str) -> Result<Option<(&'static str, &'a ParamValue)>, MethodError> {
        self.known.push(name);
        let mut found: Option<(&'static str, &'a ParamValue)> = self.map.get(name).map(|v| (name, v));
        for &(alias, target) in &self.aliases {
            if target == name {
                self.known.push(alias);
                if let Some(v) = self.map.get(alias) {
                    if found.is_some() {
                        return Err(
                            self.bad(name, format!("given both as `{name}` and as its alias `{alias}`"))
                        );
                    }
                    found = Some((alias, v));
                }
            }
        }
        Ok(found)
    }

    fn bad(&self, name: &str, reason: impl Into<String>) -> MethodError {
        MethodError::BadParameter {
            method: self.method.to_string(),
            name: name.to_string(),
            reason: reason.into(),
        }
    }

    /// A float in `range` (inclusive), or `default`.
    pub fn float(
        &mut self,
        name: &'static str,
        default: f64,
        range: std::ops::RangeInclusive<f64>,
    ) -> Result<f64, MethodError> {
        let v = match self.lookup(name)? {
            None => return Ok(default),
            Some((_, ParamValue::Float(x))) => *x,
            Some((_, ParamValue::Int(i))) => *i as f64,
            Some((used, other)) => return Err(self.bad(used, format!("expected a number, found `{other}`"))),
        };
        if !v.is_finite() || !range.contains(&v) {
            return Err(self.bad(
                name,
                format!("{v} is outside {}..={}", range.start(), range.end()),
            ));
        }
        Ok(v)
    }

    /// An integer in `range` (inclusive), or `default`.
    pub fn int(
        &mut self,
        name: &'static str,
        default: i64,
        range: std::ops::RangeInclusive<i64>,
    ) -> Result<i64, MethodError> {
        let v = match self.lookup(name)? {
            None => return Ok(default),
            Some((_, ParamValue::Int(i))) => *i,
            Some((_, ParamValue::Float(x))) if x.fract() == 0.0 && x.abs() < 9e15 => *x as i64,
            Some((used, other)) => {
                return Err(self.bad(used, format!("expected an integer, found `{other}`")));
            }
        };
        if !range.contains(&v) {
            return Err(self.bad(
                name,
                format!("{v} is outside {}..={}", range.start(), range.end()),
            ));
        }
        Ok(v)
    }

    /// A non-negative integer in `range`, or `default`.
    pub fn usize(
        &mut self,
        name: &'static str,
        default: usize,
        range: std::ops::RangeInclusive<usize>,
    ) -> Result<usize, MethodError> {
        let v = self.int(name, default as i64, *range.start() as i64..=*range.end() as i64)?;
        Ok(v as usize)
    }

    /// A boolean, or `default`.
    pub fn bool(&mut self, name: &'static str, default: bool) -> Result<bool, MethodError> {
        match self.lookup(name)? {
            None => Ok(default),
            Some((_, ParamValue::Bool(b))) => Ok(*b),
            Some((_, ParamValue::Int(0))) => Ok(false),
            Some((_, ParamValue::Int(1))) => Ok(true),
            Some((used, other)) => Err(self.bad(used, format!("expected true or false, found `{other}`"))),
        }
    }

    /// One of `choices`, or `default`.
    pub fn choice(
        &mut self,
        name: &'static str,
        default: &'static str,
        choices: &[&'static str],
    ) -> Result<&'static str, MethodError> {
        match self.lookup(name)? {
            None => Ok(default),
            Some((used, ParamValue::Str(s))) => choices
                .iter()
                .copied()
                .find(|c| c == s)
                .ok_or_else(|| self.bad(used, format!("`{s}` is not one of {}", choices.join(", ")))),
            Some((used, other)) => Err(self.bad(
                used,
                format!("expected one of {}, found `{other}`", choices.join(", ")),
            )),
        }
    }

    /// Any string, or `None`.
    pub fn string(&mut self, name: &'static str) -> Result<Option<String>, MethodError> {
        match self.lookup(name)? {
            None => Ok(None),
            Some((_, ParamValue::Str(s))) => Ok(Some(s.clone())),
            Some((used, other)) => Err(self.bad(used, format!("expected a string, found `{other}`"))),
        }
    }

    /// A nested method (`flow = "farneback"` or a table with `method = ...`), or `None`.
    /// Returns the method name and its own parameters.
    pub fn method(&mut self, name: &'static str) -> Result<Option<(String, ParamMap)>, MethodError> {
        match self.lookup(name)? {
            None => Ok(None),
            Some((_, ParamValue::Str(s))) => Ok(Some((s.clone(), ParamMap::new()))),
            Some((used, ParamValue::Table(t))) => {
                let mut t = t.clone();
                match t.remove("method") {
                    Some(ParamValue::Str(m)) => Ok(Some((m, t))),
                    _ => Err(self.bad(used, "a nested method needs `method = \"NAME\"`")),
                }
            }
            Some((used, other)) => Err(self.bad(used, format!("expected a method name, found `{other}`"))),
        }
    }

    /// Fails on any key that no read asked for, suggesting the closest known name.
    pub fn finish(&self) -> Result<(), MethodError> {
        for key in self.map.keys() {
            if !self.known.iter().any(|k| k == key) {
                return Err(MethodError::UnknownParameter {
                    method: self.method.to_string(),
                    name: key.clone(),
                    suggestion: suggest(key, &self.known),
                });
            }
        }
        Ok(())
    }
}

/// The closest candidate to `name`, if it is close enough to be a typo
/// (see [`datasets::names::suggest_name`]).
#[must_use]
pub fn suggest(name: &str, candidates: &[&str]) -> Option<String> {
    datasets::names::suggest_name(name, candidates.iter().copied())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_typed_values_and_rejects_unknown_keys() {
        let map =
            parse_key_values(&["levels=4".into(), "pyr_scale=0.5".into(), "gaussian=true".into()]).unwrap();
        let mut r = ParamReader::new("farneback", &map);
        assert_eq!(r.usize("levels", 3, 0..=10).unwrap(), 4);
        assert_eq!(r.float("pyr_scale", 0.5, 0.1..=0.9).unwrap(), 0.5);
        assert!(r.bool("gaussian", false).unwrap());
        r.finish().unwrap();

        let map = parse_key_values(&["levles=4".into()]).unwrap();
        let mut r = ParamReader::new("farneback", &map);
        r.usize("levels", 3, 0..=10).unwrap();
        let e = r.finish().unwrap_err().to_string();
        assert!(e.contains("levles") && e.contains("levels"), "{e}");
    }

    #[test]
    fn wrong_types_and_ranges_name_the_parameter() {
        let map = parse_key_values(&["levels=abc".into(), "pyr_scale=2".into()]).unwrap();
        let mut r = ParamReader::new("farneback", &map);
        assert!(
            r.usize("levels", 3, 0..=10)
                .unwrap_err()
                .to_string()
                .contains("levels")
        );
        assert!(
            r.float("pyr_scale", 0.5, 0.1..=0.9)
                .unwrap_err()
                .to_string()
                .contains("pyr_scale")
        );
    }

    #[test]
    fn aliases_map_to_their_names() {
        let map = parse_key_values(&["NumPyramidLevels=2".into()]).unwrap();
        let mut r = ParamReader::new("farneback", &map);
        r.alias("NumPyramidLevels", "levels");
        assert_eq!(r.usize("levels", 3, 0..=10).unwrap(), 2);
        r.finish().unwrap();
    }

    #[test]
    fn dotted_keys_build_nested_methods() {
        let map = parse_key_values(&["flow=farneback".into(), "flow.levels=2".into()]).unwrap();
        let mut r = ParamReader::new("speed-median", &map);
        let (m, p) = r.method("flow").unwrap().unwrap();
        assert_eq!(m, "farneback");
        assert_eq!(p.get("levels"), Some(&ParamValue::Int(2)));
    }
}
