//! A scenario builder: a test's own DDS domain and folder, and its nodes
//! described by what they are given, so that a test's set-up reads as
//! what it runs:
//!
//! ```ignore
//! let s = Scenario::new();
//! let trainer = s.start(Node::trainer().tiny().param("tasks", "[pick_and_place]"));
//! let sim = s.start(Node::sim("fetch-push").param("max_episodes", 15));
//! ```

use super::{domain_id, peer, Proc, AIMER, PQM, SIM, TINY, TRAINER};
use pqm_nodes::runtime::node::RosNode;
use std::fmt::Display;
use std::path::{Path, PathBuf};

/// A test's world: a DDS domain of its own, a folder for logs and run
/// folders (removed when the scenario is dropped), the nodes it starts.
pub struct Scenario {
    pub domain: u16,
    dir: tempfile::TempDir,
}

impl Default for Scenario {
    fn default() -> Self {
        Self::new()
    }
}

impl Scenario {
    pub fn new() -> Self {
        Self {
            domain: domain_id(),
            dir: tempfile::tempdir().unwrap(),
        }
    }

    /// The scenario's folder.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// `name` in the scenario's folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir().join(name)
    }

    /// Starts `node` in this scenario's domain, its output in
    /// `<dir>/<label>.log`.
    pub fn start(&self, node: &Node) -> Proc {
        let args: Vec<&str> = node.ros_args.iter().map(String::as_str).collect();
        let env: Vec<(&str, &str)> = node
            .env
            .iter()
            .map(|(k, v)| (k.as_str(), v.as_str()))
            .collect();
        Proc::start_env(node.bin, self.domain, self.dir(), &node.label, &args, &env)
    }

    /// An in-process DDS peer on the scenario's domain.
    pub fn peer(&self) -> RosNode {
        peer(self.domain)
    }
}

/// One node's command line: its binary, its log's label, its `--ros-args`.
#[derive(Debug, Clone)]
pub struct Node {
    bin: &'static str,
    label: String,
    ros_args: Vec<String>,
    env: Vec<(String, String)>,
}

impl Node {
    fn new(bin: &'static str, label: &str) -> Self {
        Self {
            bin,
            label: label.into(),
            ros_args: Vec::new(),
            env: Vec::new(),
        }
    }

    /// `fetch_sim` on `env` (log `sim.log`).
    pub fn sim(env: &str) -> Self {
        Self::new(SIM, "sim").param("env", env)
    }

    /// `fetch_sim` on `env` beside others: named `sim_<env>` (its log too).
    pub fn sim_of_several(env: &str) -> Self {
        let name = format!("sim_{}", env.replace('-', "_"));
        Self::sim(env).named(&name).labelled(&name)
    }

    /// `trainer_node` (log `trainer.log`).
    pub fn trainer() -> Self {
        Self::new(TRAINER, "trainer")
    }

    /// `aimer_node` of `task`, named `aimer_<task>` (its log too).
    pub fn aimer(task: &str) -> Self {
        let name = format!("aimer_{task}");
        Self::new(AIMER, &name).named(&name).param("task", task)
    }

    /// `pqm_node` (log `pqm.log`).
    pub fn pqm() -> Self {
        Self::new(PQM, "pqm")
    }

    /// `-p name:=value`.
    pub fn param(mut self, name: &str, value: impl Display) -> Self {
        self.ros_args.push("-p".into());
        self.ros_args.push(format!("{name}:={value}"));
        self
    }

    /// The path parameter `name` (`-p name:=/the/path`).
    pub fn path(self, name: &str, value: &Path) -> Self {
        let value = value.display().to_string();
        self.param(name, value)
    }

    /// The node's ROS name (`-r __node:=name`).
    pub fn named(mut self, name: &str) -> Self {
        self.ros_args.push("-r".into());
        self.ros_args.push(format!("__node:={name}"));
        self
    }

    /// Small networks ([`TINY`]), so that the node starts and trains fast.
    pub fn tiny(mut self) -> Self {
        self.ros_args.extend(TINY.iter().map(|s| s.to_string()));
        self
    }

    /// Another log label (a restarted node's, say).
    pub fn labelled(mut self, label: &str) -> Self {
        self.label = label.into();
        self
    }

    /// An environment variable for the node.
    pub fn env_var(mut self, name: &str, value: &str) -> Self {
        self.env.push((name.into(), value.into()));
        self
    }

    /// A simulator running random actions in real time at 500 Hz for
    /// `episodes` training episodes, without test episodes: a quick
    /// stream of transitions for a trainer.
    pub fn feeding(self, episodes: usize) -> Self {
        self.param("policy", "random")
            .param("clock_mode", "realtime")
            .param("rate_hz", "500.0")
            .param("max_episodes", episodes)
            .param("test_every", 0)
    }
}
