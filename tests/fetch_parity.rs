//! The Rust Fetch environments against gymnasium-robotics' (the reference,
//! run from `.deps/venv`, which `scripts/setup.sh` installs): for every task,
//! 3 initial states from the Python env and 200-step action sequences that
//! make contact, every step's observation, goals, sparse and dense reward,
//! success and qpos must agree within 1e-9.

use pqm_envs::fetch::{find_assets, FetchEnv, FetchState, FetchStep, FetchTask, RewardType};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const TOL: f64 = 1e-9;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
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

#[test]
fn every_task_matches_gymnasium_robotics_step_for_step() {
    let dir = tempfile::tempdir().unwrap();
    reference(dir.path());
    let assets = find_assets(None).expect("assets");
    let mut checked = 0;
    for name in FetchTask::NAMES {
        let task = FetchTask::parse(name).unwrap();
        let mut env = FetchEnv::new(task, &assets).unwrap();
        for seed in 0..3 {
            let what = format!("{name} seed {seed}");
            let file = dir.path().join(format!("{name}-seed{seed}.json"));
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
                let step = env.step_f64(&floats(a)).unwrap();
                check_step(&what, t + 1, &step, expected);
                let d = dense.step_f64(&floats(a)).unwrap();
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
            if task != FetchTask::Reach {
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
    assert_eq!(checked, 4 * 3 * 200);
    eprintln!(
        "largest |Rust - Python| over {checked} steps: {:e}",
        *MAX_DIFF.lock().unwrap()
    );
}
