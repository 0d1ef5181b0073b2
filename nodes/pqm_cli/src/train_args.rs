//! `pqm train`'s arguments, grouped by what they apply to. Every default
//! shown is read from the run configurations' presets
//! ([`TrainConfig::bitflip`], [`ContinuousTrainConfig::fetch`]): a flag
//! overrides its preset and has no default of its own, so a flag that does
//! not apply to the chosen environment is refused, named.

use clap::{Args, ValueEnum};
use pqm_core::config::{BITFLIP_BITS, BITFLIP_EPOCHS};
use pqm_core::continuous::{ContinuousTrainConfig, FETCH_EPOCHS};
use pqm_core::run_folder::RunConfig;
use pqm_core::{ContinuousAlgo, DiscreteAlgo, TrainConfig};
use std::path::PathBuf;

/// Learner choice on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum AlgoArg {
    /// Planning quasi-metric with an aimer (the paper's method).
    Pqm,
    /// DQN + HER baseline (bit-flip).
    Dqn,
    /// DDPG + HER baseline (Fetch).
    Ddpg,
}

impl AlgoArg {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            AlgoArg::Pqm => "pqm",
            AlgoArg::Dqn => "dqn",
            AlgoArg::Ddpg => "ddpg",
        }
    }

    /// The bit-flip learner this names; DDPG is refused, named.
    pub fn discrete(self) -> anyhow::Result<DiscreteAlgo> {
        match self {
            AlgoArg::Pqm => Ok(DiscreteAlgo::Pqm),
            AlgoArg::Dqn => Ok(DiscreteAlgo::Dqn),
            AlgoArg::Ddpg => {
                anyhow::bail!(
                    "--algo ddpg needs continuous actions (Fetch); bit-flip takes pqm or dqn"
                )
            }
        }
    }

    /// The Fetch learner this names; DQN is refused, named.
    pub fn continuous(self) -> anyhow::Result<ContinuousAlgo> {
        match self {
            AlgoArg::Pqm => Ok(ContinuousAlgo::Pqm),
            AlgoArg::Ddpg => Ok(ContinuousAlgo::Ddpg),
            AlgoArg::Dqn => {
                anyhow::bail!(
                    "--algo dqn needs discrete actions (bit-flip); Fetch takes pqm or ddpg"
                )
            }
        }
    }
}

/// The bit-flip preset the defaults are read from.
fn bitflip() -> TrainConfig {
    TrainConfig::bitflip(BITFLIP_BITS, "first", DiscreteAlgo::Pqm, 1, BITFLIP_EPOCHS)
}

/// The Fetch preset the defaults are read from.
fn fetch() -> ContinuousTrainConfig {
    ContinuousTrainConfig::fetch_defaults()
}

/// `text` with the preset's default.
fn with_default(text: &str, default: impl std::fmt::Display) -> String {
    format!("{text} [default: {default}]")
}

/// Layer sizes as the command line writes them.
fn sizes(v: &[usize]) -> String {
    v.iter().map(usize::to_string).collect::<Vec<_>>().join(",")
}

const RUN: &str = "Run";
const BITFLIP: &str = "Bit-flip (--env bitflip)";
pub(crate) const FETCH: &str = "Fetch (--env fetch-*)";
const TASKS: &str = "Fetch PQM: one arm serving several tasks";
const OUTPUT: &str = "Output and resources";

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Environment: bitflip, fetch-reach, fetch-push, fetch-slide or
    /// fetch-pick-and-place.
    #[arg(long, default_value = "bitflip", help_heading = RUN)]
    pub env: String,
    /// Learner: `pqm` (quasi-metric + aimer), `dqn` (DQN+HER, bit-flip) or
    /// `ddpg` (DDPG+HER, Fetch).
    #[arg(long, value_enum, default_value = "pqm", help_heading = RUN)]
    pub algo: AlgoArg,
    #[arg(long, help_heading = RUN, help = format!(
        "Epochs (with --resume, the run's planned total) [default: {BITFLIP_EPOCHS} on bit-flip: 1 cycle of {} episodes and {} optimisation steps; {FETCH_EPOCHS} on Fetch: {} cycles of --episodes-per-cycle episodes and {} steps]",
        bitflip().episodes_per_epoch, bitflip().opt_steps_per_epoch,
        fetch().cycles_per_epoch, fetch().opt_steps_per_cycle))]
    pub epochs: Option<usize>,
    #[arg(long, help_heading = RUN, help = with_default("Seed of a single run", bitflip().seed))]
    pub seed: Option<u64>,
    /// Several seeds (e.g. `1,2,3`): one run each in DIR/seed<K>/, and
    /// DIR/curve.png with the mean and ±1 std bands (overrides --seed).
    #[arg(long, value_delimiter = ',', help_heading = RUN)]
    pub seeds: Option<Vec<u64>>,
    #[arg(long, help_heading = RUN, help = format!(
        "Greedy test episodes after each epoch [default: {} on bit-flip, {} on Fetch]",
        bitflip().test_episodes, fetch().test_episodes))]
    pub test_episodes: Option<usize>,
    /// Start from another PQM run's metric (transfer): a run folder written
    /// by `pqm train`; with --seeds, RUN_DIR/seed<K> is used when present.
    /// A fresh aimer is trained and the metric fine-tuned. Fetch: the
    /// critic, actor, their target networks and the input normalisers are
    /// taken (e.g. from fetch-pick-and-place into fetch-push, figure 6),
    /// with the source's --hidden sizes.
    #[arg(long, value_name = "RUN_DIR", help_heading = RUN)]
    pub transfer_from: Option<PathBuf>,
    /// Fetch: continue the run in RUN_DIR from its last epoch (networks,
    /// optimisers, normalisers, replay buffer, RNG state, curve), writing
    /// into RUN_DIR; with --seeds, RUN_DIR/seed<K> for each seed. Its
    /// environment and learner are the folder's.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["out", "transfer_from"], help_heading = RUN)]
    pub resume: Option<PathBuf>,
    /// Start from this run configuration instead of the preset: a run
    /// folder's model/config.yaml (any run's manifest: "train like that
    /// run") or a configuration's YAML, which may set what no flag does
    /// (cycles_per_epoch, replay_k, ...). The environment and learner are
    /// the file's; every flag given overrides it.
    #[arg(long, value_name = "FILE", conflicts_with = "resume", help_heading = RUN)]
    pub config: Option<PathBuf>,

    #[arg(long, help_heading = BITFLIP, help = with_default("Number of bits", BITFLIP_BITS))]
    pub bits: Option<usize>,
    #[arg(long, help_heading = BITFLIP, help = with_default(
        "Task: `first` (bits 0..n/2), `last` (bits n/2..n), or explicit bit indices such as `0,1,5`",
        bitflip().env.task))]
    pub task: Option<String>,
    #[arg(long, help_heading = BITFLIP, help = with_default(
        "Epsilon of the epsilon-greedy exploration of training episodes", bitflip().epsilon))]
    pub epsilon: Option<f64>,

    #[arg(long, help_heading = FETCH, help = with_default(
        "Episodes per cycle, run side by side (one HER-baselines worker)", fetch().episodes_per_cycle))]
    pub episodes_per_cycle: Option<usize>,
    #[arg(long, value_delimiter = ',', help_heading = FETCH, help = format!(
        "Hidden layers of critic and actor (PQM) or of both DDPG networks [default: {} for PQM, {} for DDPG]",
        sizes(&fetch().pqm.hidden), sizes(&fetch().ddpg.hidden)))]
    pub hidden: Option<Vec<usize>>,
    #[arg(long, value_delimiter = ',', help_heading = FETCH, help = with_default(
        "PQM: hidden layers of the aimer", sizes(&fetch().pqm.aimer_hidden)))]
    pub aimer_hidden: Option<Vec<usize>>,
    /// PQM: a YAML file of the PQM's hyper-parameters (the `pqm:` section of
    /// a run's config.yaml: lambda1, lambda2, max_steps, other_targets,
    /// aimer_target_weight, ...); fields it leaves out keep their defaults,
    /// unknown ones are refused. --hidden/--aimer-hidden still apply on top.
    #[arg(long, value_name = "FILE", help_heading = FETCH)]
    pub pqm_config: Option<PathBuf>,
    /// The learner settings declared in the core (--batch-size,
    /// --buffer-size, --replay-k, --moved-share, --moved-min-motion).
    #[command(flatten)]
    pub knobs: crate::knob_args::KnobArgs,
    #[arg(long, help_heading = FETCH, help = with_default(
        "Pick-and-place: share of training episodes (0..=1) that start with the object already held above the table (the HER paper's exploration aid; test episodes always start as the paper's)",
        fetch().grasped_start_share))]
    pub grasped_start: Option<f64>,
    #[arg(long, help_heading = FETCH, help = with_default(
        "Pick-and-place: the most (m, above 0.02, at most 0.45) a grasped start lifts the object: U(0.02, this); goals higher than the training data ever got are goals the metric never saw reached",
        fetch().grasped_start_max_lift))]
    pub grasped_start_max_lift: Option<f64>,
    #[arg(long, help_heading = FETCH, help = with_default(
        "Adam learning rate of every network; with --resume, a step to this rate from the run's next epoch on (recorded in config.yaml as lr_steps)",
        fetch().pqm.adam.lr))]
    pub lr: Option<f64>,
    /// Collect each cycle's episodes on a second thread while the cycle
    /// before takes its optimisation steps: both cores for one run. The
    /// episodes act with weights one cycle older than the sequential
    /// schedule's and draw from streams of the seed and the cycle, so the
    /// run is reproducible from its seed and resumes exactly, but its
    /// numbers are its own (off: the HER baselines' sequential schedule,
    /// as every earlier result). Runs at once default to one per two cores.
    #[arg(long, help_heading = FETCH)]
    pub collect_ahead: bool,
    /// PQM: each optimisation step's critic update on a second thread
    /// beside the actor's and the aimer's, which then read the critic as
    /// the step found it, not as its update left it: both cores for the
    /// optimisation steps (with --collect-ahead, both for all of it). The
    /// run is reproducible from its seed and resumes exactly, but its
    /// numbers are its own (off: the sequential order of every earlier
    /// result).
    #[arg(long, help_heading = FETCH)]
    pub parallel_updates: bool,
    /// Train from the episodes of a rosbag2 bag (its `/pqm/transitions`,
    /// as `pqm record` writes it from a training suite) instead of running
    /// the environment: each cycle takes the next --episodes-per-cycle
    /// recorded episodes (greedy test episodes left out) until none are
    /// left, then only optimises; the environment runs the tests. A
    /// single-task run; --resume reads the bag again and continues exactly.
    #[arg(long, value_name = "BAG_DIR", conflicts_with_all = ["resume", "tasks"], help_heading = FETCH)]
    pub from_bag: Option<PathBuf>,
    /// Folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long, help_heading = FETCH)]
    pub assets: Option<PathBuf>,
    /// Where the networks train: cpu, cuda or cuda:N (CUDA needs a build
    /// with `--features cuda`). Environments, replay and normalisers stay
    /// on the CPU; a resumed run may change device.
    #[arg(long, default_value = "cpu", help_heading = OUTPUT)]
    pub device: String,

    /// The tasks, each with its own aimer on the one metric and actor (e.g.
    /// `reach,push,pick_and_place` on `--env fetch-pick-and-place`, gripper
    /// free). Built-in names are `reach`, `push`, `slide`,
    /// `pick_and_place`; others come from --task-file. Every cycle runs
    /// --episodes-per-cycle episodes of each.
    #[arg(long, value_delimiter = ',', value_name = "TASK,...", help_heading = TASKS)]
    pub tasks: Option<Vec<String>>,
    /// A YAML list of task definitions (name, coordinates, region,
    /// tolerance: see params/tasks.yaml) that --tasks may name beside the
    /// built-in ones.
    #[arg(long, value_name = "FILE", requires = "tasks", help_heading = TASKS)]
    pub task_file: Option<PathBuf>,
    /// With --transfer-from: start TASK's aimer from the source run's
    /// SOURCE_TASK aimer (repeatable; a single-task source's aimer is its
    /// environment's task, e.g. `pick_and_place`).
    #[arg(long, value_name = "TASK=SOURCE_TASK", requires = "transfer_from", help_heading = TASKS)]
    pub aimer_from: Vec<String>,
    /// TASK takes N turns of every round of optimisation steps, the tasks
    /// not named one (repeatable or comma-separated; e.g.
    /// `pick_and_place=6,push=3`: of a cycle's 40 steps reach gets 4, push
    /// 12, pick-and-place 24). With --resume, a step from the run's next
    /// epoch on, recorded in config.yaml (`task_turns`).
    #[arg(long, value_name = "TASK=N", value_delimiter = ',', help_heading = TASKS)]
    pub task_turns: Vec<String>,
    /// With --transfer-from: train the aimers alone on the source's metric
    /// and actor, which never change (a new task learnt on a trained
    /// metric, as `trainer_node new_task` does online).
    #[arg(long, requires_all = ["tasks", "transfer_from"], help_heading = TASKS)]
    pub freeze_metric: bool,

    /// Output folder: curve.csv, curve.png and model/ (the checkpoint).
    #[arg(long, required_unless_present = "resume", help_heading = OUTPUT)]
    pub out: Option<PathBuf>,
    /// Runs trained at once (default: one per core a run takes, at most
    /// one per seed).
    #[arg(long, help_heading = OUTPUT)]
    pub jobs: Option<usize>,
    /// Threads of the networks' CPU kernels, for every run (1: runs side
    /// by side take a core each; 2 lets one run's matrix products use two
    /// cores, docs/BENCHMARKS.md).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=256), help_heading = OUTPUT)]
    pub threads: u16,
    /// Bit-flip: write the checkpoint every this many epochs (and at the
    /// end); Fetch runs write theirs, with the resume state, every epoch.
    #[arg(long, default_value_t = 50, help_heading = OUTPUT)]
    pub checkpoint_every: usize,

    /// The flags given on the command line, each under its help heading
    /// (from clap's matches: [`TrainArgs::given_flags`]).
    #[arg(skip)]
    pub given: Vec<GivenFlag>,
    /// The configuration read from --config ([`TrainArgs::adopt_config`]).
    #[arg(skip)]
    pub base: Option<pqm_core::run_folder::RunConfig>,
}

/// A flag given on the command line, and the `--help` heading it is under.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GivenFlag {
    pub heading: &'static str,
    pub flag: String,
}

impl TrainArgs {
    pub fn algo_name(&self) -> &'static str {
        self.algo.name()
    }

    /// The seeds to run: --seeds, else --seed, else --config's, else the
    /// preset's.
    pub fn seed_list(&self) -> Vec<u64> {
        let base = match &self.base {
            Some(RunConfig::Bitflip(c)) => c.seed,
            Some(RunConfig::Fetch(c)) => c.seed,
            None => bitflip().seed,
        };
        self.seeds
            .clone()
            .unwrap_or_else(|| vec![self.seed.unwrap_or(base)])
    }

    /// Whether `flag` (`--env`) was given on the command line.
    fn given(&self, flag: &str) -> bool {
        self.given.iter().any(|g| g.flag == flag)
    }

    /// Takes `--config FILE` as the runs' start: its environment and
    /// learner (a different `--env` given is refused, naming both), the
    /// rest as the base the flags override.
    pub fn adopt_config(&mut self, path: &std::path::Path) -> anyhow::Result<()> {
        use anyhow::Context;
        let run = pqm_core::run_folder::read_manifest_file(path)
            .with_context(|| format!("--config {}", path.display()))?
            .run
            .for_new_run();
        if self.given("--env") && self.env != run.env() {
            anyhow::bail!(
                "--env {} but --config {} is a run of {}: give one of them",
                self.env,
                path.display(),
                run.env()
            );
        }
        self.env = run.env().to_string();
        if !self.given("--algo") {
            self.algo = match &run {
                RunConfig::Bitflip(c) => match c.algo {
                    DiscreteAlgo::Pqm => AlgoArg::Pqm,
                    DiscreteAlgo::Dqn => AlgoArg::Dqn,
                },
                RunConfig::Fetch(c) => match c.algo {
                    ContinuousAlgo::Pqm => AlgoArg::Pqm,
                    ContinuousAlgo::Ddpg => AlgoArg::Ddpg,
                },
            };
        }
        self.base = Some(run);
        Ok(())
    }

    /// Takes the environment and learner of the run `--resume` continues
    /// (its folder's configuration; with --seeds, the first seed's) where
    /// --env / --algo are not given, so `pqm train --resume DIR` needs no
    /// more. A folder that cannot be read is left for the resume to report.
    pub fn adopt_resumed_run(&mut self) {
        let Some(root) = &self.resume else { return };
        let first = self.seeds.as_ref().and_then(|s| s.first().copied());
        let dir = crate::train_jobs::seed_dir(root, first.unwrap_or(0), first.is_some());
        let Ok(run) = pqm_core::continuous::trainer::read_run_config(&dir) else {
            return;
        };
        if !self.given("--env") {
            self.env = run.env;
        }
        if !self.given("--algo") {
            self.algo = match run.algo {
                ContinuousAlgo::Pqm => AlgoArg::Pqm,
                ContinuousAlgo::Ddpg => AlgoArg::Ddpg,
            };
        }
    }

    /// The flags of `pqm train` given on its command line (`matches`),
    /// with their headings, in the order `--help` lists them.
    pub fn given_flags(matches: &clap::ArgMatches) -> Vec<GivenFlag> {
        let command = <Self as Args>::augment_args(clap::Command::new("train"));
        command
            .get_arguments()
            .filter(|a| {
                matches.value_source(a.get_id().as_str())
                    == Some(clap::parser::ValueSource::CommandLine)
            })
            .filter_map(|a| {
                let heading = [RUN, BITFLIP, FETCH, TASKS, OUTPUT]
                    .into_iter()
                    .find(|h| a.get_help_heading() == Some(*h))?;
                Some(GivenFlag {
                    heading,
                    flag: format!("--{}", a.get_long()?),
                })
            })
            .collect()
    }

    /// Refuses the flags that do not apply to the chosen environment (those
    /// under the other family's `--help` headings), naming them (`fetch`: a
    /// Fetch environment).
    pub fn refuse_inapplicable(&self, fetch: bool) -> anyhow::Result<()> {
        let other: &[&str] = if fetch { &[BITFLIP] } else { &[FETCH, TASKS] };
        let wrong: Vec<&str> = self
            .given
            .iter()
            .filter(|g| other.contains(&g.heading))
            .map(|g| g.flag.as_str())
            .collect();
        if wrong.is_empty() {
            return Ok(());
        }
        let family = if fetch { "Fetch" } else { "bit-flip" };
        anyhow::bail!(
            "{} {} not apply to a {family} run (`pqm train --help` lists the flags of each)",
            wrong.join(", "),
            if wrong.len() == 1 { "does" } else { "do" }
        )
    }
}
