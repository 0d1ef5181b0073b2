//! Tests of trainer_node's learner, parameters and checkpoint keys.

use super::checkpoint::{legacy_replay_key, saved_key, LEGACY_KEY};
use super::*;
use crate::runtime::params::Params;
use pqm_core::checkpoint::TensorMap;
use pqm_core::continuous::resume::{resume_tensors, ResumeMeta, RESUME_KEY};
use pqm_core::continuous::ContinuousPqmConfig;
use pqm_core::curve::EpochRecord;
use pqm_core::run_folder::replay_key;
use pqm_core::run_folder::to_json;

#[test]
fn a_checkpoint_of_the_old_replay_spelling_is_still_read() {
    let cursor = candle_core::Tensor::new(&[0.0f64, 0.0], &Device::Cpu).unwrap();
    let map = |key: &str| TensorMap::from([(format!("{key}.cursor"), cursor.clone())]);
    let (new, old) = (replay_key(Some("push")), legacy_replay_key(1, "fetch-push"));
    assert_eq!(
        (new.as_str(), old.as_str()),
        ("replay@push", "replay@fetch-push")
    );
    assert_eq!(saved_key(new.clone(), old.clone(), &map(&old)), old);
    assert_eq!(saved_key(new.clone(), old.clone(), &map(&new)), new);
    // Neither: the current spelling, which the error then names.
    assert_eq!(saved_key(new.clone(), old, &map("replay@reach")), new);
    assert_eq!(legacy_replay_key(0, "fetch-push"), "replay");
}

fn params(overrides: &[(&str, &str)]) -> (NetParams, TrainerParams, KnobValues) {
    let overrides: Vec<(String, String)> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let sources = crate::runtime::params::ParamSources {
        files: &[],
        overrides: &overrides,
    };
    let specs = spec().params;
    let (p, _) = Params::resolve(&specs, "/trainer_node", &sources).unwrap();
    (
        NetParams::read(&p),
        TrainerParams::read(&p),
        KnobValues::read(&p),
    )
}

/// Every learner option `pqm train` takes reaches the trainer's
/// learner: the PQM's hyper-parameters from `pqm_config`'s file (as
/// `--pqm-config`), the sizes, batch, rate and schedule on top; the
/// defaults are the preset's.
#[test]
fn the_parameters_set_every_learner_option() {
    let (net, tp, kv) = params(&[]);
    let (t, _) = learner(&net, &tp, &kv).unwrap();
    let preset = preset();
    assert_eq!(t.config.pqm, ContinuousPqmConfig::default());
    assert_eq!(
        (t.config.episodes_per_cycle, t.config.opt_steps_per_cycle),
        (preset.episodes_per_cycle, preset.opt_steps_per_cycle)
    );
    assert_eq!(
        (t.config.buffer_size, t.config.moved_min_motion),
        (preset.buffer_size, preset.moved_min_motion)
    );
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("pqm.yaml");
    std::fs::write(&file, "lambda1: 7.0\npolyak: 0.9\nbatch_size: 4\n").unwrap();
    let file_arg = file.display().to_string();
    let (net, tp, kv) = params(&[
        ("pqm_config", &file_arg),
        ("hidden", "[8]"),
        ("aimer_hidden", "[8]"),
        ("batch_size", "32"),
        ("lr", "0.0005"),
        ("episodes_per_cycle", "4"),
        ("moved_share", "0.5"),
        ("replay_k", "2.0"),
    ]);
    let (t, _) = learner(&net, &tp, &kv).unwrap();
    let pqm = &t.config.pqm;
    assert_eq!((pqm.lambda1, pqm.polyak), (7.0, 0.9));
    assert_eq!(
        (pqm.hidden.clone(), pqm.batch_size, pqm.adam.lr),
        (vec![8], 32, 0.0005)
    );
    assert_eq!(
        (
            t.config.episodes_per_cycle,
            t.config.opt_steps_per_cycle,
            t.config.moved_share
        ),
        (4, 80, 0.5)
    );
    assert_eq!(t.config.replay_k, 2.0);
    std::fs::write(&file, "lambda_one: 7.0\n").unwrap();
    let err = learner(&net, &tp, &kv).err().unwrap().to_string();
    assert!(
        err.contains("pqm_config") && err.contains("lambda_one"),
        "{err}"
    );
}

/// A learner setting left at its parameter's default sets nothing: the
/// run keeps `pqm_config`'s value (a full trainer) or `init_weights`'s run's
/// (a new task); one given wins, but for what a new task keeps of its run.
#[test]
fn a_learner_setting_left_at_its_default_keeps_the_runs_value() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("pqm.yaml");
    let file_arg = file.display().to_string();
    let preset = preset();
    std::fs::write(&file, "batch_size: 4\naimer_anchor_weight: 3.0\n").unwrap();
    let (net, tp, kv) = params(&[("pqm_config", &file_arg), ("hidden", "[8]")]);
    let (t, _) = learner(&net, &tp, &kv).unwrap();
    assert_eq!(
        (t.config.pqm.batch_size, t.config.pqm.aimer_anchor_weight),
        (4, 3.0)
    );
    // A new task's trainer keeps the run's sampling, takes its own sizes
    // and anchor where given, and the run's where not.
    let mut run = preset.clone();
    (run.moved_share, run.pqm.aimer_anchor_weight) = (0.25, 2.0);
    let (_, _, defaults) = params(&[]);
    defaults.apply(&mut run, true).unwrap();
    assert_eq!(
        (run.pqm.batch_size, run.pqm.aimer_anchor_weight),
        (256, 2.0)
    );
    let (_, _, given) = params(&[
        ("batch_size", "32"),
        ("moved_share", "0.5"),
        ("replay_k", "2.0"),
        ("aimer_anchor_weight", "5.0"),
    ]);
    given.apply(&mut run, true).unwrap();
    assert_eq!(
        (run.moved_share, run.replay_k, run.pqm.batch_size),
        (0.25, 4.0, 32)
    );
    assert_eq!(run.pqm.aimer_anchor_weight, 5.0);
}

/// Each record's epoch, environment steps and optimisation steps.
fn counts(records: &[EpochRecord]) -> Vec<(usize, u64, u64)> {
    records
        .iter()
        .map(|e| (e.epoch, e.env_steps, e.opt_steps))
        .collect()
}

/// A small trainer in `run` of one-cycle epochs, and an epoch of it (one
/// episode, its steps, the epoch closed).
fn small_trainer(run: &str) -> (NetParams, TrainerParams, KnobValues) {
    params(&[
        ("checkpoint_dir", run),
        ("hidden", "[8]"),
        ("aimer_hidden", "[8]"),
        ("batch_size", "4"),
        ("episodes_per_cycle", "1"),
        ("opt_steps_per_episode", "2"),
        ("cycles_per_epoch", "1"),
    ])
}

fn train_an_epoch(t: &mut Trainer, shape: ReplayShape) {
    let episode = Episode {
        states: vec![0.5; (shape.episode_len + 1) * shape.state_dim],
        actions: vec![0.0; shape.episode_len * shape.action_dim],
        goal: vec![1.3; shape.goal_dim],
    };
    t.take_episode(0, &episode, shape.episode_len as u64)
        .unwrap();
    t.stream.train(&mut t.learner, 10).unwrap();
    assert!(t.stream.epoch_done(&t.learner));
    t.close_epoch(shape.episode_len).unwrap();
}

/// A checkpoint trainer_node wrote before the one resume format (its own
/// metadata key and fields) still resumes, counts, sequence book and
/// curve (from curve.csv) continued; a `pqm train` run's resume file is
/// refused, naming what it is.
#[test]
fn a_checkpoint_of_the_old_metadata_is_still_read_and_a_pqm_train_one_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("trainer").display().to_string();
    let (net, tp, kv) = small_trainer(&run);
    let (mut t, shape) = learner(&net, &tp, &kv).unwrap();
    train_an_epoch(&mut t, shape);
    t.seq.accept("sim_a", 0, 1);
    t.save().unwrap();
    let tensors = resume_tensors(t.learner.agent(), &t.replay_keys(), t.learner.buffers()).unwrap();
    let legacy = to_json(&t.legacy_meta()).unwrap();
    t.folder.write_resume(&tensors, LEGACY_KEY, legacy).unwrap();

    let (mut again, _) = learner(&net, &tp, &kv).unwrap();
    assert_eq!(again.resume().unwrap(), Some(t.folder.resume_path()));
    assert_eq!(
        (again.episodes, again.version, again.learner.steps()),
        (t.episodes, t.version, t.learner.steps())
    );
    assert_eq!(again.seq, t.seq);
    assert_eq!(counts(again.learner.records()), counts(t.learner.records()));

    let progress = pqm_core::train::Progress {
        records: Vec::new(),
        ..t.learner.progress()
    };
    let offline = ResumeMeta::<()>::new(t.config.clone(), progress, None);
    t.folder
        .write_resume(&tensors, RESUME_KEY, to_json(&offline).unwrap())
        .unwrap();
    std::fs::remove_file(t.folder.previous_resume_path()).unwrap();
    let (mut third, _) = learner(&net, &tp, &kv).unwrap();
    let err = format!("{:#}", third.resume().unwrap_err());
    assert!(err.contains("a `pqm train` run's resume file"), "{err}");
}

/// A restarted trainer continues its curve where it stopped: its epochs,
/// and in the next row the environment steps, optimisation steps and wall
/// time counted on from the checkpoint's, not from zero.
#[test]
fn a_restart_continues_the_curve_and_its_counts() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("trainer").display().to_string();
    let (net, tp, kv) = small_trainer(&run);
    let (mut t, shape) = learner(&net, &tp, &kv).unwrap();
    let steps = shape.episode_len as u64;
    train_an_epoch(&mut t, shape);
    train_an_epoch(&mut t, shape);
    t.save().unwrap();
    assert_eq!(
        counts(t.learner.records()),
        [(1, steps, 2), (2, 2 * steps, 4)]
    );

    let (mut again, _) = learner(&net, &tp, &kv).unwrap();
    assert!(again.resume().unwrap().is_some());
    let before = again.learner.records().to_vec();
    assert_eq!(counts(&before), counts(t.learner.records()));
    train_an_epoch(&mut again, shape);
    let (last, next) = (before[1], again.learner.records()[2]);
    assert_eq!(
        (next.epoch, next.env_steps, next.opt_steps),
        (3, last.env_steps + steps, last.opt_steps + 2),
        "{before:?} then {next:?}"
    );
    assert!(next.wall_s >= last.wall_s, "{before:?} then {next:?}");
}

/// Every tensor of `agent`'s weights but the task-named copies of the
/// aimers, as numbers.
fn plain_weights(agent: &dyn ContinuousAgent) -> Vec<(String, Vec<f64>)> {
    let mut values = pqm_core::checkpoint::tensor_values(agent.weights().unwrap()).unwrap();
    values.retain(|(k, _)| !k.starts_with("aimer@"));
    values
}

/// One assembly: a trainer's fresh networks are those a serving node
/// builds from the same parameters, draw for draw (both are the core's
/// `assemble_pqm`); the trainer's first aimer is also saved under its task.
#[test]
fn a_trainers_fresh_networks_are_a_serving_nodes() {
    let (net, tp, kv) = params(&[("env", "fetch-push"), ("seed", "5"), ("hidden", "[16]")]);
    let (t, _) = learner(&net, &tp, &kv).unwrap();
    let served =
        crate::serving::model::Model::fresh(FetchModel::Push, net.pqm_config(), net.seed).unwrap();
    assert_eq!(
        plain_weights(t.learner.agent()),
        plain_weights(served.agent())
    );
    // A seed of its own draws other networks (the comparison can fail).
    let (net6, tp6, kv6) = params(&[("env", "fetch-push"), ("seed", "6"), ("hidden", "[16]")]);
    let (other, _) = learner(&net6, &tp6, &kv6).unwrap();
    assert_ne!(
        plain_weights(other.learner.agent()),
        plain_weights(served.agent())
    );
    let names: Vec<String> = t
        .learner
        .agent()
        .weights()
        .unwrap()
        .into_iter()
        .map(|(k, _)| k)
        .collect();
    assert!(
        names.iter().any(|k| k.starts_with("aimer@push.")),
        "{names:?}"
    );
}
