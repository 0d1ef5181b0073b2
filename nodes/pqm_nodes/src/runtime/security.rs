//! Opt-in DDS Security, switched on the way ROS 2 (SROS2) switches it on:
//!
//! - `ROS_SECURITY_ENABLE=true` turns it on (anything else: off);
//! - `ROS_SECURITY_KEYSTORE` is the keystore folder (as `ros2 security
//!   create_keystore` makes it, or `scripts/make_keystore.sh`);
//! - the node's enclave is `--ros-args --enclave /x` (or `-e`), else
//!   `ROS_SECURITY_ENCLAVE_OVERRIDE`, else the node's fully qualified name,
//!   so each node has its own identity without flags; its files are in
//!   `KEYSTORE/enclaves/<enclave>/`;
//! - `ROS_SECURITY_STRATEGY=Enforce` refuses to start without valid files;
//!   otherwise (`Permissive`, ROS 2's default) a node whose enclave is
//!   missing warns and runs without security.
//!
//! With security on, RustDDS authenticates every participant against the
//! identity CA, checks the signed governance and permissions documents and
//! encrypts what the governance says; a participant without credentials
//! from the same CAs is not matched at all.

use std::path::{Path, PathBuf};

/// The files of an enclave, with the names ROS 2 (rmw_dds_common) uses.
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// What a node does about DDS Security.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Security {
    /// Plain DDS.
    Off,
    /// Security with the files of this enclave folder.
    On { enclave: String, dir: PathBuf },
}

/// The environment variables that configure security (read once, so tests
/// can pass their own).
#[derive(Debug, Clone, Default)]
pub struct SecurityEnv {
    pub enable: Option<String>,
    pub strategy: Option<String>,
    pub keystore: Option<String>,
    pub enclave_override: Option<String>,
}

impl SecurityEnv {
    /// The process's `ROS_SECURITY_*` variables.
    pub fn from_process() -> Self {
        let get = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        Self {
            enable: get("ROS_SECURITY_ENABLE"),
            strategy: get("ROS_SECURITY_STRATEGY"),
            keystore: get("ROS_SECURITY_KEYSTORE"),
            enclave_override: get("ROS_SECURITY_ENCLAVE_OVERRIDE"),
        }
    }
}

/// Why a node may not start under `ROS_SECURITY_STRATEGY=Enforce` (or
/// with a bad security setting).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SecurityError {
    #[error("ROS_SECURITY_STRATEGY={0}: expected Enforce or Permissive")]
    Strategy(String),
    #[error("enclave `{0}` must be an absolute name such as /pqm/fetch_sim")]
    RelativeEnclave(String),
    /// What is missing (keystore, enclave files, the `security` feature).
    #[error("DDS Security (ROS_SECURITY_STRATEGY=Enforce): {0}")]
    Enforced(String),
}

impl Security {
    /// Decides from the environment, the `--enclave` argument and the
    /// node's name; `Err` (Enforce only) names what is missing. Warnings
    /// (Permissive fallbacks) are returned for the caller to log.
    pub fn resolve(
        env: &SecurityEnv,
        enclave_arg: Option<&str>,
        fqn: &str,
    ) -> Result<(Security, Option<String>), SecurityError> {
        if env.enable.as_deref() != Some("true") {
            return Ok((Security::Off, None));
        }
        let enforce = match env.strategy.as_deref() {
            None | Some("Permissive") => false,
            Some("Enforce") => true,
            Some(other) => return Err(SecurityError::Strategy(other.into())),
        };
        let enclave = enclave_arg
            .map(str::to_string)
            .or_else(|| env.enclave_override.clone())
            .unwrap_or_else(|| fqn.to_string());
        if !enclave.starts_with('/') {
            return Err(SecurityError::RelativeEnclave(enclave));
        }
        let problem = match &env.keystore {
            None => "ROS_SECURITY_ENABLE=true but ROS_SECURITY_KEYSTORE is not set".to_string(),
            Some(ks) => {
                let dir = enclave_dir(Path::new(ks), &enclave);
                match missing_files(&dir) {
                    None if cfg!(feature = "security") => {
                        return Ok((Security::On { enclave, dir }, None))
                    }
                    None => "this build has no DDS Security (built without the `security` feature)"
                        .to_string(),
                    Some(m) => format!(
                        "enclave {enclave}: {} missing in {}",
                        m.join(", "),
                        dir.display()
                    ),
                }
            }
        };
        if enforce {
            Err(SecurityError::Enforced(problem))
        } else {
            Ok((
                Security::Off,
                Some(format!(
                    "DDS Security requested but not used (ROS_SECURITY_STRATEGY=Permissive): {problem}; running WITHOUT security"
                )),
            ))
        }
    }
}

impl Security {
    /// ` with DDS Security (enclave /x)`, or nothing, for messages.
    pub fn describe(&self) -> String {
        match self {
            Security::Off => String::new(),
            Security::On { enclave, dir } => {
                format!(
                    " with DDS Security (enclave {enclave} in {})",
                    dir.display()
                )
            }
        }
    }
}

/// `KEYSTORE/enclaves/<enclave without its leading slash>`.
pub fn enclave_dir(keystore: &Path, enclave: &str) -> PathBuf {
    let mut dir = keystore.join("enclaves");
    for part in enclave.split('/').filter(|p| !p.is_empty()) {
        dir.push(part);
    }
    dir
}

/// The enclave files that are not in `dir`, if any.
fn missing_files(dir: &Path) -> Option<Vec<&'static str>> {
    let missing: Vec<_> = ENCLAVE_FILES
        .iter()
        .copied()
        .filter(|f| !dir.join(f).is_file())
        .collect();
    (!missing.is_empty()).then_some(missing)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(enable: &str, strategy: Option<&str>, keystore: Option<&Path>) -> SecurityEnv {
        SecurityEnv {
            enable: Some(enable.into()),
            strategy: strategy.map(Into::into),
            keystore: keystore.map(|p| p.display().to_string()),
            enclave_override: None,
        }
    }

    #[test]
    fn off_unless_enabled_with_true() {
        let none = SecurityEnv::default();
        assert_eq!(
            Security::resolve(&none, None, "/a").unwrap().0,
            Security::Off
        );
        let e = env("1", Some("Enforce"), None);
        assert_eq!(Security::resolve(&e, None, "/a").unwrap().0, Security::Off);
    }

    #[test]
    fn enclave_from_argument_override_or_name() {
        let ks = tempfile::tempdir().unwrap();
        for enclave in ["/pqm/sim", "/other", "/ns/node"] {
            let dir = enclave_dir(ks.path(), enclave);
            std::fs::create_dir_all(&dir).unwrap();
            for f in ENCLAVE_FILES {
                std::fs::write(dir.join(f), "x").unwrap();
            }
        }
        let mut e = env("true", Some("Enforce"), Some(ks.path()));
        let on = |r: Result<(Security, Option<String>), SecurityError>| match r.unwrap().0 {
            Security::On { enclave, dir } => (enclave, dir),
            Security::Off => panic!("security off"),
        };
        let (enclave, dir) = on(Security::resolve(&e, Some("/pqm/sim"), "/ns/node"));
        assert_eq!(enclave, "/pqm/sim");
        assert_eq!(dir, ks.path().join("enclaves/pqm/sim"));
        assert_eq!(on(Security::resolve(&e, None, "/ns/node")).0, "/ns/node");
        e.enclave_override = Some("/other".into());
        assert_eq!(on(Security::resolve(&e, None, "/ns/node")).0, "/other");
        assert_eq!(
            on(Security::resolve(&e, Some("/pqm/sim"), "/ns/node")).0,
            "/pqm/sim"
        );
    }

    #[test]
    fn enforce_refuses_what_permissive_warns_about() {
        let ks = tempfile::tempdir().unwrap();
        let dir = enclave_dir(ks.path(), "/n");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("cert.pem"), "x").unwrap();
        let err = Security::resolve(&env("true", Some("Enforce"), Some(ks.path())), None, "/n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("key.pem") && err.contains("governance.p7s"),
            "{err}"
        );
        assert!(!err.contains(" cert.pem"), "{err}");
        let (s, warn) = Security::resolve(&env("true", None, Some(ks.path())), None, "/n").unwrap();
        assert_eq!(s, Security::Off);
        assert!(warn.unwrap().contains("WITHOUT security"));
        let err = Security::resolve(&env("true", Some("Enforce"), None), None, "/n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("ROS_SECURITY_KEYSTORE"), "{err}");
        let err = Security::resolve(&env("true", Some("strict"), None), None, "/n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("Enforce or Permissive"), "{err}");
        let err = Security::resolve(&env("true", None, Some(ks.path())), Some("rel"), "/n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("absolute"), "{err}");
    }
}
