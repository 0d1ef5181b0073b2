//! The ROS 2 command-line conventions every node accepts:
//! `--ros-args [--params-file FILE] [-p name:=value] [-r __ns:=/x]
//! [-r __node:=name] [-r from:=to] [--log-level LEVEL] [--]`, and
//! `ROS_DOMAIN_ID` from the environment.

use std::path::PathBuf;

/// Parsed `--ros-args`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    pub params_files: Vec<PathBuf>,
    /// `-p name:=value`, in order.
    pub overrides: Vec<(String, String)>,
    /// `-r __ns:=/x`.
    pub namespace: Option<String>,
    /// `-r __node:=name`.
    pub node_name: Option<String>,
    /// `-r from:=to` topic remappings.
    pub remaps: Vec<(String, String)>,
    /// `--log-level` (`debug`, `info`, `warn`, `error`).
    pub log_level: Option<String>,
    /// `--enclave /name` (`-e`): the DDS Security enclave (see `security`).
    pub enclave: Option<String>,
    /// Arguments outside `--ros-args ... --` (for the node itself).
    pub rest: Vec<String>,
}

/// A command line ROS 2 would refuse, or a bad `ROS_DOMAIN_ID`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RosArgsError {
    #[error("`{flag} {value}`: expected NAME:=VALUE")]
    NotAssignment { flag: String, value: String },
    #[error("`{0}` needs a value")]
    NoValue(String),
    #[error("`-r __ns:={0}`: a namespace must start with `/`")]
    Namespace(String),
    #[error("`--log-level {0}`: expected debug, info, warn, error or fatal")]
    LogLevel(String),
    #[error("unknown ROS argument `{0}`: expected --params-file FILE, -p NAME:=VALUE, -r FROM:=TO, --log-level LEVEL, --enclave NAME or --")]
    Unknown(String),
    #[error("ROS_DOMAIN_ID = {0:?} is not allowed: expected 0..=232")]
    DomainId(String),
}

fn split_assign<'a>(flag: &str, v: &'a str) -> Result<(&'a str, &'a str), RosArgsError> {
    v.split_once(":=")
        .filter(|(k, _)| !k.is_empty())
        .ok_or_else(|| RosArgsError::NotAssignment {
            flag: flag.into(),
            value: v.into(),
        })
}

impl RosArgs {
    /// Parses a command line (without the program name).
    pub fn parse(args: &[String]) -> Result<Self, RosArgsError> {
        let mut out = Self::default();
        let mut it = args.iter();
        let mut in_ros = false;
        while let Some(a) = it.next() {
            if !in_ros {
                if a == "--ros-args" {
                    in_ros = true;
                } else {
                    out.rest.push(a.clone());
                }
                continue;
            }
            let mut value = |flag: &str| {
                it.next()
                    .cloned()
                    .ok_or_else(|| RosArgsError::NoValue(flag.into()))
            };
            match a.as_str() {
                "--" => in_ros = false,
                "--ros-args" => {}
                "--params-file" => out.params_files.push(PathBuf::from(value(a)?)),
                "-p" | "--param" => {
                    let v = value(a)?;
                    let (k, val) = split_assign(a, &v)?;
                    out.overrides.push((k.to_string(), val.to_string()));
                }
                "-r" | "--remap" => {
                    let v = value(a)?;
                    let (k, val) = split_assign(a, &v)?;
                    match k {
                        "__ns" => {
                            if !val.starts_with('/') {
                                return Err(RosArgsError::Namespace(val.into()));
                            }
                            out.namespace = Some(val.to_string());
                        }
                        "__node" | "__name" => out.node_name = Some(val.to_string()),
                        _ => out.remaps.push((k.to_string(), val.to_string())),
                    }
                }
                "--log-level" => {
                    let v = value(a)?;
                    let level = v.rsplit(':').next().unwrap_or(&v).to_lowercase();
                    if !["debug", "info", "warn", "error", "fatal"].contains(&level.as_str()) {
                        return Err(RosArgsError::LogLevel(v));
                    }
                    out.log_level = Some(level);
                }
                "--enclave" | "-e" => {
                    out.enclave = Some(value(a)?);
                }
                other => return Err(RosArgsError::Unknown(other.into())),
            }
        }
        Ok(out)
    }
}

/// `ROS_DOMAIN_ID` (0..=232, default 0); the error names the variable.
pub fn domain_id_from_env() -> Result<u16, RosArgsError> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(v) if v.trim().is_empty() => Ok(0),
        Ok(v) => v
            .trim()
            .parse::<u16>()
            .ok()
            .filter(|d| *d <= 232)
            .ok_or_else(|| RosArgsError::DomainId(v.clone())),
    }
}

/// Resolves a topic name against a namespace and the remappings: a
/// relative name (`pqm/goal`) is put under the namespace, `~/x` under the
/// node, and a remapping matches either the name as written or resolved.
pub fn resolve_topic(
    name: &str,
    namespace: &str,
    node: &str,
    remaps: &[(String, String)],
) -> String {
    let ns = namespace.trim_end_matches('/');
    let absolute = |n: &str| -> String {
        if let Some(rest) = n.strip_prefix("~/") {
            format!("{ns}/{node}/{rest}")
        } else if n.starts_with('/') {
            n.to_string()
        } else {
            format!("{ns}/{n}")
        }
    };
    let resolved = absolute(name);
    for (from, to) in remaps {
        if from == name || absolute(from) == resolved {
            return absolute(to);
        }
    }
    resolved
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn parses_the_ros2_conventions() {
        let a = RosArgs::parse(&args(
            "--verbose --ros-args --params-file a.yaml -p rate:=25 -r __ns:=/robot1 -r __node:=sim2 -r pqm/goal:=/goals --log-level debug -- tail",
        ))
        .unwrap();
        assert_eq!(a.params_files, vec![PathBuf::from("a.yaml")]);
        assert_eq!(a.overrides, vec![("rate".into(), "25".into())]);
        assert_eq!(a.namespace.as_deref(), Some("/robot1"));
        assert_eq!(a.node_name.as_deref(), Some("sim2"));
        assert_eq!(a.remaps, vec![("pqm/goal".into(), "/goals".into())]);
        assert_eq!(a.log_level.as_deref(), Some("debug"));
        assert_eq!(a.rest, vec!["--verbose".to_string(), "tail".to_string()]);
    }

    #[test]
    fn malformed_arguments_are_named() {
        let e = RosArgs::parse(&args("--ros-args -p rate"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("-p rate") && e.contains("NAME:=VALUE"), "{e}");
        let e = RosArgs::parse(&args("--ros-args --bogus"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--bogus"), "{e}");
        let e = RosArgs::parse(&args("--ros-args -r __ns:=robot"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("must start with `/`"), "{e}");
        let e = RosArgs::parse(&args("--ros-args --params-file"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs a value"), "{e}");
    }

    #[test]
    fn topics_resolve_under_namespaces_and_remaps() {
        assert_eq!(resolve_topic("pqm/goal", "/", "aimer", &[]), "/pqm/goal");
        assert_eq!(
            resolve_topic("pqm/goal", "/r1", "aimer", &[]),
            "/r1/pqm/goal"
        );
        assert_eq!(resolve_topic("/clock", "/r1", "aimer", &[]), "/clock");
        assert_eq!(
            resolve_topic("~/status", "/r1", "aimer", &[]),
            "/r1/aimer/status"
        );
        let remaps = vec![("pqm/goal".to_string(), "/shared/goal".to_string())];
        assert_eq!(
            resolve_topic("pqm/goal", "/r1", "aimer", &remaps),
            "/shared/goal"
        );
        let remaps = vec![("/r1/pqm/goal".to_string(), "goals".to_string())];
        assert_eq!(
            resolve_topic("pqm/goal", "/r1", "aimer", &remaps),
            "/r1/goals"
        );
    }
}
