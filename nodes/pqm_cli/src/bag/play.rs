//! `pqm bag play`: republishes a bag's messages with their recorded timing
//! (scaled by `--rate`) and each topic's recorded QoS, as `ros2 bag play`
//! does: recorded goals drive a running suite, a recorded
//! `/pqm/transitions` feeds a trainer.

use super::metadata::QosYaml;
use super::types::{self, Spout};
use super::Bag;
use anyhow::{bail, Result};
use clap::Args;
use pqm_msgs::rosgraph_msgs::Clock;
use ros2_client::qos::{Durability, History, QosProfile, Reliability};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Args)]
pub struct PlayArgs {
    /// The bag folder (or its .mcap file).
    pub bag: PathBuf,
    /// Playback speed: 2 plays twice as fast.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Only these topics (default: every topic of the bag).
    #[arg(long, num_args = 1..)]
    pub topics: Vec<String>,
    /// Play again from the start until Ctrl-C.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Publish /clock from the bag's time (40 Hz) instead of the recorded
    /// /clock, so use_sim_time nodes follow the playback.
    #[arg(long)]
    pub clock: bool,
    /// Seconds to wait for each topic's readers before the first message.
    #[arg(long, default_value_t = 2.0)]
    pub wait: f64,
    #[command(flatten)]
    pub dds: crate::ros::DdsArgs,
}

/// The writer QoS that offers what the recorded writer offered.
fn writer_qos(q: &QosYaml) -> QosProfile {
    let mut p = pqm_nodes::topics::reliable(q.depth.max(1));
    if !q.reliable() {
        p.reliability = Reliability::BestEffort;
    }
    if q.transient_local() {
        p.durability = Durability::TransientLocal;
    }
    if q.history == "keep_all" {
        p.history = History::KeepAll;
    }
    p
}

/// How long the player stays after its last message.
const LINGER: Duration = Duration::from_secs(1);

/// Period of `/clock` with `--clock` (rosbag2's default 40 Hz).
const CLOCK_PERIOD: Duration = Duration::from_millis(25);

pub fn run(args: PlayArgs) -> Result<()> {
    if !(args.rate.is_finite() && args.rate > 0.0) {
        bail!("--rate must be positive, got {}", args.rate);
    }
    let bag = Bag::open(&args.bag)?;
    let selected: Vec<usize> = if args.topics.is_empty() {
        (0..bag.topics.len())
            .filter(|&i| !(args.clock && bag.topics[i].name == "/clock"))
            .collect()
    } else {
        args.topics
            .iter()
            .map(|t| bag.topic(t))
            .collect::<Result<_, _>>()?
    };
    for &i in &selected {
        bag.check_schema(i)?;
    }
    let mut node = crate::ros::client("pqm_bag_play", &args.dds)?;
    let mut spouts: Vec<Option<Box<dyn Spout>>> = (0..bag.topics.len()).map(|_| None).collect();
    for &i in &selected {
        let t = &bag.topics[i];
        let short = types::short_type_name(&t.type_name);
        spouts[i] = Some(types::spout(
            &mut node,
            &t.name,
            &short,
            &writer_qos(&t.qos),
        )?);
    }
    let clock = match args.clock {
        true => Some(node.publisher_named::<Clock>("/clock", &pqm_nodes::topics::CLOCK.writer)?),
        false => None,
    };
    let names: Vec<&str> = selected
        .iter()
        .map(|&i| bag.topics[i].name.as_str())
        .collect();
    wait_for_readers(&node, &names, Duration::from_secs_f64(args.wait.max(0.0)));
    let mut published = vec![0u64; bag.topics.len()];
    loop {
        play_once(&bag, &spouts, &node, &args, clock.as_ref(), &mut published)?;
        if !args.repeat || !node.running() {
            break;
        }
    }
    // Reliable samples still in flight reach their readers only while the
    // writer lives: linger before the participant goes.
    std::thread::sleep(LINGER);
    for (i, t) in bag.topics.iter().enumerate() {
        if spouts[i].is_some() {
            println!("{}  {}  {} published", t.name, t.type_name, published[i]);
        }
    }
    Ok(())
}

/// Waits until every topic has a reader, or `wait` passed: volatile
/// readers miss what is sent before they match.
fn wait_for_readers(node: &pqm_nodes::runtime::node::RosNode, topics: &[&str], wait: Duration) {
    let started = Instant::now();
    while started.elapsed() < wait && node.running() {
        if topics.iter().all(|t| node.discovered_readers(t) > 0) {
            std::thread::sleep(Duration::from_millis(200));
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// One pass over the bag, each message at its recorded offset from the
/// first over `--rate`.
fn play_once(
    bag: &Bag,
    spouts: &[Option<Box<dyn Spout>>],
    node: &pqm_nodes::runtime::node::RosNode,
    args: &PlayArgs,
    clock: Option<&pqm_nodes::Publisher<Clock>>,
    published: &mut [u64],
) -> Result<()> {
    let Some(first) = bag.messages.iter().map(|m| m.log_ns).min() else {
        return Ok(());
    };
    let started = Instant::now();
    let mut next_clock = Duration::ZERO;
    for m in &bag.messages {
        let Some(spout) = &spouts[m.topic] else {
            continue;
        };
        let due = Duration::from_secs_f64((m.log_ns - first) as f64 * 1e-9 / args.rate);
        while started.elapsed() < due && node.running() {
            if let Some(c) = clock.filter(|_| started.elapsed() >= next_clock) {
                let bag_ns = first + (started.elapsed().as_secs_f64() * args.rate * 1e9) as u64;
                let _ = c.publish(Clock {
                    clock: pqm_msgs::builtin_interfaces::Time::from_nanos(bag_ns),
                });
                next_clock += CLOCK_PERIOD;
            }
            // The time may have passed `due` since the check above.
            let left = due.saturating_sub(started.elapsed());
            std::thread::sleep(left.min(Duration::from_millis(5)));
        }
        if !node.running() {
            break;
        }
        spout.publish(&m.data)?;
        published[m.topic] += 1;
    }
    Ok(())
}
