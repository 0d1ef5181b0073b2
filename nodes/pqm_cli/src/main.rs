//! `pqm`: train planning quasi-metric agents and their baselines, check the
//! learned metric, and benchmark the learning core.

// No function over 80 lines (clippy.toml); clippy -D warnings makes it an error.
#![warn(clippy::too_many_lines)]

mod accuracy;
mod bag;
mod bench;
mod bench_render;
mod bench_serve;
mod bench_suite;
mod compare;
mod evaluate;
mod frames;
mod goal_action;
mod knob_args;
mod plot;
mod render;
mod replay;
mod ros;
mod study;
mod train;
mod train_args;
mod train_jobs;
mod urdf;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Multi-task RL with a planning quasi-metric (PQM): a task-agnostic
/// quasi-metric f(s, s', a) and its actor, shared by every task, and one
/// light aimer per task that picks the target state.
#[derive(Parser)]
#[command(name = "pqm", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train an agent (PQM or a baseline) and write its curve and checkpoint.
    Train(Box<train::TrainArgs>),
    /// Compare the learned metric min_a f(s, s', a) with the true distance
    /// (paper figure 4): writes a CSV and a PNG.
    MetricAccuracy(accuracy::AccuracyArgs),
    /// Success rate of a trained Fetch run (PQM or DDPG) on many fresh
    /// greedy episodes, with its 95% interval.
    Evaluate(evaluate::EvaluateArgs),
    /// Several runs' learning curves on one plot (figures 5, 6), seeds of
    /// a series as mean ±1 std, with each series' mean and best success.
    Compare(compare::CompareArgs),
    /// Benchmarks (each prints figures; the last line is `steps_per_s=<n>`).
    Bench {
        #[command(subcommand)]
        which: bench::BenchCommand,
    },
    /// Draw greedy episodes of a trained Fetch run with MuJoCo's renderer:
    /// per episode an animated GIF and a captioned contact sheet, with the
    /// goal and (PQM) the aimer's target state s'; writes render.json.
    Render(render::RenderArgs),
    /// Replay a Fetch environment from a saved state through a list of
    /// actions; prints one JSON object per step (observation, achieved_goal,
    /// desired_goal, reward, is_success, qpos).
    Replay(replay::ReplayArgs),
    /// The paper's bit-flip study (figures 3 and 4): DQN+HER and PQM on both
    /// tasks, PQM with the metric transferred from `last` to `first`, three
    /// seeds; prints a summary and its wall time.
    Study(study::StudyArgs),
    /// Publish a goal on pqm/goal (like `ros2 topic pub`) and print the
    /// aimer's target; with --follow, the arm's progress to the goal.
    Goal(ros::GoalArgs),
    /// Print a suite topic's messages as JSON lines (like `ros2 topic echo`).
    Echo(ros::EchoArgs),
    /// Print the Fetch robot's URDF, generated from the MuJoCo model the
    /// simulation loads (what fetch_sim publishes on /robot_description).
    Urdf(urdf::UrdfArgs),
    /// Record the suite's topics into a rosbag2 bag (MCAP), as `ros2 bag
    /// record --storage mcap` does: every topic found, or those named.
    Record(bag::record::RecordArgs),
    /// Read and replay rosbag2 bags: info, play, recover.
    Bag {
        #[command(subcommand)]
        which: bag::info::BagCommand,
    },
}

fn main() {
    // Like other command-line tools, end quietly when stdout is a closed
    // pipe (`pqm replay ... | head`) instead of panicking on the write.
    // SAFETY: restoring the default disposition of SIGPIPE at start-up,
    // before any thread exists.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                // RustDDS logs every entity dropped at exit: keep DDS quiet.
                .unwrap_or_else(|_| {
                    tracing_subscriber::EnvFilter::new("info,ros2_client=error,rustdds=off")
                }),
        )
        .init();
    let matches = Cli::command().get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let result = match cli.command {
        Command::Train(mut args) => {
            if let Some(("train", train)) = matches.subcommand() {
                args.given = train_args::TrainArgs::given_flags(train);
            }
            train::run(*args)
        }
        Command::MetricAccuracy(args) => accuracy::run(args),
        Command::Evaluate(args) => evaluate::run(args),
        Command::Compare(args) => compare::run(args),
        Command::Bench { which } => bench::run(which),
        Command::Study(args) => study::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Render(args) => render::run(args),
        Command::Goal(args) => ros::goal(args),
        Command::Echo(args) => ros::echo(args),
        Command::Urdf(args) => urdf::run(args),
        Command::Record(args) => bag::record::run(args),
        Command::Bag { which } => bag::info::run(which),
    };
    if let Err(err) = result {
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}

/// Sets the number of threads candle's CPU kernels use. Must run before the
/// first tensor operation.
pub(crate) fn set_compute_threads(n: usize) {
    // SAFETY-free in edition 2021; called before any thread is spawned.
    std::env::set_var("RAYON_NUM_THREADS", n.to_string());
}
