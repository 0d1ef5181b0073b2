//! `pqm urdf`: the robot description of a Fetch environment, generated
//! from the MuJoCo model it simulates (what `fetch_sim` publishes on
//! `/robot_description`).

use anyhow::Result;
use clap::Args;
use pqm_envs::fetch::urdf::MeshUris;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
use std::io::Write;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct UrdfArgs {
    /// Environment: fetch-reach, fetch-push, fetch-slide or fetch-pick-and-place
    /// (the robot is the same; the environments differ in the scene).
    #[arg(long, default_value = "fetch-pick-and-place")]
    pub env: String,
    /// How the meshes are named: by default `file://` URIs into the folder
    /// the set-up installed; with a prefix, PREFIX<file> (e.g.
    /// `package://fetch_description/meshes/` once the STL files are copied
    /// into that package).
    #[arg(long)]
    pub mesh_prefix: Option<String>,
    /// Write to this file instead of standard output.
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// Folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
}

pub fn run(args: UrdfArgs) -> Result<()> {
    let task = FetchModel::parse(&args.env)?;
    let env = FetchEnv::new(task, &find_assets(args.assets.as_deref())?)?;
    let uris = args
        .mesh_prefix
        .map_or(MeshUris::LocalFiles, MeshUris::Prefix);
    let text = env.urdf(&uris);
    match args.output {
        Some(path) => std::fs::write(&path, text)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?,
        None => std::io::stdout().write_all(text.as_bytes())?,
    }
    Ok(())
}
