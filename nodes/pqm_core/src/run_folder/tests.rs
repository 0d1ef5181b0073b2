use super::*;
use crate::agent::{ContinuousAlgo, DiscreteAlgo};
use crate::CoreError;

fn bitflip() -> TrainConfig {
    TrainConfig::bitflip(6, "first", DiscreteAlgo::Pqm, 3, 2)
}

fn fetch() -> ContinuousTrainConfig {
    ContinuousTrainConfig::fetch("fetch-push", ContinuousAlgo::Pqm, 1, 4)
}

fn written() -> Written {
    Written::Train {
        epoch: 2,
        env_steps: 640,
        opt_steps: 80,
        dropped_episodes: 1,
    }
}

fn write(folder: &RunFolder, text: &str) {
    std::fs::create_dir_all(folder.model_dir()).unwrap();
    std::fs::write(folder.manifest_path(), text).unwrap();
}

#[test]
fn manifests_of_both_families_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let folder = RunFolder::new(dir.path());
    for run in [RunConfig::Bitflip(bitflip()), RunConfig::Fetch(fetch())] {
        let manifest = Manifest::new(run, written());
        folder.write_manifest(&manifest, "a test run").unwrap();
        let text = std::fs::read_to_string(folder.manifest_path()).unwrap();
        assert!(text.starts_with("# a test run\nformat: 2\n"), "{text}");
        assert!(text.contains("program: train"), "{text}");
        assert_eq!(folder.read_manifest().unwrap(), manifest);
    }
    assert_eq!(folder.read_fetch().unwrap(), fetch());
    let err = folder.read_bitflip().unwrap_err();
    assert!(
        matches!(
            err,
            RunFolderError::Family {
                found: "Fetch",
                wanted: "a bit-flip",
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string()
            .contains("describes a Fetch run; a bit-flip run is needed"),
        "{err}"
    );
}

#[test]
fn the_bitflip_manifest_of_format_1_still_reads() {
    #[derive(Serialize)]
    struct V1 {
        format: u32,
        config: TrainConfig,
        epoch: usize,
        env_steps: u64,
        opt_steps: u64,
    }
    let dir = tempfile::tempdir().unwrap();
    let folder = RunFolder::new(dir.path());
    let v1 = V1 {
        format: 1,
        config: bitflip(),
        epoch: 5,
        env_steps: 960,
        opt_steps: 200,
    };
    write(&folder, &serde_norway::to_string(&v1).unwrap());
    let (manifest, config) = folder.read_bitflip().unwrap();
    assert_eq!(config, bitflip());
    assert_eq!(manifest.format, 1);
    assert_eq!(manifest.epoch(), Some(5));
}

#[test]
fn the_bare_fetch_configuration_written_before_still_reads() {
    let dir = tempfile::tempdir().unwrap();
    let folder = RunFolder::new(dir.path());
    let text = format!(
        "# pqm continuous-control run: epoch 3\n{}",
        serde_norway::to_string(&fetch()).unwrap()
    );
    write(&folder, &text);
    assert_eq!(folder.read_fetch().unwrap(), fetch());
    let manifest = folder.read_manifest().unwrap();
    assert_eq!((manifest.format, manifest.written_by), (0, None));
}

#[test]
fn anything_else_is_refused_naming_the_file_and_the_fault() {
    let dir = tempfile::tempdir().unwrap();
    let folder = RunFolder::new(dir.path());
    let err = folder.read_manifest().unwrap_err();
    assert!(matches!(err, RunFolderError::NoManifest { .. }), "{err}");
    let cases = [
        (
            "format: 7\n",
            "manifest format 7; this build reads formats 1 and 2",
        ),
        ("format: two\n", "`format` is not a whole number"),
        ("- a\n- list\n", "not a YAML mapping"),
        ("weights: x\n", "no `format`"),
        (
            "env: fetch-push\nalgo: pqm\n",
            "neither a manifest nor a Fetch configuration",
        ),
        ("format: 2\nfamily: chess\nconfig: {}\n", "chess"),
        (": : :\n", "is not a run manifest"),
    ];
    for (text, expected) in cases {
        write(&folder, text);
        let err = folder.read_manifest().unwrap_err().to_string();
        assert!(err.contains(expected), "{text:?}: {err}");
        assert!(err.contains("config.yaml"), "{err}");
    }
}

fn tensors(value: f32) -> Vec<(String, Tensor)> {
    let t = Tensor::new(&[value, value], &Device::Cpu).unwrap();
    vec![("w".to_string(), t)]
}

/// The value a resume file holds, and its metadata.
fn restore(_: &Path, map: TensorMap, _: &str, json: &str) -> Result<(f32, String)> {
    let w = map["w"].to_vec1::<f32>()?;
    if w[0] < 0.0 {
        return Err(CoreError::Config("a refused value".into()));
    }
    Ok((w[0], json.to_string()))
}

#[test]
fn the_resume_file_rotates_and_a_refused_one_falls_back_to_the_previous() {
    let dir = tempfile::tempdir().unwrap();
    let folder = RunFolder::new(dir.path());
    let cpu = &Device::Cpu;
    assert!(!folder.has_resume());
    assert!(folder.resume_with(&["k"], cpu, restore).unwrap().is_none());
    folder
        .write_resume(&tensors(1.0), "k", "one".into())
        .unwrap();
    assert!(!folder.previous_resume_path().exists());
    folder
        .write_resume(&tensors(2.0), "k", "two".into())
        .unwrap();
    let (path, got) = folder.resume_with(&["k"], cpu, restore).unwrap().unwrap();
    assert_eq!((path, got), (folder.resume_path(), (2.0, "two".into())));
    // The last one refused by the loader: the previous one is taken.
    folder
        .write_resume(&tensors(-3.0), "k", "three".into())
        .unwrap();
    let (path, got) = folder.resume_with(&["k"], cpu, restore).unwrap().unwrap();
    assert_eq!(
        (path, got),
        (folder.previous_resume_path(), (2.0, "two".into()))
    );
    // Truncated, and of another program: both refused, both named.
    let bytes = std::fs::read(folder.resume_path()).unwrap();
    std::fs::write(folder.resume_path(), &bytes[..bytes.len() / 2]).unwrap();
    let err = folder
        .resume_with(&["other"], cpu, restore)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no usable resume file"), "{err}");
    assert!(err.contains("resume.safetensors refused"), "{err}");
    assert!(
        err.contains("resume.previous.safetensors refused") && err.contains("no `other` metadata"),
        "{err}"
    );
}

/// A file under an older key is read when the loader still knows it,
/// and the loader is told which key it was under.
#[test]
fn a_resume_file_under_an_older_key_is_read_and_its_key_named() {
    let dir = tempfile::tempdir().unwrap();
    let folder = RunFolder::new(dir.path());
    folder
        .write_resume(&tensors(1.0), "old", "legacy".into())
        .unwrap();
    let keyed = |_: &Path, _: TensorMap, key: &str, json: &str| -> Result<String> {
        Ok(format!("{key}:{json}"))
    };
    let (_, got) = folder
        .resume_with(&["new", "old"], &Device::Cpu, keyed)
        .unwrap()
        .unwrap();
    assert_eq!(got, "old:legacy");
    folder
        .write_resume(&tensors(2.0), "new", "current".into())
        .unwrap();
    let (_, got) = folder
        .resume_with(&["new", "old"], &Device::Cpu, keyed)
        .unwrap()
        .unwrap();
    assert_eq!(got, "new:current");
    let err = folder
        .resume_with(&["other", "older"], &Device::Cpu, keyed)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no `other` or `older` metadata"), "{err}");
}

#[test]
fn a_task_of_a_run_of_several_keys_its_replay_by_its_name() {
    assert_eq!(replay_key(None), "replay");
    assert_eq!(replay_key(Some("push")), "replay@push");
}
