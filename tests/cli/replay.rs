//! `pqm replay` against the Python reference (gymnasium-robotics).

use super::*;

/// Runs gymnasium-robotics' reference (tests/python/fetch_reference.py)
/// into `dir` with `args` and reads back its trajectory file `file`.
fn python_reference(dir: &Path, args: &[&str], file: &str) -> serde_json::Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python = root.join(".deps/venv/bin/python");
    assert!(
        python.exists(),
        "run ./scripts/setup.sh first (Python reference env)"
    );
    let status = Command::new(&python)
        .arg(root.join("tests/python/fetch_reference.py"))
        .arg(dir)
        .args(args)
        .status()
        .unwrap();
    assert!(status.success());
    serde_json::from_str(&std::fs::read_to_string(dir.join(file)).unwrap()).unwrap()
}

#[test]
fn replay_reproduces_the_python_reference_and_rejects_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let rec = python_reference(
        dir.path(),
        &["--steps", "60", "--seeds", "4"],
        "fetch-pick-and-place-seed4.json",
    );
    let state = dir.path().join("state.json");
    let actions = dir.path().join("actions.json");
    std::fs::write(&state, rec["state"].to_string()).unwrap();
    std::fs::write(&actions, rec["actions"].to_string()).unwrap();
    let out = ok(&[
        "replay",
        "--env",
        "fetch-pick-and-place",
        "--state",
        state.to_str().unwrap(),
        "--actions",
        actions.to_str().unwrap(),
    ]);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 60);
    for (t, line) in lines.iter().enumerate() {
        let ours: serde_json::Value = serde_json::from_str(line).unwrap();
        let theirs = &rec["steps"][t];
        for key in ["observation", "achieved_goal", "desired_goal", "qpos"] {
            let (a, b) = (
                ours[key].as_array().unwrap(),
                theirs[key].as_array().unwrap(),
            );
            assert_eq!(a.len(), b.len(), "step {t} {key}");
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x.as_f64().unwrap() - y.as_f64().unwrap()).abs() <= 1e-9,
                    "step {t} {key}: {x} vs {y}"
                );
            }
        }
        assert_eq!(ours["reward"], theirs["reward"], "step {t}");
        assert_eq!(ours["is_success"], theirs["is_success"], "step {t}");
    }

    let mut short = rec["state"].clone();
    short["qvel"].as_array_mut().unwrap().truncate(3);
    std::fs::write(&state, short.to_string()).unwrap();
    let err = fails(&[
        "replay",
        "--env",
        "fetch-push",
        "--state",
        state.to_str().unwrap(),
        "--actions",
        actions.to_str().unwrap(),
    ]);
    assert!(err.contains("`qvel` has length 3, expected"), "{err}");
    std::fs::write(&state, rec["state"].to_string()).unwrap();
    std::fs::write(
        &actions,
        "[[0.1, 0.2, 0.3, 0.4], [0.1, 0.2, 0.3, 0.4, 0.5]]",
    )
    .unwrap();
    let err = fails(&[
        "replay",
        "--env",
        "fetch-push",
        "--state",
        state.to_str().unwrap(),
        "--actions",
        actions.to_str().unwrap(),
    ]);
    assert!(err.contains("actions[1] has length 5, expected 4"), "{err}");
    let err = fails(&[
        "replay",
        "--env",
        "fetch-fly",
        "--state",
        state.to_str().unwrap(),
        "--actions",
        actions.to_str().unwrap(),
    ]);
    assert!(
        err.contains("unknown environment `fetch-fly`") && err.contains("fetch-reach"),
        "{err}"
    );
    let err = fails(&[
        "replay",
        "--env",
        "fetch-push",
        "--assets",
        "/nowhere",
        "--state",
        state.to_str().unwrap(),
        "--actions",
        dir.path().join("state.json").to_str().unwrap(),
    ]);
    assert!(err.contains("actions"), "{err}");
}

/// `pqm replay` steps float32 actions as gymnasium steps a float32 array
/// (clip and scale in float32): with `--dtype float32`, or a file that says
/// so, it matches the Python reference's float32 run; the two sources of
/// the precision must agree.
#[test]
fn replay_steps_float32_actions_as_gymnasium_does() {
    let dir = tempfile::tempdir().unwrap();
    let rec = python_reference(
        dir.path(),
        &["--steps", "40", "--seeds", "5", "--dtypes", "float32"],
        "fetch-push-seed5-float32.json",
    );
    let state = dir.path().join("state.json");
    std::fs::write(&state, rec["state"].to_string()).unwrap();
    let bare = dir.path().join("bare.json");
    std::fs::write(&bare, rec["actions"].to_string()).unwrap();
    let typed = dir.path().join("typed.json");
    std::fs::write(
        &typed,
        serde_json::json!({"dtype": "float32", "actions": rec["actions"]}).to_string(),
    )
    .unwrap();
    let replay = |actions: &Path, extra: &[&str]| -> Vec<serde_json::Value> {
        let mut args = vec![
            "replay",
            "--env",
            "fetch-push",
            "--state",
            state.to_str().unwrap(),
            "--actions",
            actions.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        ok(&args)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let max_diff = |steps: &[serde_json::Value]| -> f64 {
        steps
            .iter()
            .zip(rec["steps"].as_array().unwrap())
            .flat_map(|(ours, theirs)| {
                let a: Vec<f64> = ours["qpos"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect();
                let b: Vec<f64> = theirs["qpos"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect();
                a.into_iter()
                    .zip(b)
                    .map(|(x, y)| (x - y).abs())
                    .collect::<Vec<_>>()
            })
            .fold(0.0, f64::max)
    };
    assert!(max_diff(&replay(&bare, &["--dtype", "float32"])) <= 1e-9);
    assert!(max_diff(&replay(&typed, &[])) <= 1e-9);
    // The same numbers stepped in float64 leave gymnasium's float32 run.
    assert!(max_diff(&replay(&bare, &[])) > 1e-9);
    let err = fails(&[
        "replay",
        "--env",
        "fetch-push",
        "--state",
        state.to_str().unwrap(),
        "--actions",
        typed.to_str().unwrap(),
        "--dtype",
        "float64",
    ]);
    assert!(
        err.contains("--dtype float64 contradicts") && err.contains("\"float32\""),
        "{err}"
    );
}
