//! `pqm bench render`: frames per second of the Fetch renderer, bare
//! (state in, RGB out) and on the whole path to a GIF frame (render, then
//! palette and LZW encoding), beside MuJoCo's Python renderer
//! (`benches/render_python.py`, `mujoco.Renderer`) on the same scene,
//! camera and size in the same run.

use crate::frames::GifWriter;
use anyhow::{bail, Context, Result};
use clap::Args;
use pqm_envs::fetch::render::{self, CameraChoice, FetchRenderer};
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel, FetchState};
use pqm_envs::{Action, GoalEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Args)]
pub struct RenderBenchArgs {
    /// Environment whose scene is drawn.
    #[arg(long, default_value = "fetch-push")]
    pub env: String,
    /// Timed frames per size and path.
    #[arg(long, default_value_t = 100)]
    pub frames: usize,
    /// Frame sizes, WIDTHxHEIGHT.
    #[arg(long, value_delimiter = ',', default_value = "320x240,640x480")]
    pub sizes: Vec<String>,
    /// Skip the Python renderer (it needs .deps/venv from scripts/setup.sh).
    #[arg(long)]
    pub no_python: bool,
    /// Folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s
        .split_once('x')
        .with_context(|| format!("size `{s}` is not WIDTHxHEIGHT"))?;
    Ok((
        w.parse().with_context(|| format!("width in `{s}`"))?,
        h.parse().with_context(|| format!("height in `{s}`"))?,
    ))
}

/// States of random-action episodes (a reset every 50 steps): a moving arm.
fn trajectory(env: &mut FetchEnv, n: usize) -> Result<Vec<FetchState>> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut states = Vec::with_capacity(n);
    for i in 0..n {
        if i % env.episode_len() == 0 {
            env.reset(&mut rng);
        } else {
            let a: Vec<f32> = (0..pqm_envs::fetch::ACTION_DIM)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect();
            env.step(&Action::Continuous(a))?;
        }
        states.push(env.state());
    }
    Ok(states)
}

/// Frames per second of `f` over `states`, after 5 warm-up frames.
fn rate(states: &[FetchState], mut f: impl FnMut(&FetchState) -> Result<()>) -> Result<f64> {
    for s in states.iter().take(5) {
        f(s)?;
    }
    let t0 = Instant::now();
    for s in states {
        f(s)?;
    }
    Ok(states.len() as f64 / t0.elapsed().as_secs_f64())
}

/// MuJoCo's Python renderer on the same scene, camera and size.
fn python_fps(model: &Path, frames: usize, (w, h): (u32, u32)) -> Result<f64> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python = root.join(".deps/venv/bin/python");
    if !python.exists() {
        bail!(
            "{} not found: run ./scripts/setup.sh (or pass --no-python)",
            python.display()
        );
    }
    let l = render::DEFAULT_LOOKAT;
    let out = std::process::Command::new(python)
        .arg(root.join("benches/render_python.py"))
        .arg("--model")
        .arg(model)
        .args([
            "--frames",
            &frames.to_string(),
            "--width",
            &w.to_string(),
            "--height",
            &h.to_string(),
        ])
        .args(["--lookat", &format!("{},{},{}", l[0], l[1], l[2])])
        .args(["--distance", &render::DEFAULT_DISTANCE.to_string()])
        .args(["--azimuth", &render::DEFAULT_AZIMUTH.to_string()])
        .args(["--elevation", &render::DEFAULT_ELEVATION.to_string()])
        .output()
        .context("cannot run benches/render_python.py")?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!(
            "benches/render_python.py failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    text.lines()
        .filter_map(|l| l.strip_prefix("render_fps="))
        .next_back()
        .context("benches/render_python.py printed no render_fps=")?
        .parse()
        .context("render_fps")
}

pub fn run(args: RenderBenchArgs) -> Result<()> {
    let task = FetchModel::parse(&args.env)?;
    let assets = find_assets(args.assets.as_deref())?;
    let mut env = FetchEnv::new(task, &assets)?;
    let states = trajectory(&mut env, args.frames.max(1))?;
    let model = assets.join("fetch").join(task.model_file());
    let mut last = 0.0;
    for size in &args.sizes {
        let (w, h) = parse_size(size)?;
        let mut renderer = FetchRenderer::new(task, &assets, w, h, &CameraChoice::Default)?;
        let bare = rate(&states, |s| {
            renderer.render(s, None).map(drop).map_err(Into::into)
        })?;
        let mut gif = GifWriter::new(w, h, 1)?;
        let whole = rate(&states, |s| gif.push(&renderer.render(s, None)?.rgb))?;
        let python = if args.no_python {
            None
        } else {
            Some(python_fps(&model, args.frames, (w, h))?)
        };
        let vs = python.map_or(String::new(), |p| {
            format!(" python_fps={p:.2} ratio_bare_vs_python={:.2}", bare / p)
        });
        println!(
            "render {} {w}x{h}: bare_fps={bare:.2} gif_frame_fps={whole:.2}{vs}",
            args.env
        );
        last = bare;
    }
    println!("render_fps={last:.2}");
    Ok(())
}
