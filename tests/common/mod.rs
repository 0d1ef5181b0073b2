//! What the end-to-end tests of the node suite share: node processes,
//! an in-process DDS peer, and `/diagnostics` readings.
#![allow(dead_code)]

use pqm_msgs::diagnostic_msgs::DiagnosticArray;
use pqm_nodes::counters::Counter;
use pqm_nodes::runtime::node::{NodeSpec, RosNode};
use pqm_nodes::runtime::take::take_timeout;
use pqm_nodes::topics;
use ros2_client::Subscription;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

pub mod scenario;
#[allow(unused_imports)]
pub use scenario::{Node, Scenario};

pub const SIM: &str = env!("CARGO_BIN_EXE_fetch_sim");
pub const PQM: &str = env!("CARGO_BIN_EXE_pqm_node");
pub const AIMER: &str = env!("CARGO_BIN_EXE_aimer_node");
pub const TRAINER: &str = env!("CARGO_BIN_EXE_trainer_node");
pub const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// A DDS domain id of its own for each call: DDS tests run side by side
/// (the test threads of a binary) and must not hear each other. Each test
/// binary draws from its own range ([`domain_range`]), so that a node still
/// shutting down cannot reach the next binary's tests either.
pub fn domain_id() -> u16 {
    static NEXT: std::sync::atomic::AtomicU16 = std::sync::atomic::AtomicU16::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    assert!(
        n < DOMAINS_PER_BINARY,
        "more than {DOMAINS_PER_BINARY} DDS domains in test binary {}: widen tests/common's ranges",
        env!("CARGO_CRATE_NAME")
    );
    domain_range(env!("CARGO_CRATE_NAME")) + n
}

/// Domain ids each test binary may use.
pub const DOMAINS_PER_BINARY: u16 = 16;

/// The first domain id of a test binary's range: compose 2-17, suite
/// 20-35, reliability 36-51, security 52-67, two_hosts 68-83. All below
/// 102: the RTPS ports of higher domains (7400 + 250 x domain) fall in
/// Linux's ephemeral range, where another socket may hold them (ROS 2
/// advises 0-101 on Linux for that reason); 0, the default domain, 85-88
/// (the bag tests'), 91 (the CLI tests') and 97 (`pqm bench suite`'s) are
/// left out.
pub fn domain_range(binary: &str) -> u16 {
    let first = [
        ("compose", 2),
        ("suite", 20),
        ("reliability", 36),
        ("security", 52),
        ("two_hosts", 68),
    ];
    first
        .iter()
        .find(|(b, _)| *b == binary)
        .map(|(_, d)| *d)
        .unwrap_or_else(|| panic!("test binary {binary} has no domain range in tests/common"))
}

/// A running node; SIGINT on drop, then SIGKILL if it lingers.
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
}

impl Proc {
    /// Starts `bin --ros-args ROS_ARGS` on `domain`, its output in
    /// `dir/label.log` (appended to, so a restarted node keeps one log).
    pub fn start(bin: &str, domain: u16, dir: &Path, label: &str, ros_args: &[&str]) -> Proc {
        Self::start_env(bin, domain, dir, label, ros_args, &[])
    }

    /// [`Proc::start`] with more environment variables.
    pub fn start_env(
        bin: &str,
        domain: u16,
        dir: &Path,
        label: &str,
        ros_args: &[&str],
        env: &[(&str, &str)],
    ) -> Proc {
        Self::start_via(&[], bin, domain, dir, label, ros_args, env)
    }

    /// [`Proc::start`] in network namespace `netns` (`ip netns exec`, which
    /// execs the node: the child is the node itself).
    pub fn start_in_netns(
        netns: &str,
        bin: &str,
        domain: u16,
        dir: &Path,
        label: &str,
        ros_args: &[&str],
    ) -> Proc {
        Self::start_via(
            &["ip", "netns", "exec", netns],
            bin,
            domain,
            dir,
            label,
            ros_args,
            &[],
        )
    }

    /// `launcher... bin --ros-args ROS_ARGS` (no launcher: `bin` itself).
    fn start_via(
        launcher: &[&str],
        bin: &str,
        domain: u16,
        dir: &Path,
        label: &str,
        ros_args: &[&str],
        env: &[(&str, &str)],
    ) -> Proc {
        let log = dir.join(format!("{label}.log"));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .unwrap();
        let mut args: Vec<String> = launcher.iter().skip(1).map(|s| s.to_string()).collect();
        if !launcher.is_empty() {
            args.push(bin.to_string());
        }
        args.push("--ros-args".to_string());
        args.extend(ros_args.iter().map(|s| s.to_string()));
        let program = launcher.first().copied().unwrap_or(bin);
        let child = Command::new(program)
            .args(&args)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .envs(env.iter().copied())
            .stdout(file.try_clone().unwrap())
            .stderr(file)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {bin}: {e}"));
        Proc {
            name: label.into(),
            child,
            log,
        }
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The last `n` lines of the log.
    pub fn tail(&self, n: usize) -> String {
        let log = self.log();
        let lines: Vec<&str> = log.lines().collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }

    /// Whether the process still runs.
    pub fn alive(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    /// Waits for the process to exit by itself.
    pub fn wait(&mut self, limit: Duration) -> Option<std::process::ExitStatus> {
        let t = Instant::now();
        while t.elapsed() < limit {
            if let Some(s) = self.child.try_wait().unwrap() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }

    /// SIGINT, then wait for a clean exit.
    pub fn stop(&mut self) -> Option<std::process::ExitStatus> {
        if let Ok(Some(s)) = self.child.try_wait() {
            return Some(s);
        }
        signal(self.child.id(), "-INT");
        let s = self.wait(Duration::from_secs(10));
        if s.is_none() {
            let _ = self.child.kill();
            eprintln!("{} had to be killed", self.name);
        }
        s
    }

    /// `kill -9`: no chance to clean up or checkpoint.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.stop();
    }
}

fn signal(pid: u32, sig: &str) {
    let _ = Command::new("kill").args([sig, &pid.to_string()]).status();
}

/// An in-process DDS peer on `domain` (the test's own publisher and reader).
pub fn peer(domain: u16) -> RosNode {
    let spec = NodeSpec {
        name: "test_peer",
        about: "test peer",
        params: vec![],
        topics: vec![],
    };
    RosNode::start_on_domain(&spec, &["--ros-args".to_string()], Some(domain)).unwrap()
}

/// The latest `/diagnostics` values of every node heard from.
#[derive(Default)]
pub struct Diagnostics {
    pub nodes: BTreeMap<String, (u8, String, BTreeMap<String, String>)>,
}

impl Diagnostics {
    /// Takes what arrived on `sub`.
    pub fn update(&mut self, sub: &Subscription<DiagnosticArray>) {
        while let Some(Ok((a, _))) = take_timeout(sub, Duration::ZERO) {
            for s in a.status {
                // Every key reported is a Counter the tests can ask for.
                for kv in &s.values {
                    assert!(
                        Counter::parse(&kv.key).is_some(),
                        "{} reports `{}` on /diagnostics, which is no Counter",
                        s.name,
                        kv.key
                    );
                }
                let values = s.values.into_iter().map(|kv| (kv.key, kv.value)).collect();
                self.nodes.insert(s.name, (s.level.0, s.message, values));
            }
        }
    }

    /// A counter or value of `node` (0 when not reported yet: counters
    /// appear with their first count).
    pub fn get(&self, node: &str, key: Counter) -> u64 {
        self.nodes
            .get(node)
            .and_then(|(_, _, v)| v.get(key.as_str()))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    }

    /// The level and message of `node`.
    pub fn level(&self, node: &str) -> Option<(u8, String)> {
        self.nodes.get(node).map(|(l, m, _)| (*l, m.clone()))
    }

    /// Waits until `ready` holds (true) or `limit` passed (false).
    pub fn wait_for(
        &mut self,
        sub: &Subscription<DiagnosticArray>,
        limit: Duration,
        ready: impl Fn(&Diagnostics) -> bool,
    ) -> bool {
        let t = Instant::now();
        loop {
            self.update(sub);
            if ready(self) {
                return true;
            }
            if t.elapsed() >= limit {
                return false;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// A `/diagnostics` reader for `peer`.
pub fn diagnostics(peer: &mut RosNode) -> Subscription<DiagnosticArray> {
    peer.subscription::<DiagnosticArray>(&topics::DIAGNOSTICS)
        .unwrap()
}

/// Waits (up to 20 s) until a reader matched `publisher`: a volatile
/// reader misses what was published before it matched.
pub fn await_reader<M: pqm_msgs::Message>(peer: &RosNode, publisher: &ros2_client::Publisher<M>) {
    let t = Instant::now();
    while peer.matched_readers(publisher) == 0 {
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "no reader matched within 20 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Small networks, so that node tests start and train fast.
pub const TINY: [&str; 4] = ["-p", "hidden:=[32]", "-p", "aimer_hidden:=[32]"];

/// `trainer_node` with [`TINY`] networks and its checkpoints in
/// `dir/trainer`, then `extra` ROS arguments.
pub fn tiny_trainer(domain: u16, dir: &Path, extra: &[&str]) -> Proc {
    let ckpt = format!("checkpoint_dir:={}", dir.join("trainer").display());
    let mut args = TINY.to_vec();
    args.extend(["-p", ckpt.as_str()]);
    args.extend(extra);
    Proc::start(TRAINER, domain, dir, "trainer", &args)
}

/// Runs `tests/python/SCRIPT DOMAIN ARGS...` with the set-up's Python
/// (Eclipse Cyclone DDS as the peer) and returns the one JSON line it
/// prints; when it fails, the assertion shows its output and the logs of
/// `nodes`.
pub fn python_peer(script: &str, domain: u16, args: &[&str], nodes: &[&Proc]) -> serde_json::Value {
    let python = format!("{ROOT}/.deps/venv/bin/python");
    assert!(
        Path::new(&python).exists(),
        "{python} is missing: run ./scripts/setup.sh (it installs cyclonedds)"
    );
    let out = Command::new(&python)
        .arg(format!("{ROOT}/tests/python/{script}"))
        .arg(domain.to_string())
        .args(args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let logs: Vec<String> = nodes
        .iter()
        .map(|n| format!("{}:\n{}", n.name, n.log()))
        .collect();
    assert!(
        out.status.success(),
        "{script}: {stdout}\n{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        logs.join("\n")
    );
    serde_json::from_str(stdout.trim()).unwrap()
}

/// pqm_node, the reach aimer and fetch_sim serving reach in real time on the
/// repository's reach checkpoint (100 steps per goal), with `env` set for
/// each, given two seconds to start.
pub fn serve_reach(domain: u16, d: &Path, env: &[(&str, &str)]) -> [Proc; 3] {
    serve_reach_with(domain, d, env, &Extra::default())
}

/// More `--ros-args` (`-p name:=value`, ...) for each node of [`serve_reach`].
#[derive(Default)]
pub struct Extra<'a> {
    pub pqm: &'a [&'a str],
    pub aimer: &'a [&'a str],
    pub sim: &'a [&'a str],
}

/// [`serve_reach`] with more arguments for its nodes.
pub fn serve_reach_with(domain: u16, d: &Path, env: &[(&str, &str)], extra: &Extra) -> [Proc; 3] {
    let weights = format!("weights:={ROOT}/checkpoints/fetch-reach-pqm");
    let mut pqm_args = vec![
        "-p",
        weights.as_str(),
        "-p",
        "max_target_lag_steps:=5",
        "-p",
        "target_wait_s:=0.02",
    ];
    pqm_args.extend_from_slice(extra.pqm);
    let mut aimer_args = vec!["-p", weights.as_str(), "-p", "task:=reach"];
    aimer_args.extend_from_slice(extra.aimer);
    let mut sim_args = vec![
        "-p",
        "mode:=serve",
        "-p",
        "clock_mode:=realtime",
        "-p",
        "episode_len:=100",
    ];
    sim_args.extend_from_slice(extra.sim);
    let nodes = [
        Proc::start_env(PQM, domain, d, "pqm", &pqm_args, env),
        Proc::start_env(AIMER, domain, d, "aimer", &aimer_args, env),
        Proc::start_env(SIM, domain, d, "sim", &sim_args, env),
    ];
    std::thread::sleep(Duration::from_secs(2));
    nodes
}
