//! `pqm replay`: run a Fetch environment from a saved state through a list
//! of actions and print every step as one JSON object, for checks against
//! other simulators (e.g. the Python reference env).

use anyhow::{bail, Context, Result};
use clap::Args;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel, FetchState, RewardType};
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
    /// JSON file with a list of 4-float actions [dx, dy, dz, gripper], or
    /// an object {"dtype": "float32" | "float64", "actions": [...]} that
    /// names their precision.
    #[arg(long)]
    pub actions: PathBuf,
    /// Precision of the actions, as the array handed to gymnasium's
    /// `env.step` would have it: `float32` (a PyTorch policy's output, what
    /// `/pqm/action` carries) is clipped and scaled in float32, `float64`
    /// in float64. Default: the file's "dtype", else float64.
    #[arg(long, value_enum)]
    pub dtype: Option<Dtype>,
    /// Folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
    /// Reward reported: `sparse` (0 within 0.05 m of the goal, else -1) or
    /// `dense` (minus the distance).
    #[arg(long, value_enum, default_value = "sparse")]
    pub reward: RewardArg,
}

/// The precision of replayed actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Dtype {
    Float32,
    Float64,
}

impl Dtype {
    /// As numpy and the actions file spell it.
    fn name(self) -> &'static str {
        match self {
            Self::Float32 => "float32",
            Self::Float64 => "float64",
        }
    }
}

/// ACTIONS.json: a bare list, or a list with its precision.
#[derive(serde::Deserialize)]
#[serde(untagged)]
enum ActionsFile {
    Bare(Vec<Vec<f64>>),
    Typed {
        dtype: Dtype,
        actions: Vec<Vec<f64>>,
    },
}

/// The actions and their precision: the flag's and the file's must agree
/// where both are given.
fn actions_and_dtype(file: ActionsFile, flag: Option<Dtype>) -> Result<(Vec<Vec<f64>>, Dtype)> {
    match (file, flag) {
        (ActionsFile::Bare(actions), flag) => Ok((actions, flag.unwrap_or(Dtype::Float64))),
        (ActionsFile::Typed { dtype, actions }, None) => Ok((actions, dtype)),
        (ActionsFile::Typed { dtype, actions }, Some(flag)) if flag == dtype => Ok((actions, dtype)),
        (ActionsFile::Typed { dtype, .. }, Some(flag)) => bail!(
            "--dtype {} contradicts the actions file's \"dtype\": \"{}\"; give one or make them agree",
            flag.name(),
            dtype.name()
        ),
    }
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
    let task = FetchModel::parse(&args.env)?;
    let state: FetchState = read_json(&args.state, "state")?;
    let (actions, dtype) = actions_and_dtype(read_json(&args.actions, "actions")?, args.dtype)?;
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
        let step = match dtype {
            Dtype::Float64 => env.step_f64(a)?,
            // Rounded to the nearest float32, as `np.float32(x)` does.
            Dtype::Float32 => env.step_f32(&a.iter().map(|&x| x as f32).collect::<Vec<_>>())?,
        };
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
