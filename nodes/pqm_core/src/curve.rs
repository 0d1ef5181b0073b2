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
    /// Mean metric (PQM), Q (DQN) or critic (DDPG) loss of the epoch's steps.
    pub value_loss: f64,
    /// Mean aimer loss (PQM).
    pub aimer_loss: f64,
    /// Mean actor loss (continuous PQM, DDPG; 0 in curves written before
    /// it was recorded, where DDPG's stood in `aimer_loss`).
    #[serde(default)]
    pub actor_loss: f64,
    pub wall_s: f64,
}

/// The CSV header, in column order.
pub const CSV_HEADER: &str =
    "epoch,env_steps,opt_steps,success_rate,median_time_to_goal,value_loss,aimer_loss,actor_loss,wall_s";

/// The header of curves written before the actor loss was recorded (still read).
pub const CSV_HEADER_V1: &str =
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
            "{},{},{},{:.4},{:.2},{:.6},{:.6},{:.6},{:.3}\n",
            r.epoch,
            r.env_steps,
            r.opt_steps,
            r.success_rate,
            r.median_time_to_goal,
            r.value_loss,
            r.aimer_loss,
            r.actor_loss,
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
    let with_actor = match lines.next() {
        Some(CSV_HEADER) => true,
        Some(CSV_HEADER_V1) => false,
        _ => {
            return Err(CurveError::Header {
                path: path.to_path_buf(),
            })
        }
    };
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
                actor_loss: if with_actor { num(7)? } else { 0.0 },
                wall_s: num(if with_actor { 8 } else { 7 })?,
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
            actor_loss: -2.25,
            wall_s: 0.125,
        };
        let records = vec![rec(1, 0.1), rec(2, 0.92), rec(3, 0.9)];
        write_csv(&path, &records).unwrap();
        assert_eq!(read_csv(&path).unwrap(), records);
        // A curve of the first format (no actor loss) still reads.
        let old = dir.path().join("old.csv");
        std::fs::write(
            &old,
            format!("{CSV_HEADER_V1}\n3,30,120,0.9,7.5,0.25,1.5,0.125\n"),
        )
        .unwrap();
        let back = read_csv(&old).unwrap();
        assert_eq!(
            (back[0].epoch, back[0].actor_loss, back[0].wall_s),
            (3, 0.0, 0.125)
        );
        std::fs::write(&old, "epoch,success\n1,0.5\n").unwrap();
        assert!(read_csv(&old).unwrap_err().to_string().contains("header"));
        assert_eq!(epochs_to_reach(&records, 0.9), Some(2));
        assert_eq!(epochs_to_reach(&records, 0.95), None);
        assert_eq!(median_time_to_goal([Some(3), None, Some(1)], 15), 3.0);
        assert_eq!(
            median_time_to_goal([Some(2), None, Some(4), Some(0)], 15),
            3.0
        );
    }
}
