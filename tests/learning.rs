//! Learning, checkpoint and transfer tests of the core on small bit-flip
//! problems (in one process, no DDS).

use candle_core::Device;
use pqm_core::checkpoint::load_tensors;
use pqm_core::curve::epochs_to_reach;
use pqm_core::run_folder::{RunConfig, RunFolder, Written};
use pqm_core::train::load_agent;
use pqm_core::{Agent, AnyAgent, BitFlipTrainer, DiscreteAlgo, TrainConfig};

fn config(bits: usize, task: &str, algo: DiscreteAlgo, seed: u64, epochs: usize) -> TrainConfig {
    TrainConfig::bitflip(bits, task, algo, seed, epochs)
}

fn train(config: TrainConfig) -> (BitFlipTrainer, Vec<pqm_core::EpochRecord>) {
    let mut trainer = BitFlipTrainer::new(config.clone(), &Device::Cpu).unwrap();
    let records = (0..config.epochs)
        .map(|_| trainer.run_epoch().unwrap())
        .collect();
    (trainer, records)
}

fn flat(t: &candle_core::Tensor) -> Vec<u32> {
    t.flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
        .into_iter()
        .map(f32::to_bits)
        .collect()
}

#[test]
fn pqm_learns_8_bit_flip() {
    // Random greedy play reaches a 4-bit goal in 4 steps far less often; PQM
    // must reach 0.9 success within 60 epochs.
    let (_, records) = train(config(8, "first", DiscreteAlgo::Pqm, 1, 60));
    let reached = epochs_to_reach(&records, 0.9);
    assert!(
        reached.is_some(),
        "PQM never reached 0.9: {:?}",
        records.iter().map(|r| r.success_rate).collect::<Vec<_>>()
    );
    let last10: f64 = records[50..].iter().map(|r| r.success_rate).sum::<f64>() / 10.0;
    assert!(
        last10 >= 0.9,
        "mean success over the last 10 epochs {last10}"
    );
}

#[test]
fn dqn_learns_8_bit_flip() {
    let (_, records) = train(config(8, "last", DiscreteAlgo::Dqn, 2, 60));
    let last10: f64 = records[50..].iter().map(|r| r.success_rate).sum::<f64>() / 10.0;
    assert!(
        last10 >= 0.9,
        "DQN mean success over the last 10 epochs {last10}"
    );
}

#[test]
fn checkpoints_round_trip_bit_exactly_and_record_progress() {
    let dir = tempfile::tempdir().unwrap();
    let (trainer, _) = train(config(6, "first", DiscreteAlgo::Pqm, 3, 3));
    trainer.save(dir.path()).unwrap();
    let saved = trainer.agent().weights().unwrap();
    let (config, loaded) = load_agent(dir.path(), &Device::Cpu).unwrap();
    assert_eq!(&config, trainer.config());
    let manifest = RunFolder::new(dir.path()).read_manifest().unwrap();
    assert_eq!(manifest.format, pqm_core::run_folder::MANIFEST_FORMAT);
    assert_eq!(manifest.run, RunConfig::Bitflip(config));
    let Some(Written::Train {
        epoch, opt_steps, ..
    }) = manifest.written_by
    else {
        panic!("a bit-flip run folder records its progress: {manifest:?}")
    };
    assert_eq!((epoch, opt_steps), (3, 120));
    let reloaded = loaded.weights().unwrap();
    assert_eq!(saved.len(), reloaded.len());
    for ((name_a, a), (name_b, b)) in saved.iter().zip(&reloaded) {
        assert_eq!(name_a, name_b);
        if a.dtype() == candle_core::DType::F32 {
            assert_eq!(flat(a), flat(b), "{name_a} differs after reload");
        } else {
            assert_eq!(
                a.to_vec1::<f64>().unwrap(),
                b.to_vec1::<f64>().unwrap(),
                "{name_a}"
            );
        }
    }
    // Same weights, same greedy decisions.
    let states = vec![0.0, 1.0, 0.0, 1.0, 1.0, 0.0];
    let goals = vec![1.0, 1.0, 1.0];
    assert_eq!(
        trainer.agent().greedy(&states, &goals).unwrap(),
        loaded.greedy(&states, &goals).unwrap()
    );
}

#[test]
fn transfer_takes_the_metric_and_trains_a_fresh_aimer() {
    let dir = tempfile::tempdir().unwrap();
    let (source, _) = train(config(6, "last", DiscreteAlgo::Pqm, 4, 2));
    source.save(dir.path()).unwrap();
    let mut cfg = config(6, "first", DiscreteAlgo::Pqm, 5, 1);
    cfg.transfer_from = Some(dir.path().to_path_buf());
    let target = BitFlipTrainer::new(cfg.clone(), &Device::Cpu).unwrap();
    let src = load_tensors(&RunFolder::new(dir.path()).weights_path(), &Device::Cpu).unwrap();
    let AnyAgent::Pqm(_) = target.agent() else {
        panic!("expected PQM")
    };
    let got: std::collections::HashMap<_, _> =
        target.agent().weights().unwrap().into_iter().collect();
    for name in ["metric.0.weight", "metric.1.bias", "metric_target.0.weight"] {
        assert_eq!(flat(&got[name]), flat(&src[name]), "{name} not transferred");
    }
    assert_ne!(
        flat(&got["aimer.0.weight"]),
        flat(&src["aimer.0.weight"]),
        "the aimer must start fresh"
    );
    // A fresh run with the same seed and no transfer has a different metric.
    cfg.transfer_from = None;
    let scratch = BitFlipTrainer::new(cfg, &Device::Cpu).unwrap();
    let fresh: std::collections::HashMap<_, _> =
        scratch.agent().weights().unwrap().into_iter().collect();
    assert_ne!(
        flat(&fresh["metric.0.weight"]),
        flat(&src["metric.0.weight"])
    );
}

#[test]
fn transfer_from_a_run_of_another_size_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (source, _) = train(config(6, "last", DiscreteAlgo::Pqm, 4, 1));
    source.save(dir.path()).unwrap();
    let mut cfg = config(8, "first", DiscreteAlgo::Pqm, 5, 1);
    cfg.transfer_from = Some(dir.path().to_path_buf());
    let err = BitFlipTrainer::new(cfg, &Device::Cpu)
        .err()
        .expect("must refuse")
        .to_string();
    assert!(err.contains("6 bits") && err.contains("8 bits"), "{err}");
}

#[test]
fn bad_configuration_names_the_field_and_range() {
    let mut cfg = config(8, "first", DiscreteAlgo::Pqm, 1, 1);
    cfg.epsilon = 1.5;
    let err = BitFlipTrainer::new(cfg, &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("`epsilon` = 1.5") && err.contains("0.0..=1.0"),
        "{err}"
    );
    let err = BitFlipTrainer::new(config(8, "3,9", DiscreteAlgo::Pqm, 1, 1), &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("coordinate 9 is out of range") && err.contains("0..=7"),
        "{err}"
    );
    let err = BitFlipTrainer::new(config(8, "middle", DiscreteAlgo::Dqn, 1, 1), &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("unknown task `middle`"), "{err}");
}
