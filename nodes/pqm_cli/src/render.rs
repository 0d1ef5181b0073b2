//! `pqm render`: greedy episodes of a trained Fetch run drawn with MuJoCo's
//! renderer — per episode an animated GIF and a contact sheet (the paper's
//! screenshot figure: the real scene with the goal and, for PQM, the target
//! state s' = h(s, g) the aimer chose), and `render.json` with what was
//! drawn and how long it took.

use crate::evaluate::{open_fetch_run, FetchRun};
use crate::frames::{ContactSheet, GifWriter, Tile};
use anyhow::{bail, Context, Result};
use clap::Args;
use pqm_core::continuous::ContinuousAgent;
use pqm_envs::fetch::render::{CameraChoice, FetchRenderer, TargetMarks};
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel, FetchState};
use pqm_envs::{Action, ActionSpace, EnvError, GoalEnv, Step, Task};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// A Fetch run folder (PQM or DDPG), as `pqm evaluate --run` takes.
    #[arg(long)]
    pub run: PathBuf,
    /// Environment to play (default: the one the run trained on).
    #[arg(long)]
    pub env: Option<String>,
    /// Of a run serving several tasks (`pqm train --tasks`), the task to play.
    #[arg(long)]
    pub task: Option<String>,
    /// Episodes to draw.
    #[arg(long, default_value_t = 2)]
    pub episodes: usize,
    /// Seed of the episodes' initial states and goals (as `pqm evaluate`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Draw only episodes that succeed at their last step: play greedy
    /// episodes until `--episodes` of them succeeded (at most 20 times as
    /// many tries).
    #[arg(long)]
    pub only_successful: bool,
    /// Output folder (made if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Frame width in pixels.
    #[arg(long, default_value_t = pqm_envs::fetch::render::DEFAULT_WIDTH)]
    pub width: u32,
    /// Frame height in pixels.
    #[arg(long, default_value_t = pqm_envs::fetch::render::DEFAULT_HEIGHT)]
    pub height: u32,
    /// A GIF frame every K steps (the first and last state always).
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// A contact-sheet tile every M steps (the first and last state always).
    #[arg(long, default_value_t = 10)]
    pub sheet_every: usize,
    /// A camera of the model by name (e.g. head_camera_rgb); default: a
    /// view of the table, the arm and the goal.
    #[arg(long, default_value = "")]
    pub camera: String,
    /// Leave out the aimer's target state (always left out for DDPG).
    #[arg(long)]
    pub no_target: bool,
    /// Folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
}

/// Every step of a played episode: the physical state (to draw) and the
/// observation (for the aimer and the metric).
type Recorded = Vec<(FetchState, Vec<f32>)>;

/// A [`FetchEnv`] that keeps the physical state after its reset and after
/// every step, so an episode played by [`pqm_core::eval::greedy_episodes`]
/// can be drawn afterwards.
struct Recorder<'a> {
    env: &'a mut FetchEnv,
    steps: Recorded,
}

impl GoalEnv for Recorder<'_> {
    fn state_dim(&self) -> usize {
        self.env.state_dim()
    }
    fn action_space(&self) -> ActionSpace {
        self.env.action_space()
    }
    fn task(&self) -> &Task {
        self.env.task()
    }
    fn episode_len(&self) -> usize {
        self.env.episode_len()
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
        let (state, goal) = self.env.reset(rng);
        self.steps = vec![(self.env.state(), state.clone())];
        (state, goal)
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let step = self.env.step(action)?;
        self.steps.push((self.env.state(), step.state.clone()));
        Ok(step)
    }
    fn is_success(&self, state: &[f32], goal: &[f32]) -> bool {
        self.env.is_success(state, goal)
    }
    fn hold_action(&self, action: &[f32]) -> Option<Vec<f32>> {
        self.env.hold_action(action)
    }
}

/// What `render.json` says of one drawn episode.
#[derive(Debug, Serialize)]
struct EpisodeReport {
    index: usize,
    /// The goal, and the goal coordinates of the first state.
    goal: Vec<f32>,
    start: Vec<f32>,
    success: bool,
    first_reached: Option<usize>,
    steps: usize,
    gif: String,
    gif_frames: usize,
    sheet: String,
    sheet_tiles: usize,
    final_distance_m: f64,
}

/// `render.json`.
#[derive(Debug, Serialize)]
struct Report {
    run: String,
    env: String,
    algo: String,
    seed: u64,
    width: u32,
    height: u32,
    camera: String,
    target_drawn: bool,
    every: usize,
    sheet_every: usize,
    episodes: Vec<EpisodeReport>,
    episodes_played: usize,
    frames_rendered: usize,
    render_s: f64,
    encode_s: f64,
    render_fps: f64,
    wall_s: f64,
}

/// The steps `0..=last` drawn every `every` steps, the last one always.
pub fn drawn_steps(last: usize, every: usize) -> Vec<usize> {
    let mut steps: Vec<usize> = (0..=last).step_by(every.max(1)).collect();
    if steps.last() != Some(&last) {
        steps.push(last);
    }
    steps
}

/// Euclidean distance between two points of the same length.
fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// One recorded step as drawn: the aimer's target (PQM) and its
/// estimated steps to go.
struct Annotated {
    marks: Option<TargetMarks>,
    steps_to_go: Option<f32>,
    distance_m: f64,
}

fn annotate(
    agent: &dyn ContinuousAgent,
    task: FetchModel,
    indices: &[usize],
    observation: &[f32],
    goal: &[f32],
    draw_target: bool,
) -> Result<Annotated> {
    let achieved: Vec<f64> = indices.iter().map(|&i| f64::from(observation[i])).collect();
    let goal64: Vec<f64> = goal.iter().map(|&g| f64::from(g)).collect();
    let (marks, steps_to_go) = match agent.aim(observation, goal)? {
        Some(target) => {
            let estimate = agent.estimate(observation, &target)?.map(|e| e[0]);
            let marks = draw_target
                .then(|| TargetMarks::from_observation(task, &target))
                .transpose()?;
            (marks, estimate)
        }
        None => (None, None),
    };
    Ok(Annotated {
        marks,
        steps_to_go,
        distance_m: distance(&achieved, &goal64),
    })
}

/// A tile's caption: the step, the distance to the goal and (PQM) the
/// metric's estimate of the steps left.
fn caption(step: usize, a: &Annotated) -> String {
    match a.steps_to_go {
        Some(e) => format!("step {step}  {:.3} m  est. {e:.1} steps", a.distance_m),
        None => format!("step {step}  {:.3} m", a.distance_m),
    }
}

/// Time spent drawing and encoding, and frames drawn.
#[derive(Debug, Default)]
struct Timings {
    render: Duration,
    encode: Duration,
    frames: usize,
}

/// What draws played episodes into files.
struct Painter<'a> {
    args: &'a RenderArgs,
    agent: &'a dyn ContinuousAgent,
    renderer: FetchRenderer,
    indices: Vec<usize>,
    draw_target: bool,
    timings: Timings,
}

impl Painter<'_> {
    /// Draws a played episode (`steps` as recorded, `outcome` as played)
    /// as `episode-<index>.gif` and `.png`.
    fn draw(
        &mut self,
        index: usize,
        steps: &Recorded,
        outcome: &pqm_core::eval::EpisodeOutcome,
    ) -> Result<EpisodeReport> {
        let (args, task) = (self.args, self.renderer.task());
        let last = steps.len() - 1;
        let gif_steps = drawn_steps(last, args.every);
        let sheet_steps = drawn_steps(last, args.sheet_every);
        let mut gif = GifWriter::new(args.width, args.height, args.every)?;
        let mut sheet = ContactSheet::new(args.width, args.height, sheet_steps.len());
        let mut final_distance = 0.0;
        let drawn: std::collections::BTreeSet<usize> =
            gif_steps.iter().chain(&sheet_steps).copied().collect();
        for t in drawn {
            let (state, observation) = &steps[t];
            let a = annotate(
                self.agent,
                task,
                &self.indices,
                observation,
                &outcome.goal,
                self.draw_target,
            )?;
            let at = Instant::now();
            let frame = self.renderer.render(state, a.marks.as_ref())?;
            self.timings.render += at.elapsed();
            self.timings.frames += 1;
            let at = Instant::now();
            if gif_steps.contains(&t) {
                gif.push(&frame.rgb)?;
            }
            if sheet_steps.contains(&t) {
                sheet.push(Tile {
                    rgb: &frame.rgb,
                    caption: caption(t, &a),
                    success: a.distance_m < pqm_envs::fetch::DISTANCE_THRESHOLD,
                })?;
            }
            self.timings.encode += at.elapsed();
            final_distance = a.distance_m;
        }
        let at = Instant::now();
        let (gif_name, sheet_name) = (
            format!("episode-{index}.gif"),
            format!("episode-{index}.png"),
        );
        gif.save(&args.out.join(&gif_name))?;
        sheet.save(&args.out.join(&sheet_name))?;
        self.timings.encode += at.elapsed();
        Ok(EpisodeReport {
            index,
            start: self.indices.iter().map(|&i| outcome.start[i]).collect(),
            goal: outcome.goal.clone(),
            success: outcome.success,
            first_reached: outcome.first_reached,
            steps: last,
            gif: gif_name,
            gif_frames: gif_steps.len(),
            sheet: sheet_name,
            sheet_tiles: sheet_steps.len(),
            final_distance_m: final_distance,
        })
    }
}

/// Plays one greedy episode, keeping every step's state.
fn play(
    agent: &dyn ContinuousAgent,
    env: &mut FetchEnv,
    rng: &mut ChaCha8Rng,
) -> Result<(Recorded, pqm_core::eval::EpisodeOutcome)> {
    let mut recorder = Recorder {
        env,
        steps: Vec::new(),
    };
    let outcome = pqm_core::eval::greedy_episodes(agent, &mut recorder, 1, false, rng)?.remove(0);
    Ok((recorder.steps, outcome))
}

/// Plays greedy episodes (only successful ones with
/// `--only-successful`, giving up after 20 tries per episode asked for)
/// and draws them; returns the episodes played and the drawn ones' reports.
fn draw_episodes(
    args: &RenderArgs,
    painter: &mut Painter,
    agent: &dyn ContinuousAgent,
    env: &mut FetchEnv,
) -> Result<(usize, Vec<EpisodeReport>)> {
    let bar = indicatif::ProgressBar::new(args.episodes as u64).with_style(
        indicatif::ProgressStyle::with_template("rendering {bar:30} {pos}/{len} episodes {eta}")
            .expect("valid template"),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let (mut played, mut reports) = (0usize, Vec::new());
    while reports.len() < args.episodes {
        if played >= args.episodes * 20 {
            bail!(
                "only {} of {played} episodes succeeded; asked for {} successful ones",
                reports.len(),
                args.episodes
            );
        }
        played += 1;
        let (steps, outcome) = play(agent, env, &mut rng)?;
        if args.only_successful && !outcome.success {
            continue;
        }
        reports.push(painter.draw(reports.len(), &steps, &outcome)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok((played, reports))
}

pub fn run(args: RenderArgs) -> Result<()> {
    crate::set_compute_threads(1);
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    if args.every == 0 || args.sheet_every == 0 {
        bail!("--every and --sheet-every must be at least 1");
    }
    let started = Instant::now();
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
    let renderer = FetchRenderer::new(
        env.fetch_task(),
        &find_assets(args.assets.as_deref())?,
        args.width,
        args.height,
        &CameraChoice::parse(&args.camera),
    )?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot make {}", args.out.display()))?;
    let mut painter = Painter {
        args: &args,
        agent: agent.as_ref(),
        renderer,
        indices: env.task().indices.clone(),
        // DDPG has no aimer, hence no target to draw.
        draw_target: !args.no_target && trained.algo != pqm_core::agent::ContinuousAlgo::Ddpg,
        timings: Timings::default(),
    };
    let (played, reports) = draw_episodes(&args, &mut painter, agent.as_ref(), &mut env)?;
    let t = &painter.timings;
    let report = Report {
        run: args.run.display().to_string(),
        env: env_name,
        algo: trained.algo.name().to_string(),
        seed: args.seed,
        width: args.width,
        height: args.height,
        camera: if args.camera.is_empty() {
            "default".into()
        } else {
            args.camera.clone()
        },
        target_drawn: painter.draw_target,
        every: args.every,
        sheet_every: args.sheet_every,
        episodes_played: played,
        frames_rendered: t.frames,
        render_s: t.render.as_secs_f64(),
        encode_s: t.encode.as_secs_f64(),
        render_fps: t.frames as f64 / t.render.as_secs_f64().max(1e-9),
        wall_s: started.elapsed().as_secs_f64(),
        episodes: reports,
    };
    write_report(&args.out, &report)?;
    let successes = report.episodes.iter().filter(|e| e.success).count();
    println!(
        "{} episode(s) of {} drawn into {} ({successes} successful; {} frames at {:.1} frames/s rendering, {:.1} s encoding)",
        report.episodes.len(),
        report.env,
        args.out.display(),
        report.frames_rendered,
        report.render_fps,
        report.encode_s
    );
    Ok(())
}

fn write_report(out: &Path, report: &Report) -> Result<()> {
    let path = out.join("render.json");
    std::fs::write(&path, serde_json::to_string_pretty(report)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::drawn_steps;

    #[test]
    fn drawn_steps_keep_the_first_and_last_state() {
        assert_eq!(drawn_steps(50, 10), vec![0, 10, 20, 30, 40, 50]);
        assert_eq!(drawn_steps(50, 20), vec![0, 20, 40, 50]);
        assert_eq!(drawn_steps(3, 1), vec![0, 1, 2, 3]);
        assert_eq!(drawn_steps(0, 5), vec![0]);
    }
}
