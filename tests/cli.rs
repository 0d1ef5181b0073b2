//! End-to-end tests of the `pqm` command: outputs, help, and bad input.

use std::path::Path;
use std::process::{Command, Output};

fn pqm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pqm"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run pqm")
}

fn ok(args: &[&str]) -> String {
    let out = pqm(args);
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "pqm {args:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn fails(args: &[&str]) -> String {
    let out = pqm(args);
    assert!(!out.status.success(), "pqm {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).to_string()
}

fn is_png(path: &Path) -> bool {
    std::fs::read(path)
        .map(|b| b.starts_with(b"\x89PNG\r\n\x1a\n"))
        .unwrap_or(false)
}

#[test]
fn help_explains_every_training_flag() {
    let help = ok(&["train", "--help"]);
    for flag in [
        "--env",
        "--bits",
        "--task",
        "--algo",
        "--epochs",
        "--seed",
        "--seeds",
        "--out",
        "--transfer-from",
        "--epsilon",
        "--device",
        "--pqm-config",
    ] {
        assert!(help.contains(flag), "train --help lacks {flag}:\n{help}");
    }
    assert!(help.contains("DQN+HER") && help.contains("first"), "{help}");
    // Grouped by what they apply to, each default read from the presets.
    for heading in [
        "Bit-flip (--env bitflip):",
        "Fetch (--env fetch-*):",
        "Fetch PQM: one arm serving several tasks:",
    ] {
        assert!(
            help.contains(heading),
            "train --help lacks {heading}:\n{help}"
        );
    }
    let preset = pqm_core::TrainConfig::bitflip(30, "first", pqm_core::DiscreteAlgo::Pqm, 1, 500);
    let fetch = pqm_core::continuous::ContinuousTrainConfig::fetch(
        "fetch-reach",
        pqm_core::ContinuousAlgo::Pqm,
        1,
        50,
    );
    for shown in [
        format!("[default: {}]", preset.epsilon),
        format!("[default: {}]", fetch.episodes_per_cycle),
        format!("[default: {}]", fetch.moved_min_motion),
        format!(
            "[default: {} on bit-flip, {} on Fetch]",
            preset.test_episodes, fetch.test_episodes
        ),
    ] {
        assert!(help.contains(&shown), "train --help lacks {shown}:\n{help}");
    }
    let top = ok(&["--help"]);
    for cmd in [
        "train",
        "metric-accuracy",
        "evaluate",
        "compare",
        "bench",
        "study",
    ] {
        assert!(top.contains(cmd), "--help lacks {cmd}");
    }
}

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

#[test]
fn bad_input_gets_errors_that_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    let out_s = out.to_str().unwrap();
    let err = fails(&["train", "--task", "middle", "--epochs", "1", "--out", out_s]);
    assert!(
        err.contains("unknown task `middle`") && err.contains("`first`, `last`"),
        "{err}"
    );
    let err = fails(&[
        "train", "--bits", "8", "--task", "2,8", "--epochs", "1", "--out", out_s,
    ]);
    assert!(err.contains("coordinate 8 is out of range"), "{err}");
    let err = fails(&["train", "--env", "maze", "--epochs", "1", "--out", out_s]);
    assert!(
        err.contains("unknown environment `maze`") && err.contains("bitflip"),
        "{err}"
    );
    let missing = dir.path().join("no-such-run");
    let err = fails(&[
        "train",
        "--epochs",
        "1",
        "--out",
        out_s,
        "--transfer-from",
        missing.to_str().unwrap(),
    ]);
    assert!(
        err.contains("no-such-run") && err.contains("does not exist"),
        "{err}"
    );
    let err = fails(&[
        "train",
        "--algo",
        "dqn",
        "--epochs",
        "1",
        "--out",
        out_s,
        "--transfer-from",
        out_s,
    ]);
    assert!(err.contains("algo") && err.contains("pqm"), "{err}");
    // Devices: a name that is none, CUDA in a CPU-only build, bit-flip on a GPU.
    let fetch_push = |more: &[&str]| {
        let mut args = vec![
            "train",
            "--env",
            "fetch-push",
            "--epochs",
            "1",
            "--out",
            out_s,
        ];
        args.extend_from_slice(more);
        fails(&args)
    };
    let err = fetch_push(&["--device", "tpu"]);
    assert!(
        err.contains("`tpu`") && err.contains("cpu, cuda or cuda:N"),
        "{err}"
    );
    if !cfg!(feature = "cuda") {
        let err = fetch_push(&["--device", "cuda"]);
        assert!(err.contains("--features cuda"), "{err}");
    }
    let err = fails(&["train", "--epochs", "1", "--out", out_s, "--device", "cuda"]);
    assert!(
        err.contains("bit-flip") && err.contains("--device"),
        "{err}"
    );
    // Fetch transfer needs a PQM learner.
    let err = fetch_push(&["--algo", "ddpg", "--transfer-from", out_s]);
    assert!(err.contains("--transfer-from needs --algo pqm"), "{err}");

    // A truncated checkpoint is refused with the file's name.
    let run = dir.path().join("run");
    ok(&[
        "train",
        "--bits",
        "6",
        "--epochs",
        "1",
        "--out",
        run.to_str().unwrap(),
    ]);
    let weights = run.join("model/weights.safetensors");
    let bytes = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &bytes[..bytes.len() / 3]).unwrap();
    let err = fails(&[
        "metric-accuracy",
        "--run",
        run.to_str().unwrap(),
        "--samples",
        "10",
    ]);
    assert!(
        err.contains("weights.safetensors") && err.contains("corrupt or truncated"),
        "{err}"
    );
    let err = fails(&["metric-accuracy", "--run", dir.path().to_str().unwrap()]);
    assert!(
        err.contains("config.yaml") && err.contains("does not exist"),
        "{err}"
    );
}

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
    let pnp = ok(&[
        "evaluate",
        "--run",
        &ckpt("fetch-pick-and-place-pqm-epoch61"),
        "--episodes",
        "20",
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

/// `pqm compare` draws several runs' curves on one plot (figure 6) and
/// prints each series' mean and best success over the epochs it keeps; a
/// series of several seeds (listed, or a `--seeds` folder) is averaged.
#[test]
fn compare_overlays_runs_and_summarises_their_first_epochs() {
    let dir = tempfile::tempdir().unwrap();
    let header =
        "epoch,env_steps,opt_steps,success_rate,median_time_to_goal,value_loss,aimer_loss,wall_s";
    let write_run = |run: &std::path::Path, rates: &[f64]| {
        std::fs::create_dir_all(run).unwrap();
        let mut csv = format!("{header}\n");
        for (i, r) in rates.iter().enumerate() {
            csv.push_str(&format!("{},0,0,{r},50.0,1.0,1.0,1.0\n", i + 1));
        }
        std::fs::write(run.join("curve.csv"), csv).unwrap();
    };
    let (rates_a, rates_b) = ([0.1, 0.3, 0.9], [0.0, 0.0, 0.2]);
    write_run(&dir.path().join("a"), &rates_a);
    write_run(&dir.path().join("b"), &rates_b);
    // A folder as `pqm train --seeds 1,2` writes it (seed2 listed first on
    // purpose: the order on disk does not matter).
    write_run(&dir.path().join("seeds").join("seed2"), &rates_b);
    write_run(&dir.path().join("seeds").join("seed1"), &rates_a);
    let png = dir.path().join("fig6.png");
    let path = |name: &str| dir.path().join(name).display().to_string();
    let out = ok(&[
        "compare",
        "--run",
        &format!("a={}", path("a")),
        "--run",
        &format!("b={}", path("b")),
        "--run",
        &format!("listed={},{}", path("a"), path("b")),
        "--run",
        &format!("folder={}", path("seeds")),
        "--epochs",
        "2",
        "--out",
        png.to_str().unwrap(),
    ]);
    // The first two epochs only: a's 0.9 is cut.
    assert!(out.contains("a 1 2 0.200 0.000 0.30"), "{out}");
    assert!(out.contains("b 1 2 0.000 0.000 0.00"), "{out}");
    // Two seeds with means 0.2 and 0.0: 0.1 +- 0.1.
    assert!(out.contains("listed 2 2 0.100 0.100 0.30"), "{out}");
    assert!(out.contains("folder 2 2 0.100 0.100 0.30"), "{out}");
    assert!(is_png(&png));
    let err = fails(&[
        "compare",
        "--run",
        "nolabel",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(err.contains("LABEL=RUN_DIR"), "{err}");
    let err = fails(&[
        "compare",
        "--run",
        &format!("x={},", path("a")),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(err.contains("LABEL=RUN_DIR"), "{err}");
    let err = fails(&[
        "compare",
        "--run",
        "x=/nonexistent",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(err.contains("/nonexistent/curve.csv"), "{err}");
}

/// `pqm compare --x wall` draws epochs at their wall times beside online
/// learning read from a simulator's episode CSV (success over the last
/// --window test episodes), and says when each first reaches --reach.
#[test]
fn compare_draws_online_learning_against_wall_time() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("scratch");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("curve.csv"),
        "epoch,env_steps,opt_steps,success_rate,median_time_to_goal,value_loss,aimer_loss,wall_s\n\
         1,0,0,0.1,50.0,1.0,1.0,80.0\n2,0,0,0.9,50.0,1.0,1.0,160.0\n",
    )
    .unwrap();
    // fetch_sim's stats_file: training episodes between the test ones;
    // test outcomes 0, 1, 1, 1 at 12, 22, 32, 42 s (the first episode at 2 s).
    let mut csv = String::from("episode,test,success,final_distance,steps,wall_s,ended_s\n");
    let rows = [
        (0, 1, 2),
        (1, 0, 12),
        (0, 0, 15),
        (1, 1, 22),
        (0, 0, 25),
        (1, 1, 32),
        (0, 1, 35),
        (1, 1, 42),
    ];
    for (i, (test, success, wall)) in rows.iter().enumerate() {
        csv.push_str(&format!("{i},{test},{success},0.1,50,0.1,{wall}\n"));
    }
    let stats = dir.path().join("episodes.csv");
    std::fs::write(&stats, &csv).unwrap();
    let png = dir.path().join("live.png");
    let out = ok(&[
        "compare",
        "--x",
        "wall",
        "--run",
        &format!("scratch={}", run.display()),
        "--online",
        &format!("online={}", stats.display()),
        "--window",
        "2",
        "--reach",
        "0.8",
        "--out",
        png.to_str().unwrap(),
    ]);
    // Windows of two test episodes: 0.5 at 20 s, 1.0 at 30 and 40 s.
    assert!(
        out.contains("online online 3 test-windows best 1.00 over 40 s"),
        "{out}"
    );
    assert!(out.contains("online reaches 0.80 at 30 s"), "{out}");
    assert!(out.contains("scratch reaches 0.80 at 160 s"), "{out}");
    assert!(is_png(&png));
    // Against epochs, --reach names the epoch.
    let out = ok(&[
        "compare",
        "--run",
        &format!("scratch={}", run.display()),
        "--reach",
        "0.5",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(out.contains("scratch reaches 0.50 at epoch 2"), "{out}");
    let online = format!("online={}", stats.display());
    let err = fails(&[
        "compare",
        "--online",
        &online,
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(err.contains("add --x wall"), "{err}");
    let wall = |online: &str, window: &str| {
        fails(&[
            "compare",
            "--x",
            "wall",
            "--online",
            online,
            "--window",
            window,
            "--out",
            png.to_str().unwrap(),
        ])
    };
    let err = wall(&online, "5");
    assert!(
        err.contains("4 test episodes, fewer than --window 5"),
        "{err}"
    );
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "episode,success,ended_s\n1,1,0.5\n").unwrap();
    let err = wall(&format!("x={}", bad.display()), "1");
    assert!(err.contains("no `test` column"), "{err}");
    std::fs::write(&bad, "episode,test,success,ended_s\n1,1,yes,0.5\n").unwrap();
    let err = wall(&format!("x={}", bad.display()), "1");
    assert!(err.contains("line 2: `success` is not a number"), "{err}");
}

/// The frames of a GIF file.
fn gif_frames(path: &Path) -> usize {
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::Indexed);
    let mut reader = options
        .read_info(std::fs::File::open(path).unwrap())
        .unwrap();
    let mut n = 0;
    while reader.read_next_frame().unwrap().is_some() {
        n += 1;
    }
    n
}

/// A PNG's width and height.
fn png_size(path: &Path) -> (u32, u32) {
    let reader = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()))
        .read_info()
        .unwrap();
    (reader.info().width, reader.info().height)
}

/// `pqm render` on the PQM and DDPG push checkpoints: a GIF with one frame
/// every K steps (first and last state included), a contact sheet laid
/// out in rows of up to 6 captioned tiles (6 px apart, 18 px captions),
/// and render.json; the target only where there is an aimer.
#[test]
fn render_writes_an_animation_a_contact_sheet_and_a_report_per_episode() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = |name: &str| format!("{}/../../checkpoints/{name}", env!("CARGO_MANIFEST_DIR"));
    let out = dir.path().join("pqm");
    let args = |run: &str, out: &Path| -> Vec<String> {
        [
            "render",
            "--run",
            run,
            "--episodes",
            "2",
            "--seed",
            "3",
            "--every",
            "5",
            "--sheet-every",
            "20",
            "--width",
            "160",
            "--height",
            "120",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([out.display().to_string()])
        .collect()
    };
    let a = args(&ckpt("fetch-push-pqm"), &out);
    let printed = ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(printed.contains("2 episode(s) of fetch-push"), "{printed}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("render.json")).unwrap()).unwrap();
    assert_eq!(report["target_drawn"], true);
    assert_eq!(report["algo"], "pqm");
    let episodes = report["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 2);
    for (k, e) in episodes.iter().enumerate() {
        // 50 steps, a frame every 5: states 0, 5, ..., 50.
        assert_eq!(gif_frames(&out.join(format!("episode-{k}.gif"))), 11);
        assert_eq!(e["gif_frames"], 11);
        // Tiles at steps 0, 20, 40, 50: one row of 4.
        assert_eq!(e["sheet_tiles"], 4);
        assert_eq!(
            png_size(&out.join(format!("episode-{k}.png"))),
            (4 * 160 + 5 * 6, 120 + 18 + 2 * 6)
        );
        assert!(e["final_distance_m"].as_f64().unwrap() >= 0.0);
    }
    assert!(report["render_fps"].as_f64().unwrap() > 0.0);
    // Sheet tiles fall on GIF frames: each state is drawn once.
    assert_eq!(report["frames_rendered"], 2 * 11, "{report}");

    let ddpg = dir.path().join("ddpg");
    let a = args(&ckpt("fetch-push-ddpg"), &ddpg);
    let mut a: Vec<&str> = a.iter().map(String::as_str).collect();
    a[4] = "1";
    ok(&a);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ddpg.join("render.json")).unwrap()).unwrap();
    assert_eq!(report["target_drawn"], false);
    assert_eq!(report["algo"], "ddpg");
    assert!(is_png(&ddpg.join("episode-0.png")));

    let err = fails(&[
        "render",
        "--run",
        &ckpt("fetch-push-pqm"),
        "--camera",
        "ceiling",
        "--out",
        dir.path().join("bad").to_str().unwrap(),
    ]);
    assert!(
        err.contains("unknown camera `ceiling`") && err.contains("head_camera_rgb"),
        "{err}"
    );
    let err = fails(&[
        "render",
        "--run",
        &ckpt("fetch-push-pqm"),
        "--width",
        "9000",
        "--out",
        dir.path().join("bad").to_str().unwrap(),
    ]);
    assert!(err.contains("9000") && err.contains("4096"), "{err}");
}

/// Without an OpenGL driver (here: EGL told to load none), rendering fails
/// with an error naming what to install, and everything else still works.
#[test]
fn render_without_a_gl_driver_says_what_to_install() {
    let dir = tempfile::tempdir().unwrap();
    let run = format!(
        "{}/../../checkpoints/fetch-reach-pqm",
        env!("CARGO_MANIFEST_DIR")
    );
    let no_gl = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_pqm"))
            .args(args)
            .env("RUST_LOG", "warn")
            .env(
                "__EGL_VENDOR_LIBRARY_FILENAMES",
                "/nonexistent/egl_vendor.json",
            )
            .env("LIBGL_ALWAYS_SOFTWARE", "1")
            .output()
            .unwrap()
    };
    let out = no_gl(&[
        "render",
        "--run",
        &run,
        "--episodes",
        "1",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "rendered without a driver?");
    assert!(
        err.contains("no OpenGL driver") && err.contains("libegl-mesa0"),
        "{err}"
    );
    assert!(
        out.status.code() == Some(1),
        "ended by a signal or a crash: {:?}\n{err}",
        out.status
    );
    let out = no_gl(&["evaluate", "--run", &run, "--episodes", "2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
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

/// `pqm echo camera/image_raw --save / --gif` against a serving fetch_sim
/// with its camera on (the node binaries are built beside `pqm`).
#[test]
fn echo_saves_the_camera_frame_as_png_and_gif() {
    let bin = Path::new(env!("CARGO_BIN_EXE_pqm")).parent().unwrap();
    let sim_bin = bin.join("fetch_sim");
    assert!(
        sim_bin.exists(),
        "{} is missing: cargo build -p pqm_nodes (cargo test --workspace builds it)",
        sim_bin.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let domain = "91";
    let mut sim = Command::new(&sim_bin)
        .args([
            "--ros-args",
            "-p",
            "env:=fetch-push",
            "-p",
            "mode:=serve",
            "-p",
            "clock_mode:=realtime",
            "-p",
            "policy:=zero",
            "-p",
            "episode_len:=1000",
            "-p",
            "camera_hz:=8.0",
            "-p",
            "camera_width:=120",
            "-p",
            "camera_height:=90",
        ])
        .env("ROS_DOMAIN_ID", domain)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The goal is latched (transient local): the simulator takes it even
    // though no aimer answers (`pqm goal` then gives up waiting).
    let _ = pqm(&[
        "goal",
        "push",
        "1.3",
        "0.75",
        "0.42",
        "--domain-id",
        domain,
        "--timeout",
        "3",
    ]);
    let png = dir.path().join("frame.png");
    let gif = dir.path().join("frames.gif");
    let saved = pqm(&[
        "echo",
        "camera/image_raw",
        "--domain-id",
        domain,
        "--save",
        png.to_str().unwrap(),
        "--timeout",
        "30",
    ]);
    let many = pqm(&[
        "echo",
        "camera/image_raw",
        "--domain-id",
        domain,
        "--gif",
        gif.to_str().unwrap(),
        "--count",
        "4",
        "--timeout",
        "30",
    ]);
    let _ = sim.kill();
    let _ = sim.wait();
    assert!(
        saved.status.success(),
        "{}",
        String::from_utf8_lossy(&saved.stderr)
    );
    let line: serde_json::Value = serde_json::from_str(
        String::from_utf8_lossy(&saved.stdout)
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(line["data_bytes"], 120 * 90 * 3);
    assert_eq!(line["encoding"], "rgb8");
    assert_eq!(png_size(&png), (120, 90));
    assert!(
        many.status.success(),
        "{}",
        String::from_utf8_lossy(&many.stderr)
    );
    assert_eq!(gif_frames(&gif), 4);
    let err = fails(&["echo", "joint_states", "--save", "x.png", "--count", "1"]);
    assert!(err.contains("camera/image_raw"), "{err}");
}

#[test]
fn bad_task_lists_and_definitions_stop_a_multi_task_run_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let out = out.to_str().unwrap();
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "--env",
            "fetch-pick-and-place",
            "--algo",
            "pqm",
            "--epochs",
            "1",
            "--out",
            out,
        ];
        args.extend(extra);
        fails(&args)
    };
    let e = train(&["--tasks", "reach,teleport"]);
    assert!(
        e.contains("unknown task `teleport`") && e.contains("pick_and_place"),
        "{e}"
    );
    let e = train(&["--tasks", "reach,reach"]);
    assert!(e.contains("defined twice"), "{e}");
    let file = dir.path().join("tasks.yaml");
    std::fs::write(
        &file,
        "- name: lift\n  coordinates: [object_height]\n  region: {half_width: 0.1, height: table}\n",
    )
    .unwrap();
    let e = train(&["--tasks", "lift", "--task-file", file.to_str().unwrap()]);
    assert!(
        e.contains("object_height") && e.contains("tasks.yaml"),
        "{e}"
    );
    std::fs::write(
        &file,
        "- name: lift\n  coordinates: [object_z]\n  region: {half_width: 0.1, height: table}\n  tolerance: 0\n",
    )
    .unwrap();
    let e = train(&["--tasks", "lift", "--task-file", file.to_str().unwrap()]);
    assert!(
        e.contains("`tolerance`") && e.contains("task `lift`"),
        "{e}"
    );
    let e = fails(&[
        "train",
        "--env",
        "fetch-pick-and-place",
        "--algo",
        "ddpg",
        "--tasks",
        "reach,push",
        "--out",
        out,
    ]);
    assert!(e.contains("--tasks needs --algo pqm"), "{e}");
    let src = format!(
        "{}/../../checkpoints/fetch-pick-and-place-pqm-epoch96",
        env!("CARGO_MANIFEST_DIR")
    );
    let e = train(&[
        "--tasks",
        "reach,push",
        "--transfer-from",
        &src,
        "--aimer-from",
        "push",
    ]);
    assert!(e.contains("TASK=SOURCE_TASK"), "{e}");
    // A single-task run has no tasks to pick from.
    let e = fails(&[
        "evaluate",
        "--run",
        &src,
        "--task",
        "push",
        "--episodes",
        "1",
    ]);
    assert!(
        e.contains("--task push") && e.contains("serves one task"),
        "{e}"
    );
    assert!(
        !Path::new(out).join("model").exists(),
        "nothing was trained"
    );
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

/// A flag of the other environment family is refused, named, before any
/// training starts.
#[test]
fn flags_that_do_not_apply_to_the_environment_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let out_s = out.to_str().unwrap();
    let err = fails(&[
        "train",
        "--env",
        "fetch-reach",
        "--bits",
        "8",
        "--epsilon",
        "0.2",
        "--out",
        out_s,
    ]);
    assert!(
        err.contains("--bits, --epsilon do not apply to a Fetch run"),
        "{err}"
    );
    let err = fails(&[
        "train",
        "--moved-share",
        "0.5",
        "--epochs",
        "1",
        "--out",
        out_s,
    ]);
    assert!(
        err.contains("--moved-share does not apply to a bit-flip run"),
        "{err}"
    );
    // Every flag under the Fetch headings is refused for bit-flip, in
    // `--help` order; the run's own flags are not.
    let err = fails(&[
        "train",
        "--seed",
        "3",
        "--tasks",
        "reach,push",
        "--lr",
        "0.001",
        "--epochs",
        "1",
        "--out",
        out_s,
    ]);
    assert!(
        err.contains("--lr, --tasks do not apply to a bit-flip run"),
        "{err}"
    );
    // A learner of the other action space is refused by name.
    let err = fails(&["train", "--algo", "ddpg", "--epochs", "1", "--out", out_s]);
    assert!(
        err.contains("--algo ddpg needs continuous actions"),
        "{err}"
    );
    let err = fails(&[
        "train",
        "--env",
        "fetch-reach",
        "--algo",
        "dqn",
        "--epochs",
        "1",
        "--out",
        out_s,
    ]);
    assert!(err.contains("--algo dqn needs discrete actions"), "{err}");
    assert!(
        !out.exists(),
        "nothing is written for a refused command line"
    );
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
    assert_eq!(config(&third), RunConfig::Fetch(fetch));
    let curve = std::fs::read_to_string(format!("{third}/curve.csv")).unwrap();
    let row = curve.lines().nth(1).unwrap().to_string();
    assert!(row.starts_with("1,200,80,"), "{row}");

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
