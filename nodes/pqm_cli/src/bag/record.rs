//! `pqm record`: writes a rosbag2 bag of the live suite's topics, as
//! `ros2 bag record --storage mcap` does.
//!
//! Each topic is read with QoS its writers can serve: reliable when every
//! writer is, transient-local when every writer is (so `/tf_static` and
//! `/robot_description` are kept from before the recorder started), deep
//! enough for bursts. With no topics named, every topic discovery finds is
//! recorded, and topics appearing later join. Messages go to the MCAP file
//! as they come; a closed chunk is on disk at least once a second, so a
//! killed recorder loses at most that (`pqm bag recover` rewrites what it
//! left). Samples lost on the way are counted from each writer's sequence
//! numbers.

use super::types::{self, Tap};
use super::{BagTopic, BagWriter};
use anyhow::{bail, Context, Result};
use clap::Args;
use pqm_nodes::runtime::node::{DiscoveredTopic, RosNode};
use pqm_nodes::topics;
use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// The bag folder to create (it must not exist, or be empty).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Topics to record (e.g. /pqm/state /tf). None: every topic found,
    /// and those appearing while recording.
    pub topics: Vec<String>,
    /// Leave out the topics whose name matches this regular expression.
    #[arg(long)]
    pub exclude: Option<String>,
    /// Stop after this many seconds (default: at Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seconds to wait for a named topic's writers to be discovered.
    #[arg(long, default_value_t = 5.0)]
    pub wait: f64,
    #[command(flatten)]
    pub dds: crate::ros::DdsArgs,
}

/// Reader depth: enough for a burst of the busiest topic between polls.
const READER_DEPTH: usize = 1000;
/// How often the MCAP file's open chunk is closed and flushed.
const FLUSH_PERIOD: Duration = Duration::from_secs(1);
/// How often discovery is read again for new topics (recording all).
const DISCOVERY_PERIOD: Duration = Duration::from_secs(1);

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// What a recorded topic's writers offer, as the bag keeps it: the suite's
/// own writer profile for a suite topic, else what discovery saw.
fn offered_qos(t: &DiscoveredTopic) -> QosProfile {
    if let Some(spec) = topics::find(&t.name).filter(|s| s.type_name == t.type_name) {
        return spec.writer.clone();
    }
    let mut q = topics::reliable(10);
    if !t.reliable {
        q.reliability = Reliability::BestEffort;
    }
    if t.transient_local {
        q.durability = Durability::TransientLocal;
    }
    q
}

/// The recorder's reader QoS for a topic offered with `offered`.
fn reader_qos(offered: &QosProfile) -> QosProfile {
    let mut q = offered.clone();
    q.history = History::KeepLast {
        depth: READER_DEPTH,
    };
    if let Reliability::Reliable { .. } = q.reliability {
        q.reliability = Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(50)),
        };
    }
    q
}

/// One topic being recorded.
struct Recorded {
    tap: Box<dyn Tap>,
    index: usize,
    /// Last sequence number per writer, and samples missed in between.
    last: HashMap<ros2_client::Gid, i64>,
    lost: u64,
}

struct Recorder {
    node: RosNode,
    bag: BagWriter,
    recorded: Vec<Recorded>,
    names: Vec<String>,
    exclude: Option<regex::Regex>,
    /// Topics seen but left out, with why (reported once).
    skipped: HashMap<String, String>,
}

impl Recorder {
    /// Starts recording `t`, unless already recorded, excluded or of a
    /// type pqm cannot record (then noted once).
    fn add(&mut self, t: &DiscoveredTopic) -> Result<()> {
        if self.names.contains(&t.name) || self.skipped.contains_key(&t.name) {
            return Ok(());
        }
        if self.exclude.as_ref().is_some_and(|r| r.is_match(&t.name)) {
            self.skipped.insert(t.name.clone(), "excluded".into());
            return Ok(());
        }
        if !types::known(&t.type_name) {
            let why = format!("{}: pqm has no type for it", t.type_name);
            eprintln!("not recording {} ({why})", t.name);
            self.skipped.insert(t.name.clone(), why);
            return Ok(());
        }
        let offered = offered_qos(t);
        let tap = types::tap(&mut self.node, &t.name, &t.type_name, &reader_qos(&offered))?;
        let index = self
            .bag
            .add_topic(BagTopic::new(&t.name, &t.type_name, &offered)?)?;
        eprintln!("recording {} ({})", t.name, t.type_name);
        self.recorded.push(Recorded {
            tap,
            index,
            last: HashMap::new(),
            lost: 0,
        });
        self.names.push(t.name.clone());
        Ok(())
    }

    /// Writes every waiting sample; returns how many.
    fn drain(&mut self) -> Result<usize> {
        let mut n = 0;
        for r in &mut self.recorded {
            while let Some(s) = r.tap.take()? {
                let log = now_ns();
                self.bag
                    .write(r.index, log, s.sent_ns.unwrap_or(log), &s.data)?;
                if let Some(prev) = r.last.insert(s.writer, s.sequence) {
                    r.lost += u64::try_from(s.sequence - prev - 1).unwrap_or(0);
                }
                n += 1;
            }
        }
        Ok(n)
    }
}

/// The topics named on the command line, as discovery describes them
/// (waiting up to `wait` for each one's writers).
fn named_topics(node: &RosNode, names: &[String], wait: Duration) -> Result<Vec<DiscoveredTopic>> {
    let started = Instant::now();
    loop {
        let found = node.discovered_topics();
        let resolved: Vec<String> = names.iter().map(|n| node.resolve(n)).collect();
        let missing: Vec<&String> = resolved
            .iter()
            .filter(|n| !found.iter().any(|t| &t.name == *n))
            .collect();
        if missing.is_empty() {
            return Ok(resolved
                .iter()
                .filter_map(|n| found.iter().find(|t| &t.name == n).cloned())
                .collect());
        }
        if started.elapsed() > wait || !node.running() {
            bail!(
                "no writer of {} found in {:.0} s (topics seen: {})",
                missing
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
                wait.as_secs_f64(),
                found
                    .iter()
                    .map(|t| t.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

pub fn run(args: RecordArgs) -> Result<()> {
    let exclude = args
        .exclude
        .as_deref()
        .map(regex::Regex::new)
        .transpose()
        .context("--exclude")?;
    if args.duration.is_some_and(|d| d.is_nan() || d <= 0.0) {
        bail!("--duration must be positive");
    }
    let node = crate::ros::client("pqm_record", &args.dds)?;
    let wait = Duration::from_secs_f64(args.wait.max(0.0));
    let named = if args.topics.is_empty() {
        None
    } else {
        Some(named_topics(&node, &args.topics, wait)?)
    };
    let bag = BagWriter::create(&args.output)?;
    let mut rec = Recorder {
        node,
        bag,
        recorded: Vec::new(),
        names: Vec::new(),
        exclude,
        skipped: HashMap::new(),
    };
    if let Some(topics) = &named {
        for t in topics {
            rec.add(t)?;
        }
    }
    let started = Instant::now();
    let (mut flushed, mut discovered) = (Instant::now(), None::<Instant>);
    while rec.node.running()
        && args
            .duration
            .is_none_or(|d| started.elapsed().as_secs_f64() < d)
    {
        if named.is_none() && discovered.is_none_or(|t| t.elapsed() >= DISCOVERY_PERIOD) {
            for t in rec.node.discovered_topics() {
                rec.add(&t)?;
            }
            discovered = Some(Instant::now());
        }
        if rec.drain()? == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
        if flushed.elapsed() >= FLUSH_PERIOD {
            rec.bag.flush()?;
            flushed = Instant::now();
        }
    }
    rec.drain()?;
    report(rec, started.elapsed().as_secs_f64(), &args.output)
}

/// Closes the bag and prints what it holds: per topic the messages and
/// those lost on the way, then the bytes written per second.
fn report(rec: Recorder, seconds: f64, dir: &std::path::Path) -> Result<()> {
    let lost: Vec<u64> = rec.recorded.iter().map(|r| r.lost).collect();
    let summary = rec.bag.finish()?;
    for (t, lost) in summary.info.topics_with_message_count.iter().zip(&lost) {
        println!(
            "{}  {}  {} messages, {} lost",
            t.topic_metadata.name, t.topic_metadata.type_name, t.message_count, lost
        );
    }
    println!(
        "recorded {} messages of {} topics in {:.1} s into {} ({} bytes, {:.0} bytes/s, {} lost)",
        summary.info.message_count,
        summary.info.topics_with_message_count.len(),
        seconds,
        dir.display(),
        summary.bytes,
        summary.bytes as f64 / seconds.max(1e-9),
        lost.iter().sum::<u64>()
    );
    Ok(())
}
