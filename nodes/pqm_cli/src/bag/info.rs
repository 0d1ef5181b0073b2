//! `pqm bag info`, `pqm bag recover` and the `pqm bag` subcommands.

use super::Bag;
use anyhow::Result;
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum BagCommand {
    /// What a bag holds, as `ros2 bag info` prints it: files, size,
    /// duration, start and end, and per topic its type, count and format.
    Info(BagDirArgs),
    /// Republish a bag with its timing and recorded QoS (`ros2 bag play`).
    Play(super::play::PlayArgs),
    /// Rewrite a bag a killed recorder left (an MCAP file cut short, no
    /// metadata.yaml): what its complete chunks hold becomes a closed bag
    /// (the damaged file kept as .mcap.damaged).
    Recover(BagDirArgs),
}

#[derive(Debug, Args)]
pub struct BagDirArgs {
    /// The bag folder (or its .mcap file).
    pub bag: PathBuf,
}

pub fn run(command: BagCommand) -> Result<()> {
    match command {
        BagCommand::Info(a) => info(&a.bag),
        BagCommand::Play(a) => super::play::run(a),
        BagCommand::Recover(a) => recover(&a.bag),
    }
}

/// A time in ns since the epoch as `YYYY-MM-DD HH:MM:SS.nnnnnnnnn` (UTC).
fn utc(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's days-to-civil.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02}.{:09}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        ns % 1_000_000_000
    )
}

fn info(dir: &Path) -> Result<()> {
    let bag = Bag::open(dir)?;
    let bytes = std::fs::metadata(&bag.storage)?.len();
    let (start, end) = (
        bag.messages.iter().map(|m| m.log_ns).min().unwrap_or(0),
        bag.messages.iter().map(|m| m.log_ns).max().unwrap_or(0),
    );
    let mut counts = vec![0u64; bag.topics.len()];
    for m in &bag.messages {
        counts[m.topic] += 1;
    }
    let file = bag
        .storage
        .file_name()
        .unwrap_or_default()
        .to_string_lossy();
    println!("Files:             {file}");
    println!("Bag size:          {:.1} KiB", bytes as f64 / 1024.0);
    println!("Storage id:        mcap");
    let distro = bag.info.as_ref().map_or("", |i| i.ros_distro.as_str());
    println!("ROS Distro:        {distro}");
    println!("Duration:          {:.9}s", (end - start) as f64 * 1e-9);
    let seconds = |ns: u64| format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000);
    println!("Start:             {} ({})", utc(start), seconds(start));
    println!("End:               {} ({})", utc(end), seconds(end));
    println!("Messages:          {}", bag.messages.len());
    for (k, (t, n)) in bag.topics.iter().zip(&counts).enumerate() {
        let head = if k == 0 {
            "Topic information: "
        } else {
            "                   "
        };
        println!(
            "{head}Topic: {} | Type: {} | Count: {n} | Serialization Format: cdr",
            t.name, t.type_name
        );
    }
    if bag.info.is_none() {
        println!("No metadata.yaml: the recorder did not close this bag; `pqm bag recover {}` rewrites it", dir.display());
    }
    if let Some(why) = &bag.truncated {
        println!("The MCAP file ends in a damaged record ({why}): the messages above are those before it");
    }
    Ok(())
}

fn recover(dir: &Path) -> Result<()> {
    let (summary, damage) = super::recover(dir)?;
    match damage {
        Some(why) => println!("the MCAP file ended in a damaged record ({why})"),
        None => println!("the MCAP file was whole"),
    }
    println!(
        "recovered {} messages of {} topics into {} ({} bytes) and wrote its metadata.yaml",
        summary.info.message_count,
        summary.info.topics_with_message_count.len(),
        dir.display(),
        summary.bytes
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn times_print_as_utc_dates() {
        assert_eq!(super::utc(0), "1970-01-01 00:00:00.000000000");
        assert_eq!(
            super::utc(1_766_358_000_123_456_789),
            "2025-12-21 23:00:00.123456789"
        );
    }
}
