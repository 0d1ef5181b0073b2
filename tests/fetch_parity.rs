//! The Rust Fetch environments against gymnasium-robotics' (the reference,
//! run from `.deps/venv`, which `scripts/setup.sh` installs): for every task,
//! 3 initial states from the Python env and 200-step action sequences that
//! make contact, every step's observation, goals, sparse and dense reward,
//! success and qpos must agree within 1e-9 — with the actions as a float64
//! array and again as a float32 one (what a PyTorch policy hands to
//! `env.step`, clipped and scaled in float32).

use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel, FetchState, FetchStep, RewardType};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const TOL: f64 = 1e-9;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The reference trajectories, written once per test run (both tests read
/// them) under cargo's scratch folder for integration tests.
fn reference_dir() -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fetch_parity");
        let _ = std::fs::remove_dir_all(&dir);
        reference(&dir);
        dir
    })
}

fn reference(dir: &Path) {
    let python = root().join(".deps/venv/bin/python");
    assert!(
        python.exists(),
        "{} not found: run ./scripts/setup.sh (it installs the Python reference env)",
        python.display()
    );
    let out = Command::new(python)
        .arg(root().join("tests/python/fetch_reference.py"))
        .arg(dir)
        .output()
        .expect("run the Python reference");
    assert!(
        out.status.success(),
        "reference failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

static MAX_DIFF: std::sync::Mutex<f64> = std::sync::Mutex::new(0.0);

fn compare(what: &str, step: usize, field: &str, rust: &[f64], python: &[f64]) {
    assert_eq!(
        rust.len(),
        python.len(),
        "{what}: step {step}: `{field}` has {} values, Python {}",
        rust.len(),
        python.len()
    );
    for (i, (r, p)) in rust.iter().zip(python).enumerate() {
        let mut max = MAX_DIFF.lock().unwrap();
        *max = max.max((r - p).abs());
        assert!(
            (r - p).abs() <= TOL,
            "{what}: first difference at step {step}, `{field}`[{i}]: Rust {r:.17e}, Python {p:.17e} (|diff| {:.3e})",
            (r - p).abs()
        );
    }
}

fn check_step(what: &str, t: usize, rust: &FetchStep, python: &Value) {
    compare(
        what,
        t,
        "observation",
        &rust.observation,
        &floats(&python["observation"]),
    );
    compare(
        what,
        t,
        "achieved_goal",
        &rust.achieved_goal,
        &floats(&python["achieved_goal"]),
    );
    compare(
        what,
        t,
        "desired_goal",
        &rust.desired_goal,
        &floats(&python["desired_goal"]),
    );
    if let Some(q) = python.get("qpos") {
        compare(what, t, "qpos", &rust.qpos, &floats(q));
        compare(
            what,
            t,
            "reward",
            &[rust.reward],
            &[python["reward"].as_f64().unwrap()],
        );
        assert_eq!(
            rust.is_success,
            python["is_success"].as_bool().unwrap(),
            "{what}: step {t}: is_success"
        );
    }
    assert!(
        rust.unstable.is_none(),
        "{what}: step {t}: {:?}",
        rust.unstable
    );
}

/// The precision the actions of a reference file were stepped in.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Precision {
    F64,
    F32,
}

impl Precision {
    /// The reference file's suffix, as fetch_reference.py names it.
    fn suffix(self) -> &'static str {
        match self {
            Self::F64 => "",
            Self::F32 => "-float32",
        }
    }

    fn step(self, env: &mut FetchEnv, action: &[f64]) -> FetchStep {
        match self {
            Self::F64 => env.step_f64(action),
            Self::F32 => env.step_f32(&action.iter().map(|&x| x as f32).collect::<Vec<_>>()),
        }
        .unwrap()
    }
}

#[test]
fn every_task_matches_gymnasium_robotics_step_for_step_in_both_precisions() {
    let dir = reference_dir();
    let assets = find_assets(None).expect("assets");
    let mut checked = 0;
    for (name, precision) in FetchModel::NAMES
        .into_iter()
        .flat_map(|n| [(n, Precision::F64), (n, Precision::F32)])
    {
        let task = FetchModel::parse(name).unwrap();
        let mut env = FetchEnv::new(task, &assets).unwrap();
        for seed in 0..3 {
            let what = format!("{name} seed {seed} {precision:?}");
            let file = dir.join(format!("{name}-seed{seed}{}.json", precision.suffix()));
            let rec: Value =
                serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
            let state: FetchState = serde_json::from_value(rec["state"].clone()).unwrap();
            let first = env.set_state(&state).unwrap();
            check_step(&what, 0, &first, &rec["reset"]);
            let actions = rec["actions"].as_array().unwrap();
            assert_eq!(actions.len(), 200);
            let mut successes = 0;
            let mut dense = FetchEnv::new(task, &assets).unwrap();
            dense.set_reward_type(RewardType::Dense);
            dense.set_state(&state).unwrap();
            for (t, (a, expected)) in actions
                .iter()
                .zip(rec["steps"].as_array().unwrap())
                .enumerate()
            {
                let step = precision.step(&mut env, &floats(a));
                check_step(&what, t + 1, &step, expected);
                let d = precision.step(&mut dense, &floats(a));
                let want = expected["dense_reward"].as_f64().unwrap();
                compare(&what, t + 1, "dense reward", &[d.reward], &[want]);
                assert!(
                    want < 0.0,
                    "{what}: step {}: a dense reward is minus a distance",
                    t + 1
                );
                successes += usize::from(step.is_success);
                checked += 1;
            }
            // The trajectories are meant to move the object: it must leave its start.
            if task != FetchModel::Reach {
                let start = floats(&rec["reset"]["achieved_goal"]);
                let end = floats(&rec["steps"][199]["achieved_goal"]);
                let moved: f64 = start
                    .iter()
                    .zip(&end)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(
                    moved > 0.01 || successes > 0,
                    "{what}: the object never moved ({moved})"
                );
            }
        }
    }
    assert_eq!(checked, 2 * 4 * 3 * 200);
    eprintln!(
        "largest |Rust - Python| over {checked} steps: {:e}",
        *MAX_DIFF.lock().unwrap()
    );
}

/// The two precisions are different computations: float32 actions
/// stepped through the float64 path leave gymnasium's float32 trajectory
/// within a few steps, so the float32 check above can fail.
#[test]
fn float32_actions_stepped_in_float64_depart_from_gymnasium() {
    let dir = reference_dir();
    let assets = find_assets(None).expect("assets");
    let rec: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("fetch-push-seed0-float32.json")).unwrap(),
    )
    .unwrap();
    let mut env = FetchEnv::new(FetchModel::Push, &assets).unwrap();
    env.set_state(&serde_json::from_value(rec["state"].clone()).unwrap())
        .unwrap();
    let departed = rec["actions"]
        .as_array()
        .unwrap()
        .iter()
        .zip(rec["steps"].as_array().unwrap())
        .take(20)
        .any(|(a, expected)| {
            let step = Precision::F64.step(&mut env, &floats(a));
            step.qpos
                .iter()
                .zip(floats(&expected["qpos"]))
                .any(|(r, p)| (r - p).abs() > TOL)
        });
    assert!(
        departed,
        "float64 stepping of float32 actions matched gymnasium's float32 run"
    );
}
