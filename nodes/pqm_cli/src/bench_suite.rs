//! `pqm bench suite`: the node suite's latencies on loopback against the
//! same control loop in one process.
//!
//! - in process: a Fetch step (the task `--weights` was trained on) +
//!   aimer `h(s, g)` + actor `a(s, h)` per step, the networks of `--weights`, through candle (as the offline
//!   trainer's rollouts) and through the plain-array snapshot the nodes
//!   serve: steps per second; ratios are against the faster of the two;
//! - nodes: `fetch_sim` (lockstep) + `aimer_node` + `pqm_node` as separate
//!   processes on a private DDS domain: steps per second and the
//!   state-to-action latency the simulator measures (publish of state k to
//!   receipt of action k), p50/p99/max, twice: pqm_node waiting for the
//!   aimer's target of step k (the aimer on the critical path), then acting
//!   at once on the latest target (`act_on_latest_target`, at most one
//!   step old);
//!   Each with `fetch_sim` running every `--lanes` count: with several
//!   lanes, episodes run side by side and one lane's round trip overlaps
//!   another's physics (its latency then includes that wait);
//! - goal to first target: a client publishes a state, then goals, to an
//!   `aimer_node` and times each answer;
//! - serving ([`crate::bench_serve`]): fetch_sim in serve mode at 25 Hz,
//!   goals alternately on `pqm/goal` and through the goal action: the
//!   state-to-action latency while serving, goal to first target per path.
//!
//! Last line: `steps_per_s=<nodes lockstep rate, latest-target mode, last --lanes>`.

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
use pqm_envs::{Action, GoalEnv};
use pqm_msgs::msg::{Goal, State, Target};
use pqm_nodes::runtime::node::{NodeSpec, RosNode};
use pqm_nodes::runtime::take::take_timeout;
use pqm_nodes::serving::model::Model;
use pqm_nodes::topics;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Debug, Args)]
pub struct SuiteArgs {
    /// Run folder whose networks drive the arm; the benchmark runs the
    /// Fetch task it was trained on (e.g. checkpoints/fetch-push-pqm, what
    /// the suite serves by default).
    #[arg(long, default_value = "checkpoints/fetch-reach-pqm")]
    pub weights: PathBuf,
    /// Episodes of 50 steps through the nodes.
    #[arg(long, default_value_t = 20)]
    pub episodes: usize,
    /// Goals sent for the goal-to-target latency.
    #[arg(long, default_value_t = 200)]
    pub goals: usize,
    /// Goals sent to the serving arm (`mode: serve`, 25 Hz), alternately on
    /// pqm/goal and through the goal action, each pursued 1.2 s.
    #[arg(long, default_value_t = 40)]
    pub serve_goals: usize,
    /// Lane counts of `fetch_sim` to run the nodes with (episodes side by
    /// side; each in both of pqm_node's target modes).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub lanes: Vec<usize>,
    /// DDS domain used by the benchmark's nodes.
    #[arg(long, default_value_t = 97)]
    pub domain_id: u16,
    /// CPUs for the nodes (their `cpu_affinity` parameter) and for the
    /// in-process loop it is compared with, e.g. `1`; default: any CPU.
    #[arg(long, value_delimiter = ',')]
    pub cpu_affinity: Vec<usize>,
    /// CPUs for the aimer alone (default: those of `--cpu-affinity`), e.g.
    /// `--cpu-affinity 1 --aimer-cpu-affinity 0`: the simulator and
    /// pqm_node, the control path in the latest-target mode, keep CPU 1 to
    /// themselves while the aimer answers goals beside them.
    #[arg(long, value_delimiter = ',')]
    pub aimer_cpu_affinity: Vec<usize>,
    /// fetch_sim's camera rate (frames per second of wall time, rendered
    /// on their own thread; 0: off), to measure what it costs the control
    /// loop.
    #[arg(long, default_value_t = 0.0)]
    pub camera_hz: f64,
    /// CPUs of the camera's rendering thread (default: fetch_sim's).
    #[arg(long, value_delimiter = ',')]
    pub camera_cpu_affinity: Vec<usize>,
}

/// The `cpu_affinity:=[..]` override for a list of CPUs; `None` for none.
fn affinity_param(cpus: &[usize]) -> Option<String> {
    if cpus.is_empty() {
        return None;
    }
    let list: Vec<String> = cpus.iter().map(usize::to_string).collect();
    Some(format!("cpu_affinity:=[{}]", list.join(",")))
}

pub(crate) fn quantiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.99), q(1.0))
}

pub(crate) fn field(log: &str, key: &str) -> Option<f64> {
    let line = log
        .lines()
        .rev()
        .find(|l| l.contains("state-to-action summary"))?;
    let rest = &line[line.find(&format!("{key}="))? + key.len() + 1..];
    rest.trim_start_matches('"')
        .split(['"', ' '])
        .next()?
        .parse()
        .ok()
}

/// The in-process loop's rate (step + aim + act), the faster of candle and
/// the nodes' plain arrays, with each one's single-sample inference times.
fn in_process(
    model: &Model,
    env: &mut FetchEnv,
    rng: &mut ChaCha8Rng,
    episodes: usize,
) -> Result<f64> {
    let steps = episodes * 50;
    let fast = model.fast();
    let mut best = 0.0;
    for (how, dense) in [("candle", false), ("plain arrays, as the nodes", true)] {
        let mut inference = Vec::with_capacity(steps);
        let t0 = Instant::now();
        for _ in 0..episodes {
            let (mut s, g) = env.reset(rng);
            for _ in 0..50 {
                let t = Instant::now();
                let a = if dense {
                    fast.act_toward(&s, &fast.aim(&s, &g))
                } else {
                    model.agent().act_toward(&s, &model.agent().aim(&s, &g)?)?
                };
                inference.push(t.elapsed().as_secs_f64() * 1e6);
                s = env.step(&Action::Continuous(a))?.state;
            }
        }
        let rate = steps as f64 / t0.elapsed().as_secs_f64();
        let (i50, i99, imax) = quantiles(inference);
        println!(
            "single-sample aimer + actor inference ({how}): p50 {i50:.0} us, p99 {i99:.0} us, max {imax:.0} us"
        );
        println!("in-process loop (step + aim + act, {how}): {rate:.0} steps/s");
        // The ratio is against the faster loop.
        best = f64::max(best, rate);
    }
    Ok(best)
}

/// The node binaries beside this one, started pinned as asked, each
/// logging into a temporary folder.
pub(crate) struct Nodes {
    bin: PathBuf,
    logs: tempfile::TempDir,
    pub(crate) domain_id: u16,
    affinity: Option<String>,
    aimer_affinity: Option<String>,
}

impl Nodes {
    pub(crate) fn spawn(&self, name: &str, extra: &[&str]) -> Result<std::process::Child> {
        let log = std::fs::File::create(self.logs.path().join(format!("{name}.log")))?;
        let mut cmd = Command::new(self.bin.join(name));
        cmd.arg("--ros-args").args(extra);
        let pin = if name == "aimer_node" {
            &self.aimer_affinity
        } else {
            &self.affinity
        };
        if let Some(a) = pin {
            cmd.args(["-p", a]);
        }
        cmd.env("ROS_DOMAIN_ID", self.domain_id.to_string())
            .stdout(Stdio::null())
            .stderr(log);
        cmd.spawn().with_context(|| {
            format!(
                "cannot start {} (build it: cargo build --release -p pqm_nodes)",
                self.bin.join(name).display()
            )
        })
    }

    pub(crate) fn log(&self, name: &str) -> Result<String> {
        Ok(std::fs::read_to_string(
            self.logs.path().join(format!("{name}.log")),
        )?)
    }
}

/// Stops a node as SIGTERM does.
pub(crate) fn stop(child: &mut std::process::Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let _ = child.wait();
}

/// One lockstep training run through the nodes (fetch_sim with `lanes`,
/// pqm_node with `pqm_extra`, the running aimer); its steps per second and
/// state-to-action latencies printed. Returns the rate.
fn through_nodes(
    nodes: &Nodes,
    sim_params: &[&str],
    pqm_params: &[&str],
    title: &str,
    in_process: f64,
) -> Result<f64> {
    let mut pqm = nodes.spawn("pqm_node", pqm_params)?;
    std::thread::sleep(Duration::from_secs(2));
    let mut sim = nodes.spawn("fetch_sim", sim_params)?;
    let status = sim.wait()?;
    stop(&mut pqm);
    let log = nodes.log("fetch_sim")?;
    if !status.success() {
        bail!("fetch_sim failed:\n{log}");
    }
    let (Some(r), Some(p50), Some(p99), Some(max)) = (
        field(&log, "steps_per_s"),
        field(&log, "latency_p50_us"),
        field(&log, "latency_p99_us"),
        field(&log, "latency_max_us"),
    ) else {
        bail!("no state-to-action summary in the simulator's log:\n{log}");
    };
    println!(
        "{title}: {r:.0} steps/s = {:.2} x in-process",
        r / in_process
    );
    if let Some(line) = log.lines().rev().find(|l| l.contains("camera summary")) {
        let frames = line
            .split_whitespace()
            .filter(|w| w.starts_with("camera_frames"))
            .collect::<Vec<_>>();
        println!("  camera: {}", frames.join(" "));
    }
    // With several lanes an action may also wait while another lane steps.
    println!("  state-to-action latency: p50 {p50:.0} us, p99 {p99:.0} us, max {max:.0} us");
    // Each episode's first action also waits for the aimer's answer to
    // the new goal; the other 49 are the steady control loop.
    if let (Some(s50), Some(s99), Some(smax)) = (
        field(&log, "steady_p50_us"),
        field(&log, "steady_p99_us"),
        field(&log, "steady_max_us"),
    ) {
        println!("  without each episode's first step: p50 {s50:.0} us, p99 {s99:.0} us, max {smax:.0} us");
    }
    Ok(r)
}

/// Goal to first target against the running aimer: `goals` timed goals
/// (the first answers also wait for discovery and are not timed).
fn goal_latency(
    env: &mut FetchEnv,
    rng: &mut ChaCha8Rng,
    task_name: &str,
    goals: usize,
    domain_id: u16,
) -> Result<Vec<f64>> {
    std::env::set_var("ROS_DOMAIN_ID", domain_id.to_string());
    let spec = NodeSpec {
        name: "pqm_bench",
        about: "benchmark client",
        params: vec![],
        topics: vec![],
    };
    let mut client = RosNode::start(&spec, &[])?;
    let state_pub = client.publisher::<State>(&topics::STATE)?;
    let goal_pub = client.publisher::<Goal>(&topics::GOAL)?;
    let target_sub = client.subscription::<Target>(&topics::TARGET)?;
    let (s, g) = env.reset(rng);
    let state = State {
        episode: 1,
        observation: s,
        ..Default::default()
    };
    let mut lat = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut i = 0usize;
    while lat.len() < goals && Instant::now() < deadline {
        i += 1;
        let _ = state_pub.publish(state.clone());
        let mut values: Vec<f64> = g.iter().map(|&x| f64::from(x)).collect();
        values[0] += 0.001 * (i % 200) as f64;
        let sent = Instant::now();
        let _ = goal_pub.publish(Goal {
            task: task_name.to_string(),
            values: values.clone(),
            ..Default::default()
        });
        while sent.elapsed() < Duration::from_millis(500) {
            if let Some(Ok((t, _))) = take_timeout(&target_sub, Duration::from_millis(100)) {
                if (f64::from(t.goal[0]) - values[0]).abs() < 1e-6 {
                    if i > 3 {
                        lat.push(sent.elapsed().as_secs_f64() * 1e6);
                    }
                    break;
                }
            }
        }
    }
    Ok(lat)
}

/// Lockstep training through the nodes, for every lane count of `--lanes`
/// in both of pqm_node's target modes; the last one's steps per second.
fn node_rates(
    nodes: &Nodes,
    args: &SuiteArgs,
    weights: &str,
    env_param: &str,
    in_process: f64,
) -> Result<f64> {
    let episodes = format!("max_episodes:={}", args.episodes + 1);
    let camera_hz = format!("camera_hz:={:?}", args.camera_hz);
    let camera_cpus = affinity_param(&args.camera_cpu_affinity)
        .map(|a| format!("camera_{a}"))
        .unwrap_or_else(|| "camera_cpu_affinity:=[]".into());
    if args.camera_hz > 0.0 {
        println!("fetch_sim's camera: {camera_hz}, {camera_cpus}");
    }
    let modes: [(&str, &[&str]); 2] = [
        ("this step's target", &[][..]),
        (
            "latest target",
            &[
                "-p",
                "act_on_latest_target:=true",
                "-p",
                "max_target_lag_steps:=1",
            ][..],
        ),
    ];
    let mut rate = 0.0;
    for &lanes in &args.lanes {
        let lanes_param = format!("lanes:={lanes}");
        let sim_params = [
            "-p",
            env_param,
            "-p",
            "clock_mode:=lockstep",
            "-p",
            "mode:=training",
            "-p",
            "test_every:=1",
            "-p",
            &episodes,
            "-p",
            &lanes_param,
            "-p",
            &camera_hz,
            "-p",
            &camera_cpus,
        ];
        for (mode, extra) in modes {
            let mut pqm_params = vec!["-p", weights, "-p", env_param];
            pqm_params.extend_from_slice(extra);
            let title = format!("nodes, lockstep, {lanes} lane(s), pqm_node on {mode}");
            rate = through_nodes(nodes, &sim_params, &pqm_params, &title, in_process)?;
        }
    }
    Ok(rate)
}

/// The serving phase ([`crate::bench_serve`]) with the suite's serving
/// settings (`suite.sh --serve`'s pqm_node options, the camera as asked).
fn serve(
    nodes: &Nodes,
    args: &SuiteArgs,
    weights: &str,
    env_param: &str,
    env: &mut FetchEnv,
    rng: &mut ChaCha8Rng,
    task_name: &str,
) -> Result<()> {
    let pqm_params = [
        "-p",
        weights,
        "-p",
        env_param,
        "-p",
        "max_target_lag_steps:=5",
        "-p",
        "target_wait_s:=0.02",
    ];
    let camera_hz = format!("camera_hz:={:?}", args.camera_hz);
    let sim_params = [
        "-p",
        env_param,
        "-p",
        "mode:=serve",
        "-p",
        "clock_mode:=realtime",
        "-p",
        "episode_len:=50",
        "-p",
        &camera_hz,
    ];
    let goals = args.serve_goals;
    crate::bench_serve::run(nodes, &pqm_params, &sim_params, env, rng, task_name, goals)
}

pub fn run(args: SuiteArgs) -> Result<()> {
    let env_name = pqm_core::continuous::trainer::read_run_config(&args.weights)?.env;
    let task = FetchModel::parse(&env_name)?;
    let task_name = task.space_name().to_string();
    let model = Model::load(&args.weights, task, Some(&task_name))?;
    println!("{env_name}, networks of {}", args.weights.display());
    let affinity = affinity_param(&args.cpu_affinity);
    if let Some(a) = &affinity {
        // The in-process loop runs on the same CPUs as the nodes.
        pqm_nodes::runtime::scheduling::pin_current_thread(&args.cpu_affinity)?;
        println!("nodes and in-process loop: {a}");
    }
    let aimer_affinity = match affinity_param(&args.aimer_cpu_affinity) {
        Some(a) => {
            println!("aimer_node: {a}");
            Some(a)
        }
        None => affinity.clone(),
    };
    let mut env = FetchEnv::new(task, &find_assets(None)?)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let in_process = in_process(&model, &mut env, &mut rng, args.episodes)?;
    // Through the nodes, in both of pqm_node's target modes.
    let nodes = Nodes {
        bin: std::env::current_exe()?
            .parent()
            .map(Path::to_path_buf)
            .ok_or_else(|| anyhow!("no binary folder"))?,
        logs: tempfile::tempdir()?,
        domain_id: args.domain_id,
        affinity,
        aimer_affinity,
    };
    let weights = format!("weights:={}", args.weights.display());
    let env_param = format!("env:={env_name}");
    let task_param = format!("task:={task_name}");
    let mut aimer = nodes.spawn(
        "aimer_node",
        &["-p", &weights, "-p", &env_param, "-p", &task_param],
    )?;
    let rate = match node_rates(&nodes, &args, &weights, &env_param, in_process) {
        Ok(r) => r,
        Err(e) => {
            stop(&mut aimer);
            return Err(e);
        }
    };
    let lat = goal_latency(&mut env, &mut rng, &task_name, args.goals, args.domain_id)?;
    if lat.is_empty() {
        stop(&mut aimer);
        bail!("the aimer never answered a goal");
    }
    let (g50, g99, gmax) = quantiles(lat.clone());
    println!(
        "goal to first target ({} goals): p50 {g50:.0} us, p99 {g99:.0} us, max {gmax:.0} us",
        lat.len()
    );
    let serving = serve(
        &nodes, &args, &weights, &env_param, &mut env, &mut rng, &task_name,
    );
    stop(&mut aimer);
    serving?;
    println!("steps_per_s={rate:.1}");
    Ok(())
}
