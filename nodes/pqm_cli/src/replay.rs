//! `pqm replay`: run a Fetch environment from a saved state through a list
//! of actions and print every step as one JSON object, for checks against
//! other simulators (e.g. the Python reference env).

use anyhow::{bail, Context, Result};
use clap::Args;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchState, FetchTask, RewardType};
use std::io::Write;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Environment: fetch-reach, fetch-push, fetch-slide or fetch-pick-and-place.
    #[arg(long)]
    pub env: String,
    /// JSON file {"qpos": [...], "qvel": [...], "time": t, "goal": [x, y, z]}
    /// (optionally "mocap_pos", "mocap_quat"), as read from an env after reset.
    #[arg(long)]
    pub state: PathBuf,
    /// JSON file with a list of 4-float actions [dx, dy, dz, gripper].
    #[arg(long)]
    pub actions: PathBuf,
    /// Folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
    /// Reward reported: `sparse` (0 within 0.05 m of the goal, else -1) or
    /// `dense` (minus the distance).
    #[arg(long, value_enum, default_value = "sparse")]
    pub reward: RewardArg,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum RewardArg {
    Sparse,
    Dense,
}

fn read_json<T: serde::de::DeserializeOwned>(path: &PathBuf, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the {what} file {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{} is not a valid {what} file", path.display()))
}

pub fn run(args: ReplayArgs) -> Result<()> {
    let task = FetchTask::parse(&args.env)?;
    let state: FetchState = read_json(&args.state, "state")?;
    let actions: Vec<Vec<f64>> = read_json(&args.actions, "actions")?;
    for (i, a) in actions.iter().enumerate() {
        if a.len() != 4 {
            bail!(
                "actions[{i}] has length {}, expected 4 ([dx, dy, dz, gripper])",
                a.len()
            );
        }
        if a.iter().any(|x| !x.is_finite()) {
            bail!("actions[{i}] holds NaN or infinite values; refusing to simulate them");
        }
    }
    let assets = find_assets(args.assets.as_deref())?;
    let mut env = FetchEnv::new(task, &assets)?;
    env.set_reward_type(match args.reward {
        RewardArg::Sparse => RewardType::Sparse,
        RewardArg::Dense => RewardType::Dense,
    });
    env.set_state(&state)
        .with_context(|| format!("state file {}", args.state.display()))?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for (i, a) in actions.iter().enumerate() {
        let step = env.step_f64(a)?;
        if let Some(reason) = &step.unstable {
            out.flush()?;
            bail!("the simulation became unstable at step {i}: {reason}; replay stopped");
        }
        serde_json::to_writer(&mut out, &step)?;
        out.write_all(b"\n")?;
    }
    out.flush()?;
    Ok(())
}
