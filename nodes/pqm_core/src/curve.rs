//! The learning curve: one record per epoch, written as CSV.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// What one epoch measured (success and time to goal on greedy test episodes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    pub epoch: usize,
    pub env_steps: u64,
    pub opt_steps: u64,
    pub success_rate: f64,
    /// Median over test episodes of the first step at which the goal is
    /// reached; an episode that never reaches it counts as its full length.
    pub median_time_to_goal: f64,
    pub value_loss: f64,
    pub aimer_loss: f64,
    pub wall_s: f64,
}

/// The CSV header, in column order.
pub const CSV_HEADER: &str =
    "epoch,env_steps,opt_steps,success_rate,median_time_to_goal,value_loss,aimer_loss,wall_s";

/// Why a curve file cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum CurveError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{path} has no `{CSV_HEADER}` header")]
    Header { path: std::path::PathBuf },
    #[error("{path} line {line}: bad column {column}")]
    Column {
        path: std::path::PathBuf,
        line: usize,
        column: usize,
    },
}

/// Writes a curve as CSV (atomically).
pub fn write_csv(path: &Path, records: &[EpochRecord]) -> std::io::Result<()> {
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    for r in records {
        s.push_str(&format!(
            "{},{},{},{:.4},{:.2},{:.6},{:.6},{:.3}\n",
            r.epoch,
            r.env_steps,
            r.opt_steps,
            r.success_rate,
            r.median_time_to_goal,
            r.value_loss,
            r.aimer_loss,
            r.wall_s
        ));
    }
    crate::checkpoint::write_atomic(path, s.as_bytes()).map_err(std::io::Error::other)
}

/// Reads a curve written by [`write_csv`].
pub fn read_csv(path: &Path) -> Result<Vec<EpochRecord>, CurveError> {
    let text = std::fs::read_to_string(path).map_err(|source| CurveError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text.lines();
    if lines.next() != Some(CSV_HEADER) {
        return Err(CurveError::Header {
            path: path.to_path_buf(),
        });
    }
    lines
        .enumerate()
        .map(|(i, line)| {
            let f: Vec<&str> = line.split(',').collect();
            let num = |k: usize| -> Result<f64, CurveError> {
                f.get(k)
                    .and_then(|v| v.parse::<f64>().ok())
                    .ok_or_else(|| CurveError::Column {
                        path: path.to_path_buf(),
                        line: i + 2,
                        column: k,
                    })
            };
            Ok(EpochRecord {
                epoch: num(0)? as usize,
                env_steps: num(1)? as u64,
                opt_steps: num(2)? as u64,
                success_rate: num(3)?,
                median_time_to_goal: num(4)?,
                value_loss: num(5)?,
                aimer_loss: num(6)?,
                wall_s: num(7)?,
            })
        })
        .collect()
}

/// Median time to goal over test episodes: `reached[i]` is the first step
/// at which episode `i` reached its goal; one that never did counts as
/// `episode_len`.
pub fn median_time_to_goal(
    reached: impl IntoIterator<Item = Option<usize>>,
    episode_len: usize,
) -> f64 {
    let mut times: Vec<f64> = reached
        .into_iter()
        .map(|r| r.unwrap_or(episode_len) as f64)
        .collect();
    if times.is_empty() {
        return episode_len as f64;
    }
    times.sort_by(f64::total_cmp);
    let n = times.len();
    if n % 2 == 1 {
        times[n / 2]
    } else {
        (times[n / 2 - 1] + times[n / 2]) / 2.0
    }
}

/// First epoch whose success rate reaches `threshold`.
pub fn epochs_to_reach(records: &[EpochRecord], threshold: f64) -> Option<usize> {
    records
        .iter()
        .find(|r| r.success_rate >= threshold)
        .map(|r| r.epoch)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trips_and_threshold_search_works() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.csv");
        let rec = |epoch, success_rate| EpochRecord {
            epoch,
            env_steps: 10 * epoch as u64,
            opt_steps: 40 * epoch as u64,
            success_rate,
            median_time_to_goal: 7.5,
            value_loss: 0.25,
            aimer_loss: 1.5,
            wall_s: 0.125,
        };
        let records = vec![rec(1, 0.1), rec(2, 0.92), rec(3, 0.9)];
        write_csv(&path, &records).unwrap();
        assert_eq!(read_csv(&path).unwrap(), records);
        assert_eq!(epochs_to_reach(&records, 0.9), Some(2));
        assert_eq!(epochs_to_reach(&records, 0.95), None);
        assert_eq!(median_time_to_goal([Some(3), None, Some(1)], 15), 3.0);
        assert_eq!(
            median_time_to_goal([Some(2), None, Some(4), Some(0)], 15),
            3.0
        );
    }
}
