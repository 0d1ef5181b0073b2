//! `pqm --help`, and bad input refused with an error naming the problem.

use super::*;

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
    // The learner settings declared in the core are flags, each with its
    // declaration's meaning and the preset's value.
    for knob in &pqm_core::continuous::knobs::KNOBS {
        let flag = format!("--{} <", knob.name.replace('_', "-"));
        let line = help.lines().position(|l| l.contains(&flag));
        let text = line.map(|i| {
            help.lines()
                .skip(i + 1)
                .take(3)
                .collect::<Vec<_>>()
                .join(" ")
        });
        let text = text.unwrap_or_else(|| panic!("train --help lacks {flag}:\n{help}"));
        assert!(
            text.contains(&knob.doc[..20])
                && text.contains(&format!("[default: {}]", knob.default_text())),
            "{flag}: {text}"
        );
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
fn bad_input_gets_errors_that_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    let out_s = out.to_str().unwrap();
    let err = fails(&[
        "train",
        "--env",
        "fetch-push",
        "--batch-size",
        "2.5",
        "--out",
        out_s,
    ]);
    assert!(
        err.contains("--batch-size") && err.contains("a whole number in 1..=65536"),
        "{err}"
    );
    for change in [
        &["--replay-k", "2"][..],
        &["--collect-ahead"],
        &["--parallel-updates"],
    ] {
        let mut line = vec!["train", "--env", "fetch-push", "--resume", out_s];
        line.extend_from_slice(change);
        let err = fails(&line);
        assert!(
            err.contains(&format!("{} cannot change with --resume", change[0])),
            "{err}"
        );
    }
    let err = fails(&["train", "--collect-ahead", "--epochs", "1", "--out", out_s]);
    assert!(
        err.contains("--collect-ahead does not apply to a bit-flip run"),
        "{err}"
    );
    let err = fails(&[
        "train",
        "--env",
        "fetch-reach",
        "--algo",
        "ddpg",
        "--parallel-updates",
        "--out",
        out_s,
    ]);
    assert!(err.contains("--parallel-updates needs --algo pqm"), "{err}");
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
