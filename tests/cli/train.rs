//! `pqm train`, `evaluate` and `accuracy`: runs, checkpoints, configuration files, multi-task runs.

use super::*;

#[test]
fn train_writes_curve_plot_and_checkpoint_then_accuracy_and_transfer_use_it() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("last");
    let run_s = run.to_str().unwrap();
    let out = ok(&[
        "train", "--bits", "8", "--task", "last", "--algo", "pqm", "--epochs", "4", "--seed", "2",
        "--out", run_s,
    ]);
    assert!(out.contains("final success_rate="), "{out}");
    let csv = std::fs::read_to_string(run.join("curve.csv")).unwrap();
    // The closing line is every family's: the last row's steps on it too.
    let last_row: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    let steps = format!("env_steps={} opt_steps={} ", last_row[1], last_row[2]);
    assert!(
        out.contains(&steps) && out.contains("dropped_episodes=0"),
        "{out}"
    );
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(
        header.starts_with("epoch,env_steps,opt_steps,success_rate,median_time_to_goal,"),
        "{header}"
    );
    assert!(header.contains("wall_s"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 4);
    // epoch 4: 4 epochs x 16 episodes x 4 steps, 4 x 40 optimisation steps.
    assert!(rows[3].starts_with("4,256,160,"), "{}", rows[3]);
    assert!(is_png(&run.join("curve.png")));
    for f in [
        "weights.safetensors",
        "optimizer.safetensors",
        "config.yaml",
    ] {
        assert!(run.join("model").join(f).exists(), "model/{f} missing");
    }
    let yaml = std::fs::read_to_string(run.join("model/config.yaml")).unwrap();
    assert!(
        yaml.contains("algo: pqm") && yaml.contains("task: last") && yaml.contains("epoch: 4"),
        "{yaml}"
    );

    let prefix = dir.path().join("acc");
    let table = ok(&[
        "metric-accuracy",
        "--run",
        run_s,
        "--pairs",
        "random",
        "--samples",
        "500",
        "--out",
        prefix.to_str().unwrap(),
    ]);
    assert!(table.contains("true_distance"), "{table}");
    let acc = std::fs::read_to_string(prefix.with_extension("csv")).unwrap();
    assert!(acc.starts_with("true_distance,count,mean_estimate,std_estimate\n"));
    let counted: usize = acc
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse::<usize>().unwrap())
        .sum();
    assert_eq!(counted, 500);
    assert!(is_png(&prefix.with_extension("png")));

    let multi = dir.path().join("transfer");
    ok(&[
        "train",
        "--bits",
        "8",
        "--task",
        "first",
        "--epochs",
        "2",
        "--seeds",
        "1,2",
        "--transfer-from",
        run_s,
        "--out",
        multi.to_str().unwrap(),
    ]);
    for seed in ["seed1", "seed2"] {
        let yaml = std::fs::read_to_string(multi.join(seed).join("model/config.yaml")).unwrap();
        assert!(yaml.contains("transfer_from:"), "{yaml}");
    }
    assert!(is_png(&multi.join("curve.png")));
    let mean = std::fs::read_to_string(multi.join("curve_mean.csv")).unwrap();
    assert_eq!(mean.lines().count(), 3, "{mean}");
}

/// Figure 7 on the repository's FetchReach checkpoint: the estimate at the
/// start of successful greedy episodes against the steps they took.
#[test]
fn fetch_metric_accuracy_compares_estimates_with_steps_taken() {
    let dir = tempfile::tempdir().unwrap();
    let run = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../checkpoints/fetch-reach-pqm"
    );
    let prefix = dir.path().join("acc");
    let out = ok(&[
        "metric-accuracy",
        "--run",
        run,
        "--samples",
        "40",
        "--out",
        prefix.to_str().unwrap(),
    ]);
    assert!(out.contains("steps_taken"), "{out}");
    let csv = std::fs::read_to_string(prefix.with_extension("csv")).unwrap();
    let rows: Vec<(usize, usize, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
            )
        })
        .collect();
    assert!(rows.len() >= 3, "{csv}");
    assert!(
        rows.iter().map(|r| r.1).sum::<usize>() >= 30,
        "most episodes succeed: {csv}"
    );
    // Longer episodes were estimated longer: the metric orders them.
    let (first, last) = (rows.first().unwrap(), rows.last().unwrap());
    assert!(first.0 < last.0 && first.2 < last.2, "{csv}");
    assert!(is_png(&prefix.with_extension("png")));
}

/// A row of `pqm evaluate --episodes-csv` (three goal coordinates).
#[derive(Debug)]
struct EpisodeRow {
    success: bool,
    goal: Vec<f64>,
    start: Vec<f64>,
    end: Vec<f64>,
    aim_start: Vec<f64>,
}

fn episode_rows(path: &std::path::Path) -> Vec<EpisodeRow> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "episode,started_at_goal,first_reached,success,unstable,goal_0,goal_1,goal_2,start_0,start_1,start_2,end_0,end_1,end_2,aim_start_0,aim_start_1,aim_start_2,aim_end_0,aim_end_1,aim_end_2"
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |r: std::ops::Range<usize>| f[r].iter().map(|v| v.parse().unwrap()).collect();
            EpisodeRow {
                success: f[3] == "1",
                goal: num(5..8),
                start: num(8..11),
                end: num(11..14),
                aim_start: num(14..17),
            }
        })
        .collect()
}

/// `pqm evaluate` on the repository's checkpoints: many greedy episodes,
/// success at the last step with its interval; PQM and DDPG alike.
#[test]
fn evaluate_reports_success_with_its_interval_for_pqm_and_ddpg_runs() {
    let ckpt = |name: &str| format!("{}/../../checkpoints/{name}", env!("CARGO_MANIFEST_DIR"));
    let rate = |out: &str| -> f64 {
        out.lines()
            .find_map(|l| l.strip_prefix("success_rate="))
            .unwrap_or_else(|| panic!("no success_rate line: {out}"))
            .parse()
            .unwrap()
    };
    let reach = ok(&[
        "evaluate",
        "--run",
        &ckpt("fetch-reach-pqm"),
        "--episodes",
        "20",
    ]);
    assert!(reach.contains("95% interval"), "{reach}");
    assert!(rate(&reach) >= 0.9, "{reach}");
    // The DDPG push checkpoint on 10 episodes: it moves the puck to the
    // goal in most (an untrained policy: only when it starts there, ~10 %).
    let push = ok(&[
        "evaluate",
        "--run",
        &ckpt("fetch-push-ddpg"),
        "--episodes",
        "10",
    ]);
    assert!(push.starts_with("ddpg run"), "{push}");
    assert!(rate(&push) >= 0.5, "{push}");
    assert!(!push.contains("above the object's start"), "{push}");
    // Pick-and-place: success split between goals only a lifted object
    // meets and the others; the two parts add up to the whole.
    let dir = tempfile::tempdir().unwrap();
    let episodes_csv = dir.path().join("episodes.csv");
    let pnp = ok(&[
        "evaluate",
        "--run",
        &ckpt("fetch-pick-and-place-pqm-epoch61"),
        "--episodes",
        "20",
        "--episodes-csv",
        episodes_csv.to_str().unwrap(),
    ]);
    let line = pnp
        .lines()
        .find(|l| l.contains("goals more than 5 cm above the object's start"))
        .unwrap_or_else(|| panic!("no air/table split: {pnp}"));
    let fractions: Vec<(usize, usize)> = line
        .split_whitespace()
        .filter_map(|w| {
            let (a, b) = w.split_once('/')?;
            Some((a.parse().ok()?, b.parse().ok()?))
        })
        .collect();
    assert_eq!(fractions.len(), 2, "{line}");
    assert_eq!(fractions[0].1 + fractions[1].1, 20, "{line}");
    let successes = (rate(&pnp) * 20.0).round() as usize;
    assert_eq!(fractions[0].0 + fractions[1].0, successes, "{pnp}");
    let rows = episode_rows(&episodes_csv);
    assert_eq!(rows.len(), 20);
    assert_eq!(rows.iter().filter(|r| r.success).count(), successes);
    let lifted = rows.iter().filter(|r| r.goal[2] - r.start[2] > 0.05);
    assert_eq!(lifted.count(), fractions[0].1, "{line}");
    for r in &rows {
        // Success at the last step: the block ended within 5 cm of the goal.
        let end_distance = r.goal.iter().zip(&r.end).map(|(g, e)| (g - e).powi(2));
        assert_eq!(r.success, end_distance.sum::<f64>().sqrt() < 0.05, "{r:?}");
        // The aimer's first target moves the block off its start.
        assert_ne!(r.aim_start, r.start, "{r:?}");
    }
    let err = fails(&[
        "evaluate",
        "--run",
        &ckpt("fetch-reach-pqm"),
        "--env",
        "fetch-push",
    ]);
    assert!(
        err.contains("trained on fetch-reach, not fetch-push"),
        "{err}"
    );
    let err = fails(&["evaluate", "--run", "/nonexistent/run"]);
    assert!(err.contains("/nonexistent/run/model/config.yaml"), "{err}");
}

#[test]
fn a_multi_task_checkpoint_is_evaluated_task_by_task_on_one_arm() {
    let run = format!(
        "{}/../../checkpoints/fetch-multitask-pqm",
        env!("CARGO_MANIFEST_DIR")
    );
    let e = fails(&["evaluate", "--run", &run, "--episodes", "1"]);
    assert!(
        e.contains("reach, push, pick_and_place") && e.contains("--task"),
        "{e}"
    );
    let e = fails(&[
        "evaluate",
        "--run",
        &run,
        "--task",
        "lift",
        "--episodes",
        "1",
    ]);
    assert!(e.contains("not lift"), "{e}");
    let rate = |out: &str| -> f64 {
        let last = out.lines().last().unwrap();
        last.strip_prefix("success_rate=").unwrap().parse().unwrap()
    };
    // Reach goals are the gripper's: each task's goals, its own aimer.
    let reach = ok(&[
        "evaluate",
        "--run",
        &run,
        "--task",
        "reach",
        "--episodes",
        "20",
        "--seed",
        "9",
    ]);
    assert!(rate(&reach) >= 0.8, "{reach}");
    assert!(
        reach.contains("(reach)") && !reach.contains("above the object"),
        "{reach}"
    );
    let push = ok(&[
        "evaluate",
        "--run",
        &run,
        "--task",
        "push",
        "--episodes",
        "20",
        "--seed",
        "9",
    ]);
    assert!(rate(&push) >= 0.6, "{push}");
    let dir = tempfile::tempdir().unwrap();
    let prefix = dir.path().join("acc");
    let out = ok(&[
        "metric-accuracy",
        "--run",
        &run,
        "--task",
        "push",
        "--samples",
        "20",
        "--out",
        prefix.to_str().unwrap(),
    ]);
    assert!(out.contains("steps_taken"), "{out}");
    assert!(is_png(&prefix.with_extension("png")));
}

/// `--config FILE` starts a run from a configuration: a run folder's
/// manifest (train like that run, the flags given overriding it) or a
/// configuration's YAML, which may set what no flag does; another `--env`
/// and a missing file are refused, named.
#[test]
fn a_run_starts_from_a_configuration_file_with_the_flags_on_top() {
    use pqm_core::run_folder::{RunConfig, RunFolder};
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).display().to_string();
    let (first, second, third) = (path("first"), path("second"), path("third"));
    ok(&[
        "train", "--bits", "6", "--task", "last", "--algo", "dqn", "--epochs", "2", "--seed", "4",
        "--out", &first,
    ]);
    let manifest = format!("{first}/model/config.yaml");
    ok(&[
        "train", "--config", &manifest, "--epochs", "1", "--out", &second,
    ]);
    let config = |run: &str| RunFolder::new(run).read_manifest().unwrap().run;
    let RunConfig::Bitflip(mut want) = config(&first) else {
        panic!("a bit-flip run")
    };
    want.epochs = 1;
    assert_eq!(config(&second), RunConfig::Bitflip(want));
    let curve = std::fs::read_to_string(format!("{second}/curve.csv")).unwrap();
    assert_eq!(curve.lines().count(), 2, "{curve}");

    // A Fetch configuration written by hand: two cycles an epoch (no flag
    // sets that), tiny networks; the seed given overrides the file's.
    let mut fetch = pqm_core::continuous::ContinuousTrainConfig::fetch(
        "fetch-reach",
        pqm_core::ContinuousAlgo::Pqm,
        2,
        1,
    );
    fetch.cycles_per_epoch = 2;
    fetch.test_episodes = 1;
    fetch.pqm.hidden = vec![16];
    fetch.pqm.aimer_hidden = vec![16];
    let file = path("reach.yaml");
    std::fs::write(&file, serde_norway::to_string(&fetch).unwrap()).unwrap();
    ok(&["train", "--config", &file, "--seed", "5", "--out", &third]);
    fetch.seed = 5;
    assert_eq!(config(&third), RunConfig::Fetch(fetch.clone()));
    let curve = std::fs::read_to_string(format!("{third}/curve.csv")).unwrap();
    let row = curve.lines().nth(1).unwrap().to_string();
    assert!(row.starts_with("1,200,80,"), "{row}");
    // A learner flag beside --pqm-config wins over that file's section.
    let pqm_file = path("pqm.yaml");
    std::fs::write(&pqm_file, serde_norway::to_string(&fetch.pqm).unwrap()).unwrap();
    let flagged = path("flagged");
    ok(&[
        "train",
        "--config",
        &file,
        "--pqm-config",
        &pqm_file,
        "--batch-size",
        "32",
        "--epochs",
        "1",
        "--out",
        &flagged,
    ]);
    let RunConfig::Fetch(got) = config(&flagged) else {
        panic!("a Fetch run")
    };
    assert_eq!(got.pqm.batch_size, 32, "--batch-size kept");
    assert_eq!(got.pqm.hidden, fetch.pqm.hidden, "the file's networks");
    // The same run collecting ahead: recorded as such, the same counts.
    let fourth = path("fourth");
    ok(&[
        "train",
        "--config",
        &file,
        "--seed",
        "5",
        "--collect-ahead",
        "--out",
        &fourth,
    ]);
    fetch.collect_ahead = true;
    assert_eq!(config(&fourth), RunConfig::Fetch(fetch.clone()));
    let curve = std::fs::read_to_string(format!("{fourth}/curve.csv")).unwrap();
    let row = curve.lines().nth(1).unwrap().to_string();
    assert!(row.starts_with("1,200,80,"), "{row}");
    // --resume alone: the environment, learner and schedule are the folder's.
    ok(&["train", "--resume", &fourth, "--epochs", "2"]);
    let curve = std::fs::read_to_string(format!("{fourth}/curve.csv")).unwrap();
    let row = curve.lines().nth(2).unwrap().to_string();
    assert!(row.starts_with("2,400,160,"), "{row}");
    fetch.epochs = 2;
    assert_eq!(config(&fourth), RunConfig::Fetch(fetch));

    let err = fails(&[
        "train",
        "--config",
        &file,
        "--env",
        "fetch-push",
        "--out",
        &path("x"),
    ]);
    assert!(
        err.contains("--env fetch-push but --config") && err.contains("fetch-reach"),
        "{err}"
    );
    let missing = path("nothing.yaml");
    let err = fails(&["train", "--config", &missing, "--out", &path("y")]);
    assert!(
        err.contains("nothing.yaml") && err.contains("does not exist"),
        "{err}"
    );
}
