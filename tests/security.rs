//! DDS Security end to end: the suite (fetch_sim, pqm_node, aimer_node)
//! runs with `ROS_SECURITY_ENABLE=true`, `ROS_SECURITY_STRATEGY=Enforce`
//! and a keystore made by `scripts/make_keystore.sh`; participants without
//! valid credentials (plain DDS, or certificates from another CA) neither
//! read `/pqm/state` nor get a goal to the aimer, a read-only identity reads
//! but cannot publish a goal, and the authorised nodes keep working.

mod common;

use common::{diagnostics, domain_id, Diagnostics, Proc, AIMER, PQM, ROOT, SIM};
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::msg::{Goal, State, Target};
use pqm_nodes::counters::Counter;
use pqm_nodes::runtime::node::{NodeSpec, RosNode};
use pqm_nodes::runtime::security::SecurityEnv;
use pqm_nodes::runtime::take::take_timeout;
use pqm_nodes::topics;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn keystore(dir: &Path, enclaves: &[&str]) {
    let out = Command::new(format!("{ROOT}/scripts/make_keystore.sh"))
        .arg(dir)
        .args(enclaves)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "make_keystore.sh: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn secure_env(keystore: &Path) -> SecurityEnv {
    SecurityEnv {
        enable: Some("true".into()),
        strategy: Some("Enforce".into()),
        keystore: Some(keystore.display().to_string()),
        enclave_override: None,
    }
}

/// An in-process participant with the identity `enclave` of `security`.
fn client(
    name: &'static str,
    domain: u16,
    enclave: &str,
    security: &SecurityEnv,
) -> anyhow::Result<RosNode> {
    let spec = NodeSpec {
        name,
        about: "security test client",
        params: vec![],
        topics: vec![],
    };
    let args: Vec<String> = ["--ros-args", "--enclave", enclave]
        .iter()
        .map(|s| s.to_string())
        .collect();
    RosNode::start_with_security(&spec, &args, Some(domain), security)
}

fn goal(values: [f64; 3]) -> Goal {
    Goal {
        stamp: Time::now(),
        task: "reach".into(),
        values: values.to_vec(),
    }
}

fn same_goal(t: &Target, values: [f64; 3]) -> bool {
    t.goal.len() == 3
        && t.goal
            .iter()
            .zip(values)
            .all(|(a, b)| (f64::from(*a) - b).abs() < 1e-5)
}

/// Publishes `values` as a goal every 200 ms for `period` through `publisher`,
/// and reports whether `targets` saw an answer to it.
fn goal_answered(
    publisher: &ros2_client::Publisher<Goal>,
    targets: &ros2_client::Subscription<Target>,
    values: [f64; 3],
    period: Duration,
) -> bool {
    let t = Instant::now();
    while t.elapsed() < period {
        publisher.publish(goal(values)).unwrap();
        let until = Instant::now() + Duration::from_millis(200);
        while Instant::now() < until {
            if let Some(Ok((target, _))) = take_timeout(targets, Duration::from_millis(20)) {
                if same_goal(&target, values) {
                    return true;
                }
            }
        }
    }
    false
}

/// How many states `node` reads on `/pqm/state` within `period`.
fn states_read(node: &mut RosNode, period: Duration) -> usize {
    let sub = node.subscription::<State>(&topics::STATE).unwrap();
    let t = Instant::now();
    let mut n = 0;
    while t.elapsed() < period {
        if let Some(Ok(_)) = take_timeout(&sub, Duration::from_millis(50)) {
            n += 1;
        }
    }
    n
}

#[test]
fn without_valid_credentials_a_participant_neither_reads_states_nor_sends_goals() {
    let domain = domain_id();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ks = d.join("keystore");
    keystore(
        &ks,
        &[
            "/fetch_sim",
            "/pqm_node",
            "/aimer_reach",
            "/operator",
            "/observer:read-only",
        ],
    );
    // Same enclave names, another CA: certificates the suite must refuse.
    let rogue = d.join("rogue");
    keystore(&rogue, &["/operator"]);
    let ks_s = ks.display().to_string();
    let env = [
        ("ROS_SECURITY_ENABLE", "true"),
        ("ROS_SECURITY_STRATEGY", "Enforce"),
        ("ROS_SECURITY_KEYSTORE", ks_s.as_str()),
    ];
    let weights = format!("weights:={ROOT}/checkpoints/fetch-reach-pqm");
    let mut nodes = vec![
        Proc::start_env(PQM, domain, d, "pqm", &["-p", &weights], &env),
        Proc::start_env(
            AIMER,
            domain,
            d,
            "aimer",
            &[
                "-r",
                "__node:=aimer_reach",
                "-p",
                &weights,
                "-p",
                "task:=reach",
            ],
            &env,
        ),
        Proc::start_env(
            SIM,
            domain,
            d,
            "sim",
            &[
                "-p",
                "mode:=serve",
                "-p",
                "clock_mode:=realtime",
                // One goal keeps states flowing for the whole test.
                "-p",
                "episode_len:=5000",
            ],
            &env,
        ),
    ];
    let logs = |nodes: &[Proc]| {
        nodes
            .iter()
            .map(|p| format!("{}:\n{}", p.name, p.tail(15)))
            .collect::<Vec<_>>()
            .join("\n")
    };
    std::thread::sleep(Duration::from_secs(2));
    for p in nodes.iter_mut() {
        assert!(p.alive(), "{} died:\n{}", p.name, p.log());
        assert!(
            p.log().contains("DDS Security on"),
            "{} runs without security:\n{}",
            p.name,
            p.log()
        );
    }

    // The authorised operator: its goal is answered and it reads states.
    let secure = secure_env(&ks);
    let mut operator = client("operator", domain, "/operator", &secure).unwrap();
    let targets = operator.subscription::<Target>(&topics::TARGET).unwrap();
    let goals = operator.publisher::<Goal>(&topics::GOAL).unwrap();
    let started = Instant::now();
    let phase = |what: &str| eprintln!("{:6.1} s  {what}", started.elapsed().as_secs_f64());
    let diag_sub = diagnostics(&mut operator);
    assert!(
        goal_answered(
            &goals,
            &targets,
            [1.30, 0.80, 0.55],
            Duration::from_secs(60)
        ),
        "the authorised goal was not answered\n{}",
        logs(&nodes)
    );
    assert!(
        states_read(&mut operator, Duration::from_secs(3)) > 10,
        "the authorised operator reads no states\n{}",
        logs(&nodes)
    );
    phase("operator answered and reading states");
    let mut diag = Diagnostics::default();
    let accepted = |diag: &mut Diagnostics| {
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(3) {
            diag.update(&diag_sub);
            std::thread::sleep(Duration::from_millis(50));
        }
        diag.get("aimer_reach", Counter::GoalsAccepted)
    };
    let before = accepted(&mut diag);
    assert!(before >= 1, "the aimer reports no accepted goal");

    // A read-only identity of the same CA reads, but may not write goals.
    let mut observer = client("observer", domain, "/observer", &secure).unwrap();
    assert!(
        states_read(&mut observer, Duration::from_secs(10)) > 10,
        "the read-only observer reads no states"
    );
    let refused = observer.publisher::<Goal>(&topics::GOAL);
    let err = format!("{:?}", refused.err().expect("observer may publish goals"));
    assert!(err.contains("not allowed by security"), "{err}");

    // Plain DDS and a rogue CA: no states, and their goals never reach the
    // aimer (its count of accepted goals does not move, no target for them).
    let intruders = [
        ("plain", SecurityEnv::default()),
        ("rogue", secure_env(&rogue)),
    ];
    for (i, (label, sec)) in intruders.iter().enumerate() {
        let mut intruder = client("intruder", domain, "/operator", sec).unwrap();
        let n = states_read(&mut intruder, Duration::from_secs(6));
        assert_eq!(n, 0, "the {label} participant read {n} states");
        let values = [1.20, 0.70 + 0.02 * i as f64, 0.50];
        let own_targets = intruder.subscription::<Target>(&topics::TARGET).unwrap();
        let own_goals = intruder.publisher::<Goal>(&topics::GOAL).unwrap();
        assert!(
            !goal_answered(&own_goals, &own_targets, values, Duration::from_secs(5)),
            "the {label} participant got an answer"
        );
        // The aimer answers the operator's goal on every step: read what
        // came since, for a second.
        let mut seen = false;
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(1) {
            if let Some(Ok((target, _))) = take_timeout(&targets, Duration::from_millis(50)) {
                seen |= same_goal(&target, values);
            }
        }
        assert!(!seen, "the aimer aimed at the {label} participant's goal");
        phase(label);
        let now = accepted(&mut diag);
        assert_eq!(
            now, before,
            "the aimer accepted goals from the {label} participant"
        );
    }

    phase("intruders refused");
    // The suite still serves the authorised participants.
    assert!(
        states_read(&mut observer, Duration::from_secs(3)) > 10,
        "the read-only observer reads no states after the intruders"
    );
    assert!(
        goal_answered(
            &goals,
            &targets,
            [1.25, 0.75, 0.50],
            Duration::from_secs(30)
        ),
        "the authorised goal after the intruders was not answered\n{}",
        logs(&nodes)
    );
    for p in nodes.iter_mut() {
        assert!(p.alive(), "{} died:\n{}", p.name, p.log());
    }
}

/// `ROS_SECURITY_STRATEGY=Enforce` with an enclave that has no files: the
/// node refuses to start and names what is missing; `Permissive` warns and
/// runs without security.
#[test]
fn enforce_refuses_a_node_without_credentials_and_permissive_warns() {
    let domain = domain_id();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ks = d.join("keystore");
    keystore(&ks, &["/someone_else"]);
    let ks_s = ks.display().to_string();
    let mut enforce = Proc::start_env(
        PQM,
        domain,
        d,
        "enforce",
        &[],
        &[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_STRATEGY", "Enforce"),
            ("ROS_SECURITY_KEYSTORE", &ks_s),
        ],
    );
    let status = enforce
        .wait(Duration::from_secs(20))
        .expect("still running");
    assert!(!status.success());
    let log = enforce.log();
    assert!(
        log.contains("enclave /pqm_node") && log.contains("cert.pem") && log.contains("Enforce"),
        "{log}"
    );
    let mut permissive = Proc::start_env(
        PQM,
        domain,
        d,
        "permissive",
        &[],
        &[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", &ks_s),
        ],
    );
    let t = Instant::now();
    while !permissive.log().contains("started") && t.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(100));
    }
    let log = permissive.log();
    assert!(permissive.alive(), "{log}");
    assert!(log.contains("WITHOUT security"), "{log}");
}
