//! One DDS hop, measured: a `ping` process publishes `pqm/state` and waits
//! for the `pqm/action` a `pong` process answers with, through the suite's
//! own node runner, topics and QoS. The round trip is two hops, so half of it
//! is what one hop of the node suite costs (docs/BENCHMARKS.md). `--wait`
//! picks how a node waits for its next sample: `block` (the nodes' executor
//! wait, `take_timeout`) or `spin` (polling `take` with a yield for up to
//! 2 ms first).
//!
//! `--chain` replays the suite's lockstep step without its computation: the
//! `ping` process publishes state, `/clock` and `/joint_states` as
//! `fetch_sim` does, an `aimer` process answers each state with a target,
//! and a `pqm` process answers with the action once it holds both the state
//! and that step's target (`PING_EXTRAS=after|before|none` says when the
//! extra topics go out; `after` the answer, as `fetch_sim` does) (three hops, as `pqm bench suite` without
//! `act_on_latest_target`).
//!
//! `cargo run --release --example dds_ping_pong -p pqm_nodes -- [ROUNDS] [DOMAIN] [block|spin] [pair|chain]`

use anyhow::{bail, Result};
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::msg::{Action, State, Target};
use pqm_msgs::rosgraph_msgs::Clock;
use pqm_msgs::sensor_msgs::JointState;
use pqm_nodes::runtime::node::{NodeSpec, RosNode};
use pqm_nodes::runtime::take::take_timeout;
use pqm_nodes::topics;
use ros2_client::Subscription;
use std::time::{Duration, Instant};

fn spec(name: &'static str) -> NodeSpec {
    NodeSpec {
        name,
        about: "DDS ping-pong micro-benchmark",
        params: vec![],
        topics: vec![&topics::STATE, &topics::TARGET, &topics::ACTION],
    }
}

/// The next sample of `sub` within `timeout`, waiting as `spin` says.
fn next<M: 'static + serde::de::DeserializeOwned>(
    sub: &Subscription<M>,
    spin: bool,
    timeout: Duration,
) -> Option<M> {
    if spin {
        let until = Instant::now() + Duration::from_millis(2);
        while Instant::now() < until {
            if let Ok(Some((m, _))) = sub.take() {
                return Some(m);
            }
            std::thread::yield_now();
        }
    }
    match take_timeout(sub, timeout) {
        Some(Ok((m, _))) => Some(m),
        _ => None,
    }
}

/// Answers each state on `topic` with `reply(state)` until 5 s pass
/// without one (the `pong` and `aimer` roles).
fn answer<M: pqm_msgs::Message>(
    name: &'static str,
    domain: u16,
    spin: bool,
    topic: &topics::TopicSpec,
    reply: impl Fn(&State) -> M,
) -> Result<()> {
    let mut node = RosNode::start_on_domain(&spec(name), &[], Some(domain))?;
    let sub = node.subscription::<State>(&topics::STATE)?;
    let publ = node.publisher::<M>(topic)?;
    let mut idle = Instant::now();
    while idle.elapsed() < Duration::from_secs(5) {
        if let Some(s) = next(&sub, spin, Duration::from_millis(100)) {
            idle = Instant::now();
            let _ = publ.publish(reply(&s));
        }
    }
    Ok(())
}

/// Answers each state with an action of the same step.
fn pong(domain: u16, spin: bool) -> Result<()> {
    answer("pong", domain, spin, &topics::ACTION, |s| Action {
        step: s.step,
        action: vec![0.0; 4],
        ..Default::default()
    })
}

/// Answers each state with a target of the same step.
fn aimer(domain: u16, spin: bool) -> Result<()> {
    answer("aimer", domain, spin, &topics::TARGET, |s| Target {
        step: s.step,
        target_state: vec![0.0; 25],
        goal: vec![0.0; 3],
        ..Default::default()
    })
}

/// Answers each state with an action once that step's target is in.
fn pqm(domain: u16, spin: bool) -> Result<()> {
    let mut node = RosNode::start_on_domain(&spec("pqm"), &[], Some(domain))?;
    let states = node.subscription::<State>(&topics::STATE)?;
    let targets = node.subscription::<Target>(&topics::TARGET)?;
    let publ = node.publisher::<Action>(&topics::ACTION)?;
    let mut idle = Instant::now();
    let mut target_step = None;
    while idle.elapsed() < Duration::from_secs(5) {
        let Some(s) = next(&states, spin, Duration::from_millis(100)) else {
            continue;
        };
        idle = Instant::now();
        while target_step != Some(s.step) {
            match next(&targets, spin, Duration::from_millis(100)) {
                Some(t) => target_step = Some(t.step),
                None => break,
            }
        }
        let _ = publ.publish(Action {
            step: s.step,
            action: vec![0.0; 4],
            ..Default::default()
        });
    }
    Ok(())
}

fn ping(rounds: usize, domain: u16, spin: bool, chain: bool) -> Result<()> {
    let mut node = RosNode::start_on_domain(&spec("ping"), &[], Some(domain))?;
    let sub = node.subscription::<Action>(&topics::ACTION)?;
    let publ = node.publisher::<State>(&topics::STATE)?;
    let clock = node.publisher::<Clock>(&topics::CLOCK)?;
    let joints = node.publisher::<JointState>(&topics::JOINT_STATES)?;
    let start = Instant::now();
    while node.matched_readers(&publ) < if chain { 2 } else { 1 } {
        if start.elapsed() > Duration::from_secs(20) {
            bail!("pong never matched");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // As fetch_sim: `/clock` and `/joint_states` after the answer (its
    // order), before it (its order until the benchmark showed the cost), or
    // not at all; PING_EXTRAS=after|before|none.
    let extras = std::env::var("PING_EXTRAS").unwrap_or_else(|_| "after".into());
    let publish_extras = |i: usize| {
        let _ = clock.publish(Clock {
            clock: Time::from_nanos(i as u64 * 40_000_000),
        });
        let _ = joints.publish(JointState {
            name: (0..15).map(|j| format!("joint_{j}")).collect(),
            position: vec![0.0; 15],
            velocity: vec![0.0; 15],
            ..Default::default()
        });
    };
    let mut rtt = Vec::with_capacity(rounds);
    let warmup = 200;
    for i in 0..rounds + warmup {
        let t = Instant::now();
        let _ = publ.publish(State {
            step: i as u32,
            observation: vec![0.0; 25],
            achieved_goal: vec![0.0; 3],
            desired_goal: vec![0.0; 3],
            ..Default::default()
        });
        if chain && extras == "before" {
            publish_extras(i);
        }
        loop {
            match next(&sub, spin, Duration::from_secs(1)) {
                Some(a) if a.step == i as u32 => break,
                Some(_) => continue,
                None => bail!("no answer to round {i}"),
            }
        }
        if i >= warmup {
            rtt.push(t.elapsed().as_secs_f64() * 1e6);
        }
        if chain && extras == "after" {
            publish_extras(i);
        }
    }
    rtt.sort_by(f64::total_cmp);
    let q = |p: f64| rtt[((rtt.len() - 1) as f64 * p) as usize];
    println!(
        "{} extras={extras} wait={} rounds={rounds} round_trip_us median={:.0} p90={:.0} p99={:.0} max={:.0} one_hop_median_us={:.0}",
        if chain { "chain" } else { "pair" },
        if spin { "spin" } else { "block" },
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0),
        q(0.5) / 2.0
    );
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("pong") => return pong(args[2].parse()?, args[3] == "spin"),
        Some("aimer") => return aimer(args[2].parse()?, args[3] == "spin"),
        Some("pqm") => return pqm(args[2].parse()?, args[3] == "spin"),
        _ => {}
    }
    let rounds: usize = args.get(1).map_or(Ok(2000), |a| a.parse())?;
    let domain: u16 = args.get(2).map_or(Ok(91), |a| a.parse())?;
    let mode = args.get(3).cloned().unwrap_or_else(|| "block".into());
    if mode != "block" && mode != "spin" {
        bail!("--wait must be block or spin, not {mode}");
    }
    let shape = args.get(4).cloned().unwrap_or_else(|| "pair".into());
    let roles: &[&str] = match shape.as_str() {
        "pair" => &["pong"],
        "chain" => &["aimer", "pqm"],
        _ => bail!("the shape must be pair or chain, not {shape}"),
    };
    let mut children = Vec::new();
    for role in roles {
        children.push(
            std::process::Command::new(&args[0])
                .args([role.to_string(), domain.to_string(), mode.clone()])
                .spawn()?,
        );
    }
    let r = ping(rounds, domain, mode == "spin", shape == "chain");
    for mut c in children {
        let _ = c.kill();
        let _ = c.wait();
    }
    r
}
