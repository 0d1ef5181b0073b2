//! `pqm evaluate`: the success rate of a trained Fetch run on many fresh
//! greedy episodes, with its 95 % interval — the training curve's 10 test
//! episodes per epoch cannot tell 0.8 from 0.9.

use anyhow::{bail, Context, Result};
use clap::Args;
use pqm_core::curve::median_time_to_goal;
use pqm_core::eval::{greedy_episodes, wilson_interval};
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
use pqm_envs::GoalEnv;
use rand::SeedableRng;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// A Fetch run folder written by `pqm train` or trainer_node (holds
    /// model/config.yaml and model/weights.safetensors); PQM or DDPG.
    #[arg(long)]
    pub run: PathBuf,
    /// Environment to evaluate on (default: the one the run trained on).
    /// A PQM trained with several tasks' aimers uses this task's aimer.
    #[arg(long)]
    pub env: Option<String>,
    /// Of a run on one arm serving several tasks (`pqm train --tasks`), the
    /// task whose goals the episodes draw and whose aimer acts (required
    /// there; the error lists the run's tasks).
    #[arg(long)]
    pub task: Option<String>,
    /// Number of greedy test episodes (no exploration).
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// Seed of the episodes' initial states and goals.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Hold the arm still (no gripper motion, the policy's finger command
    /// kept) at every step where the goal already holds, instead of acting
    /// on the policy. Ours, not the paper's: it separates "gets the object
    /// there" from "leaves it there"; the training curves never use it.
    #[arg(long)]
    pub hold_at_goal: bool,
    /// Folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
    /// Also write one row per episode to this CSV file: whether it started
    /// at the goal, the step it first reached it (empty: never), success at
    /// the last step, unstable, then the goal and the achieved goal at the
    /// start and at the end on the task's coordinates (`goal_0`,
    /// `start_0`, `end_0`, ...), and a PQM's aimer's target from the start
    /// and from the end state on them (`aim_start_0`, `aim_end_0`, ...;
    /// empty for DDPG): where the misses are, and where it aimed.
    #[arg(long, value_name = "FILE")]
    pub episodes_csv: Option<PathBuf>,
}

/// How far (m) above the object's start a goal must be to count as one in
/// the air: farther than the success tolerance (0.05 m), so only a lifted
/// object meets it (pick-and-place draws half of its goals up to 0.45 m
/// above the table).
const AIR_GOAL_M: f32 = 0.05;

/// A trained Fetch run opened for greedy episodes: its configuration, the
/// environment it is played on, and its agent with that task's aimer.
pub struct FetchRun {
    pub trained: pqm_core::continuous::ContinuousTrainConfig,
    pub env_name: String,
    pub env: FetchEnv,
    pub agent: Box<dyn pqm_core::continuous::ContinuousAgent>,
}

/// Opens `run` (PQM or DDPG) on `env` (default: the environment it
/// trained on; one of its own environments only).
pub fn open_fetch_run(
    run: &Path,
    env: Option<&str>,
    task: Option<&str>,
    assets: Option<&Path>,
) -> Result<FetchRun> {
    let trained = pqm_core::continuous::trainer::read_run_config(run)?;
    if !trained.tasks.is_empty() {
        return open_multitask_run(run, trained, env, task, assets);
    }
    if let Some(task) = task {
        bail!(
            "--task {task}: run {} serves one task (its environment's); --task picks a task of a run trained with --tasks",
            run.display()
        );
    }
    let env_name = env.map_or(trained.env.clone(), str::to_string);
    let task = FetchModel::parse(&env_name)?;
    let tasks = pqm_nodes::serving::model::trained_envs(&trained);
    if !tasks.contains(&env_name) {
        bail!(
            "run {} was trained on {}, not {env_name}: a run is evaluated on its own environments",
            run.display(),
            tasks.join(", ")
        );
    }
    let env = FetchEnv::new(task, &find_assets(assets)?)?;
    load_on(run, trained, env, env_name, task.space_name())
}

/// `run`'s agent with `aimer_task`'s aimer, for episodes of `env`.
fn load_on(
    run: &Path,
    trained: pqm_core::continuous::ContinuousTrainConfig,
    env: FetchEnv,
    env_name: String,
    aimer_task: &str,
) -> Result<FetchRun> {
    let facts = pqm_core::continuous::EnvFacts::of_env(&env, &trained.env)?;
    let agent = pqm_core::continuous::trainer::load_run_agent(
        run,
        &trained,
        aimer_task,
        &facts,
        &candle_core::Device::Cpu,
    )
    .with_context(|| format!("cannot load run {} ({aimer_task})", run.display()))?;
    Ok(FetchRun {
        trained,
        env_name,
        env,
        agent,
    })
}

/// [`open_fetch_run`] for a run on one arm serving several tasks: the arm
/// taking `task`'s goals, and that task's aimer.
fn open_multitask_run(
    run: &Path,
    trained: pqm_core::continuous::ContinuousTrainConfig,
    env: Option<&str>,
    task: Option<&str>,
    assets: Option<&Path>,
) -> Result<FetchRun> {
    let names: Vec<&str> = trained.tasks.iter().map(|s| s.name.as_str()).collect();
    let Some(task) = task else {
        bail!(
            "run {} serves the tasks {}: say which with --task",
            run.display(),
            names.join(", ")
        );
    };
    let Some(space) = trained.tasks.iter().find(|s| s.name == task) else {
        bail!(
            "--task {task}: run {} serves {}, not {task}",
            run.display(),
            names.join(", ")
        );
    };
    if let Some(e) = env.filter(|e| *e != trained.env) {
        bail!(
            "--env {e}: run {} is an arm of {}",
            run.display(),
            trained.env
        );
    }
    let model = FetchModel::parse(&trained.env)?;
    let env = FetchEnv::with_goal_space(model, space.clone(), &find_assets(assets)?)?;
    let env_name = format!("{} ({task})", trained.env);
    load_on(run, trained, env, env_name, task)
}

/// Pick-and-place: the success on goals this far above the object's start
/// (they need it lifted) apart from the others (pushing it along the table
/// can meet them). Object goals only: a reach goal's height is the gripper's.
fn print_lifted(outcomes: &[pqm_core::eval::EpisodeOutcome], indices: &[usize], success: usize) {
    let n = outcomes.len();
    let object_goal = indices == [3, 4, 5];
    let lifted = |o: &&pqm_core::eval::EpisodeOutcome| {
        object_goal && o.goal[2] - o.start[indices[2]] > AIR_GOAL_M
    };
    let air: Vec<_> = outcomes.iter().filter(lifted).collect();
    if !air.is_empty() {
        let air_success = air.iter().filter(|o| o.success).count();
        let table = n - air.len();
        let table_success = success - air_success;
        let (alo, ahi) = wilson_interval(air_success, air.len());
        let (tlo, thi) = wilson_interval(table_success, table);
        println!(
            "  goals more than {:.0} cm above the object's start: {air_success}/{} = {:.3} (95% interval {alo:.3}-{ahi:.3}); the other goals: {table_success}/{table} = {:.3} ({tlo:.3}-{thi:.3})",
            AIR_GOAL_M * 100.0,
            air.len(),
            air_success as f64 / air.len() as f64,
            table_success as f64 / table.max(1) as f64
        );
    }
}

pub fn run(args: EvaluateArgs) -> Result<()> {
    crate::set_compute_threads(1);
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let FetchRun {
        trained,
        env_name,
        mut env,
        agent,
    } = open_fetch_run(
        &args.run,
        args.env.as_deref(),
        args.task.as_deref(),
        args.assets.as_deref(),
    )?;
    let indices = env.task().indices.clone();
    let bar = indicatif::ProgressBar::new(args.episodes as u64).with_style(
        indicatif::ProgressStyle::with_template("evaluating {bar:30} {pos}/{len} episodes {eta}")
            .expect("valid template"),
    );
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let mut outcomes = Vec::with_capacity(args.episodes);
    for _ in 0..args.episodes {
        outcomes.extend(greedy_episodes(
            agent.as_ref(),
            &mut env,
            1,
            args.hold_at_goal,
            &mut rng,
        )?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let n = outcomes.len();
    let count = |f: &dyn Fn(&pqm_core::eval::EpisodeOutcome) -> bool| {
        outcomes.iter().filter(|o| f(o)).count()
    };
    let success = count(&|o| o.success);
    let at_start = count(&|o| o.started_at_goal);
    let moving: Vec<_> = outcomes.iter().filter(|o| !o.started_at_goal).collect();
    let reached = moving.iter().filter(|o| o.first_reached.is_some()).count();
    let moved_success = moving.iter().filter(|o| o.success).count();
    let unstable = count(&|o| o.unstable);
    let (lo, hi) = wilson_interval(success, n);
    let (mlo, mhi) = wilson_interval(moved_success, moving.len());
    let median = median_time_to_goal(outcomes.iter().map(|o| o.first_reached), env.episode_len());
    let hidden = match trained.algo {
        pqm_core::agent::ContinuousAlgo::Ddpg => &trained.ddpg.hidden,
        _ => &trained.pqm.hidden,
    };
    println!(
        "{} run {} (hidden {hidden:?}, trained on {}), {n} greedy episodes of {env_name}, seed {}{}",
        trained.algo.name(),
        args.run.display(),
        trained.env,
        args.seed,
        if args.hold_at_goal { ", holding still at the goal" } else { "" }
    );
    println!(
        "success at the last step: {success}/{n} = {:.3} (95% interval {lo:.3}-{hi:.3})",
        success as f64 / n as f64
    );
    println!(
        "  of the {} episodes not starting at the goal: {moved_success} succeed = {:.3} (95% interval {mlo:.3}-{mhi:.3}); {reached} reach the goal at some step",
        moving.len(),
        moved_success as f64 / moving.len().max(1) as f64
    );
    print_lifted(&outcomes, &indices, success);
    println!(
        "started at the goal: {at_start}; simulation unstable: {unstable}; median time to goal: {median} steps"
    );
    if let Some(path) = &args.episodes_csv {
        write_episodes_csv(path, &outcomes, &indices, agent.as_ref())?;
    }
    println!("success_rate={:.4}", success as f64 / n as f64);
    Ok(())
}

/// `--episodes-csv`: one row per episode, its goal and the achieved goal
/// at its start and end on the task's coordinates `indices`, and (a PQM)
/// where its aimer aims from the start and from the end state.
fn write_episodes_csv(
    path: &Path,
    outcomes: &[pqm_core::eval::EpisodeOutcome],
    indices: &[usize],
    agent: &dyn pqm_core::continuous::ContinuousAgent,
) -> Result<()> {
    use std::fmt::Write as _;
    let names = |prefix: &'static str| (0..indices.len()).map(move |i| format!(",{prefix}_{i}"));
    let mut text = String::from("episode,started_at_goal,first_reached,success,unstable");
    let columns = ["goal", "start", "end", "aim_start", "aim_end"];
    text.extend(columns.into_iter().flat_map(names));
    text.push('\n');
    let at = |state: &[f32]| indices.iter().map(|&i| state[i]).collect::<Vec<_>>();
    let aim = |state: &[f32], goal: &[f32]| -> Result<Vec<Option<f32>>> {
        Ok(match agent.aim(state, goal)? {
            Some(target) => at(&target).into_iter().map(Some).collect(),
            None => vec![None; indices.len()],
        })
    };
    for (k, o) in outcomes.iter().enumerate() {
        let reached = o.first_reached.map(|t| t.to_string()).unwrap_or_default();
        let _ = write!(
            text,
            "{k},{},{reached},{},{}",
            u8::from(o.started_at_goal),
            u8::from(o.success),
            u8::from(o.unstable)
        );
        let (start, end) = (at(&o.start), at(&o.end));
        let known = o.goal.iter().chain(&start).chain(&end).map(|v| Some(*v));
        let aims = aim(&o.start, &o.goal)?
            .into_iter()
            .chain(aim(&o.end, &o.goal)?);
        for v in known.chain(aims) {
            let _ = write!(text, ",{}", v.map(|v| v.to_string()).unwrap_or_default());
        }
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("--episodes-csv {}", path.display()))
}
