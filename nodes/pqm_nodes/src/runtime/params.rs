//! Declared parameters: every one with a type, a default, a description and
//! a valid range (ros2_control style), resolved from ROS 2 parameter files
//! (`node_name: ros__parameters: ...`, `/**` for every node) and `-p
//! name:=value` overrides, in that order. A bad value stops start-up with
//! the parameter's name and what is allowed; an unknown name in a file is a
//! warning (the file may serve other nodes too).

mod typed;

use ros2_client::ParameterValue;
use serde_norway::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
pub use typed::ParamType;

/// What values a parameter accepts beyond its type.
#[derive(Debug, Clone, PartialEq)]
pub enum Range {
    /// Any value of the type.
    Any,
    /// Integers (or each element of an integer array) in `min..=max`.
    Int(i64, i64),
    /// Doubles (or each element of a double array) in `min..=max`, finite.
    Double(f64, f64),
    /// One of these strings (or each element of a string array).
    OneOf(&'static [&'static str]),
    /// A double array of exactly this many finite elements.
    Len(usize),
}

/// A declared parameter.
#[derive(Debug, Clone)]
pub struct ParamSpec {
    pub name: &'static str,
    pub default: ParameterValue,
    pub description: &'static str,
    pub range: Range,
    /// Refused by `ros2 param set` once the node runs.
    pub read_only: bool,
}

impl ParamSpec {
    /// A read-only parameter.
    pub fn new(
        name: &'static str,
        default: ParameterValue,
        range: Range,
        description: &'static str,
    ) -> Self {
        Self {
            name,
            default,
            description,
            range,
            read_only: true,
        }
    }

    /// The same parameter, changeable at run time.
    pub fn dynamic(mut self) -> Self {
        self.read_only = false;
        self
    }

    /// The type as ROS 2 names it (`double`, `integer`, `string[]`, ...).
    pub fn type_name(&self) -> &'static str {
        type_name(&self.default)
    }

    /// The allowed values, for error messages and `--help`.
    pub fn allowed(&self) -> String {
        let t = self.type_name();
        match &self.range {
            Range::Any => format!("any {t}"),
            Range::Int(lo, hi) => format!("{t} in {lo}..={hi}"),
            Range::Double(lo, hi) => format!("finite {t} in {lo}..={hi}"),
            Range::OneOf(v) => format!("{t}, one of {}", v.join(", ")),
            Range::Len(n) => format!("{t} of {n} finite values"),
        }
    }

    /// A YAML value (shown as `shown`) as this parameter's type, checked;
    /// the error says it came from `origin`.
    fn typed(
        &self,
        yaml: &Value,
        shown: String,
        origin: &str,
    ) -> Result<ParameterValue, ParamError> {
        from_yaml(yaml, &self.default)
            .ok_or_else(|| ParamError::WrongType {
                name: self.name.into(),
                value: shown,
                expected: self.allowed(),
            })
            .and_then(|v| self.check(&v).map(|()| v))
            .map_err(|e| e.from(origin))
    }

    /// Checks a value's type and range; the error names the parameter.
    pub fn check(&self, value: &ParameterValue) -> Result<(), ParamError> {
        let bad = || {
            Err(ParamError::NotAllowed {
                name: self.name.into(),
                value: show(value),
                expected: self.allowed(),
            })
        };
        if std::mem::discriminant(value) != std::mem::discriminant(&self.default) {
            return bad();
        }
        let ok = match (&self.range, value) {
            (Range::Any, _) => true,
            (Range::Int(lo, hi), ParameterValue::Integer(v)) => (lo..=hi).contains(&v),
            (Range::Int(lo, hi), ParameterValue::IntegerArray(v)) => {
                v.iter().all(|x| (lo..=hi).contains(&x))
            }
            (Range::Double(lo, hi), ParameterValue::Double(v)) => {
                v.is_finite() && (lo..=hi).contains(&v)
            }
            (Range::Double(lo, hi), ParameterValue::DoubleArray(v)) => {
                v.iter().all(|x| x.is_finite() && (lo..=hi).contains(&x))
            }
            (Range::OneOf(allowed), ParameterValue::String(v)) => allowed.contains(&v.as_str()),
            (Range::OneOf(allowed), ParameterValue::StringArray(v)) => {
                v.iter().all(|x| allowed.contains(&x.as_str()))
            }
            (Range::Len(n), ParameterValue::DoubleArray(v)) => {
                v.len() == *n && v.iter().all(|x| x.is_finite())
            }
            _ => false,
        };
        if ok {
            Ok(())
        } else {
            bad()
        }
    }
}

/// A parameter value, name or file that is refused; the message names the
/// parameter, where it came from and what is allowed.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("parameter `{name}` = {value} is not allowed: expected {expected}")]
    NotAllowed {
        name: String,
        value: String,
        expected: String,
    },
    #[error("parameter `{name}` = {value} has the wrong type: expected {expected}")]
    WrongType {
        name: String,
        value: String,
        expected: String,
    },
    #[error("node {fqn} has no parameter `{name}`; known: {known}")]
    Unknown {
        fqn: String,
        name: String,
        known: String,
    },
    #[error("parameter file {path}: {source}")]
    FileRead {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("parameter file {path} is not valid YAML: {source}")]
    FileYaml {
        path: PathBuf,
        source: serde_norway::Error,
    },
    #[error("parameter file {path}: {what}")]
    FileLayout { path: PathBuf, what: String },
    /// Where the refused value came from (a file, `-p NAME:=VALUE`).
    #[error("{origin}: {source}")]
    From {
        origin: String,
        source: Box<ParamError>,
    },
}

impl ParamError {
    /// This error, said to come from `origin`.
    fn from(self, origin: &str) -> Self {
        ParamError::From {
            origin: origin.into(),
            source: Box::new(self),
        }
    }
}

/// ROS 2's name of a value's type.
pub fn type_name(v: &ParameterValue) -> &'static str {
    match v {
        ParameterValue::NotSet => "not set",
        ParameterValue::Boolean(_) => "bool",
        ParameterValue::Integer(_) => "integer",
        ParameterValue::Double(_) => "double",
        ParameterValue::String(_) => "string",
        ParameterValue::ByteArray(_) => "byte[]",
        ParameterValue::BooleanArray(_) => "bool[]",
        ParameterValue::IntegerArray(_) => "integer[]",
        ParameterValue::DoubleArray(_) => "double[]",
        ParameterValue::StringArray(_) => "string[]",
    }
}

/// A value as a user would write it.
pub fn show(v: &ParameterValue) -> String {
    match v {
        ParameterValue::NotSet => "(not set)".into(),
        ParameterValue::Boolean(b) => b.to_string(),
        ParameterValue::Integer(i) => i.to_string(),
        ParameterValue::Double(d) => format!("{d:?}"),
        ParameterValue::String(s) => format!("{s:?}"),
        ParameterValue::ByteArray(v) => format!("{v:?}"),
        ParameterValue::BooleanArray(v) => format!("{v:?}"),
        ParameterValue::IntegerArray(v) => format!("{v:?}"),
        ParameterValue::DoubleArray(v) => format!("{v:?}"),
        ParameterValue::StringArray(v) => format!("{v:?}"),
    }
}

/// Converts a YAML value to the type of `like` (an integer is accepted
/// for a double). `None` when the YAML value has another type.
fn from_yaml(v: &Value, like: &ParameterValue) -> Option<ParameterValue> {
    let f64_of = |v: &Value| v.as_f64().or_else(|| v.as_i64().map(|i| i as f64));
    Some(match like {
        ParameterValue::Boolean(_) => ParameterValue::Boolean(v.as_bool()?),
        ParameterValue::Integer(_) => ParameterValue::Integer(v.as_i64()?),
        ParameterValue::Double(_) => ParameterValue::Double(f64_of(v)?),
        ParameterValue::String(_) => ParameterValue::String(v.as_str()?.to_string()),
        ParameterValue::DoubleArray(_) => ParameterValue::DoubleArray(
            v.as_sequence()?
                .iter()
                .map(f64_of)
                .collect::<Option<Vec<_>>>()?,
        ),
        ParameterValue::IntegerArray(_) => ParameterValue::IntegerArray(
            v.as_sequence()?
                .iter()
                .map(Value::as_i64)
                .collect::<Option<Vec<_>>>()?,
        ),
        ParameterValue::StringArray(_) => ParameterValue::StringArray(
            v.as_sequence()?
                .iter()
                .map(|x| x.as_str().map(str::to_string))
                .collect::<Option<Vec<_>>>()?,
        ),
        ParameterValue::BooleanArray(_) => ParameterValue::BooleanArray(
            v.as_sequence()?
                .iter()
                .map(Value::as_bool)
                .collect::<Option<Vec<_>>>()?,
        ),
        ParameterValue::ByteArray(_) | ParameterValue::NotSet => return None,
    })
}

/// A YAML value for messages.
fn show_yaml(v: &Value) -> String {
    serde_norway::to_string(v)
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| format!("{v:?}"))
}

/// The source of a value left at its declared default.
const DEFAULT_SOURCE: &str = "default";

/// The resolved parameters of a node.
#[derive(Debug, Clone)]
pub struct Params {
    specs: Vec<ParamSpec>,
    values: BTreeMap<&'static str, ParameterValue>,
    /// Where each value came from (`default`, a file, `-p`).
    sources: BTreeMap<&'static str, String>,
}

/// Where a parameter's values come from, in order of precedence (last wins).
#[derive(Debug, Clone, Default)]
pub struct ParamSources<'a> {
    /// Parameter files, in the order given.
    pub files: &'a [std::path::PathBuf],
    /// `-p name:=value` overrides, in order.
    pub overrides: &'a [(String, String)],
}

impl Params {
    /// Resolves `specs` for the node `fqn` (`/ns/name`). Returns the values
    /// and warnings (unknown names in files). Errors name the parameter, its
    /// source and what is allowed.
    pub fn resolve(
        specs: &[ParamSpec],
        fqn: &str,
        sources: &ParamSources,
    ) -> Result<(Self, Vec<String>), ParamError> {
        let mut values = BTreeMap::new();
        let mut from = BTreeMap::new();
        for s in specs {
            values.insert(s.name, s.default.clone());
            from.insert(s.name, DEFAULT_SOURCE.to_string());
        }
        let spec_of = |name: &str| specs.iter().find(|s| s.name == name);
        let mut warnings = Vec::new();
        for file in sources.files {
            for FileEntry {
                name,
                value,
                wildcard,
            } in read_params_file(file, fqn)?
            {
                let origin = file.display().to_string();
                let Some(spec) = spec_of(&name) else {
                    // A `/**` section is read by every node: each takes the
                    // names it declares (as in ROS 2); an unknown name in the
                    // node's own section is likely a typo.
                    if wildcard {
                        continue;
                    }
                    warnings.push(format!(
                        "{origin}: unknown parameter `{name}` for node {fqn} (ignored); known: {}",
                        specs.iter().map(|s| s.name).collect::<Vec<_>>().join(", ")
                    ));
                    continue;
                };
                let v = spec.typed(&value, show_yaml(&value), &origin)?;
                values.insert(spec.name, v);
                from.insert(spec.name, origin);
            }
        }
        for (name, text) in sources.overrides {
            let origin = format!("-p {name}:={text}");
            let spec = spec_of(name).ok_or_else(|| {
                ParamError::Unknown {
                    fqn: fqn.into(),
                    name: name.clone(),
                    known: specs.iter().map(|s| s.name).collect::<Vec<_>>().join(", "),
                }
                .from(&origin)
            })?;
            let yaml: Value =
                serde_norway::from_str(text).unwrap_or_else(|_| Value::String(text.to_string()));
            // A string parameter takes the text as written (`-p task:=1` is "1").
            let yaml = match (&spec.default, &yaml) {
                (ParameterValue::String(_), v) if !v.is_string() => Value::String(text.clone()),
                _ => yaml,
            };
            let v = spec.typed(&yaml, text.clone(), &origin)?;
            values.insert(spec.name, v);
            from.insert(spec.name, "-p".to_string());
        }
        Ok((
            Self {
                specs: specs.to_vec(),
                values,
                sources: from,
            },
            warnings,
        ))
    }

    /// The declared parameters.
    pub fn specs(&self) -> &[ParamSpec] {
        &self.specs
    }

    /// A value (panics on an undeclared name: a programming error).
    pub fn get(&self, name: &str) -> &ParameterValue {
        self.values
            .get(name)
            .unwrap_or_else(|| panic!("parameter `{name}` is not declared"))
    }

    /// Where a value came from.
    pub fn source(&self, name: &str) -> &str {
        self.sources.get(name).map_or("?", String::as_str)
    }

    /// Whether the user gave a value (a parameter file, `-p`), not left
    /// it at its declared default.
    pub fn given(&self, name: &str) -> bool {
        self.source(name) != DEFAULT_SOURCE
    }

    pub fn f64(&self, name: &str) -> f64 {
        match self.get(name) {
            ParameterValue::Double(v) => *v,
            other => panic!("parameter `{name}` is {}, not double", type_name(other)),
        }
    }

    pub fn i64(&self, name: &str) -> i64 {
        match self.get(name) {
            ParameterValue::Integer(v) => *v,
            other => panic!("parameter `{name}` is {}, not integer", type_name(other)),
        }
    }

    pub fn bool(&self, name: &str) -> bool {
        match self.get(name) {
            ParameterValue::Boolean(v) => *v,
            other => panic!("parameter `{name}` is {}, not bool", type_name(other)),
        }
    }

    pub fn str(&self, name: &str) -> &str {
        match self.get(name) {
            ParameterValue::String(v) => v,
            other => panic!("parameter `{name}` is {}, not string", type_name(other)),
        }
    }

    pub fn f64s(&self, name: &str) -> &[f64] {
        match self.get(name) {
            ParameterValue::DoubleArray(v) => v,
            other => panic!("parameter `{name}` is {}, not double[]", type_name(other)),
        }
    }

    pub fn i64s(&self, name: &str) -> &[i64] {
        match self.get(name) {
            ParameterValue::IntegerArray(v) => v,
            other => panic!("parameter `{name}` is {}, not integer[]", type_name(other)),
        }
    }

    pub fn strs(&self, name: &str) -> &[String] {
        match self.get(name) {
            ParameterValue::StringArray(v) => v,
            other => panic!("parameter `{name}` is {}, not string[]", type_name(other)),
        }
    }

    /// Every value, for declaring to ros2-client.
    pub fn values(&self) -> impl Iterator<Item = (&'static str, &ParameterValue)> {
        self.values.iter().map(|(k, v)| (*k, v))
    }
}

/// One value of a parameter file that applies to a node.
#[derive(Debug, Clone)]
pub struct FileEntry {
    /// The parameter's name (nested maps joined with `.`).
    pub name: String,
    pub value: Value,
    /// From a wildcard section (`/**`, `ns/**`), which every node reads.
    pub wildcard: bool,
}

/// The parameters a ROS 2 params file gives node `fqn`: entries under
/// `/**`, then under the node's fully qualified name or base name, each
/// `ros__parameters:` map flattened with `.` between nested keys.
pub fn read_params_file(path: &Path, fqn: &str) -> Result<Vec<FileEntry>, ParamError> {
    let file = || path.to_path_buf();
    let text = std::fs::read_to_string(path).map_err(|source| ParamError::FileRead {
        path: file(),
        source,
    })?;
    let doc: Value = serde_norway::from_str(&text).map_err(|source| ParamError::FileYaml {
        path: file(),
        source,
    })?;
    let Some(top) = doc.as_mapping() else {
        return Err(ParamError::FileLayout {
            path: file(),
            what: "expected `node_name: ros__parameters: ...` at the top".into(),
        });
    };
    let base = fqn.rsplit('/').next().unwrap_or(fqn);
    let ns = fqn.rsplit_once('/').map_or("", |(ns, _)| ns);
    let matches = |key: &str| {
        key == "/**"
            || key == fqn
            || key == base
            || key.strip_prefix('/') == Some(base) && ns.is_empty()
            || key == format!("{ns}/**")
    };
    let mut out = Vec::new();
    // Wildcards first, so that a node's own section wins within a file.
    let mut sections: Vec<(&str, &Value)> = top
        .iter()
        .filter_map(|(k, v)| Some((k.as_str()?, v)))
        .filter(|(k, _)| matches(k))
        .collect();
    sections.sort_by_key(|(k, _)| !k.ends_with("**"));
    for (key, section) in sections {
        let params = section
            .as_mapping()
            .and_then(|m| m.get("ros__parameters"))
            .ok_or_else(|| ParamError::FileLayout {
                path: file(),
                what: format!("section `{key}` has no `ros__parameters:` map"),
            })?;
        let mut values = Vec::new();
        flatten("", params, &mut values);
        out.extend(values.into_iter().map(|(name, value)| FileEntry {
            name,
            value,
            wildcard: key.ends_with("**"),
        }));
    }
    Ok(out)
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, Value)>) {
    match v.as_mapping() {
        Some(m) => {
            for (k, v) in m {
                let key = match k.as_str() {
                    Some(s) => s.to_string(),
                    None => show_yaml(k),
                };
                let name = if prefix.is_empty() {
                    key
                } else {
                    format!("{prefix}.{key}")
                };
                flatten(&name, v, out);
            }
        }
        None => out.push((prefix.to_string(), v.clone())),
    }
}

#[cfg(test)]
mod tests;
