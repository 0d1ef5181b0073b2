//! rosbag2 recording and playback (`pqm record`, `pqm bag`) against the
//! serving suite, with an independent reader: the Python `rosbags` package
//! (in `.deps/venv`, which `scripts/setup.sh` installs). The node binaries
//! are built beside `pqm` (`cargo test --workspace` builds them). DDS
//! domains 85 and 86 are these tests' (tests/common lists the others).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
/// The serving suite's `rate_hz` in these tests.
const RATE_HZ: f64 = 25.0;

fn pqm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pqm"))
        .args(args)
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A node process, killed on drop.
struct Node(Child);

impl Drop for Node {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// pqm_node, the reach aimer and fetch_sim serving reach in real time
/// (the camera on, small) on the repository's reach checkpoint.
fn serve(domain: &str, log_dir: &Path) -> Vec<Node> {
    let bin = Path::new(env!("CARGO_BIN_EXE_pqm")).parent().unwrap();
    let weights = format!("weights:={ROOT}/checkpoints/fetch-reach-pqm");
    let rate = format!("rate_hz:={RATE_HZ}");
    let nodes: [(&str, Vec<&str>); 3] = [
        ("pqm_node", vec!["-p", &weights]),
        ("aimer_node", vec!["-p", &weights, "-p", "task:=reach"]),
        (
            "fetch_sim",
            vec![
                "-p",
                "mode:=serve",
                "-p",
                "clock_mode:=realtime",
                "-p",
                &rate,
                "-p",
                "episode_len:=100",
                "-p",
                "camera_hz:=5.0",
                "-p",
                "camera_width:=96",
                "-p",
                "camera_height:=72",
            ],
        ),
    ];
    let started = nodes
        .iter()
        .map(|(name, args)| {
            let bin = bin.join(name);
            assert!(
                bin.exists(),
                "{} is missing: cargo build -p pqm_nodes",
                bin.display()
            );
            let log = std::fs::File::create(log_dir.join(format!("{name}.log"))).unwrap();
            Node(
                Command::new(bin)
                    .arg("--ros-args")
                    .args(args)
                    .env("ROS_DOMAIN_ID", domain)
                    .stdout(log.try_clone().unwrap())
                    .stderr(log)
                    .spawn()
                    .unwrap(),
            )
        })
        .collect();
    std::thread::sleep(Duration::from_secs(2));
    started
}

/// `bag_check.py MODE PATH`'s JSON line.
fn rosbags(mode: &str, path: &Path) -> Value {
    let python = format!("{ROOT}/.deps/venv/bin/python");
    assert!(
        Path::new(&python).exists(),
        "{python} missing: run ./scripts/setup.sh"
    );
    let out = Command::new(python)
        .arg(format!("{ROOT}/tests/python/bag_check.py"))
        .arg(mode)
        .arg(path)
        .output()
        .unwrap();
    assert!(out.status.success(), "bag_check.py {mode}: {}", text(&out));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The recording every test reads: the serving suite (domain 85) during
/// one goal, every topic, 10 s; with the recorder's output.
fn serving_bag() -> &'static (PathBuf, String) {
    static BAG: OnceLock<(PathBuf, String)> = OnceLock::new();
    BAG.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bag_tests");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let _suite = serve("85", &dir);
        let bag = dir.join("serving");
        let recorder = Command::new(env!("CARGO_BIN_EXE_pqm"))
            .args(["record", "-o", bag.to_str().unwrap(), "--duration", "10"])
            .args(["--domain-id", "85"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The recorder finds the topics and its readers match (it reads
        // discovery every second); then the goal, its writer alive while
        // the arm pursues it (--follow), so the recorder matches it too.
        std::thread::sleep(Duration::from_secs(4));
        let goal = pqm(&[
            "goal",
            "reach",
            "1.30",
            "0.80",
            "0.55",
            "--domain-id",
            "85",
            "--timeout",
            "20",
            "--follow",
        ]);
        assert!(goal.status.success(), "{}", text(&goal));
        let recorded = recorder.wait_with_output().unwrap();
        assert!(recorded.status.success(), "pqm record: {}", text(&recorded));
        (bag, String::from_utf8_lossy(&recorded.stdout).into_owned())
    })
}

/// `TOPIC  TYPE  N messages, L lost` lines of the recorder's report.
fn reported_counts(report: &str) -> Vec<(String, u64, u64)> {
    report
        .lines()
        .filter_map(|l| {
            let mut words = l.split_whitespace();
            let topic = words.next()?.to_string();
            let _type = words.next()?;
            let n = words.next()?.parse().ok()?;
            let lost = words.nth(1)?.parse().ok()?;
            Some((topic, n, lost))
        })
        .collect()
}

#[test]
fn a_bag_of_the_serving_suite_reads_back_in_an_independent_reader() {
    let (bag, report) = serving_bag();
    assert!(bag.join("metadata.yaml").is_file() && bag.join("serving_0.mcap").is_file());
    let seen = rosbags("read", bag);
    assert_eq!(seen["errors"], serde_json::json!([]), "{seen}");
    let topics = seen["topics"].as_object().unwrap();
    for want in [
        "/pqm/state",
        "/pqm/goal",
        "/pqm/target",
        "/pqm/action",
        "/clock",
        "/joint_states",
        "/tf",
        "/tf_static",
        "/robot_description",
        "/camera/image_raw",
        "/camera/camera_info",
        "/pqm/markers",
        "/diagnostics",
    ] {
        let t = &topics
            .get(want)
            .unwrap_or_else(|| panic!("{want} not in the bag: {seen}"));
        assert!(t["count"].as_u64().unwrap() > 0, "{want}: {t}");
        assert_eq!(
            t["count"], t["metadata_count"],
            "{want}: MCAP vs metadata.yaml"
        );
        assert_eq!(t["hash_in_bag"], t["hash_of_definition"], "{want}: {t}");
        assert_eq!(t["backwards"], 0, "{want}: log times went back");
    }
    // The latched topics were published before the recorder started.
    for latched in ["/tf_static", "/robot_description", "/pqm/goal"] {
        assert_eq!(
            topics[latched]["qos"],
            serde_json::json!(["transient_local"])
        );
    }
    assert!(seen["urdf_bytes"].as_u64().unwrap() > 1000);
    // The recorder's report: the same counts, nothing lost.
    let counts = reported_counts(report);
    assert_eq!(counts.len(), topics.len(), "{report}");
    for (topic, n, lost) in counts {
        assert_eq!(
            topics[&topic]["count"].as_u64(),
            Some(n),
            "{topic}: {report}"
        );
        assert_eq!(lost, 0, "{topic} lost samples: {report}");
    }
    // States at the simulator's rate.
    let s = &topics["/pqm/state"];
    let span = (s["last_ns"].as_u64().unwrap() - s["first_ns"].as_u64().unwrap()) as f64 * 1e-9;
    let rate = (s["count"].as_f64().unwrap() - 1.0) / span;
    assert!(
        (rate - RATE_HZ).abs() < 0.2 * RATE_HZ,
        "states at {rate:.1} Hz"
    );
    let first_goal: Vec<f64> = serde_json::from_value(seen["first_goal"].clone()).unwrap();
    assert_eq!(first_goal, vec![1.30, 0.80, 0.55]);
    let info = pqm(&["bag", "info", bag.to_str().unwrap()]);
    let info = text(&info);
    assert!(info.contains("Storage id:        mcap"), "{info}");
    assert!(
        info.contains(&format!("Messages:          {}", seen["message_count"])),
        "{info}"
    );
}

#[test]
fn a_bag_cut_short_by_a_killed_recorder_is_recovered() {
    let (bag, _) = serving_bag();
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut");
    std::fs::create_dir(&cut).unwrap();
    let whole = std::fs::read(bag.join("serving_0.mcap")).unwrap();
    // As a killed recorder leaves it: no metadata.yaml, the file ending
    // inside a chunk (two thirds of it).
    std::fs::write(cut.join("cut_0.mcap"), &whole[..whole.len() * 2 / 3]).unwrap();
    let info = text(&pqm(&["bag", "info", cut.to_str().unwrap()]));
    assert!(info.contains("pqm bag recover"), "{info}");
    let recovered = pqm(&["bag", "recover", cut.to_str().unwrap()]);
    assert!(recovered.status.success(), "{}", text(&recovered));
    assert!(cut.join("metadata.yaml").is_file() && cut.join("cut_0.mcap.damaged").is_file());
    let seen = rosbags("read", &cut);
    assert_eq!(seen["errors"], serde_json::json!([]), "{seen}");
    let all = rosbags("read", bag)["message_count"].as_u64().unwrap();
    let kept = seen["message_count"].as_u64().unwrap();
    assert!(
        kept > all / 3 && kept < all,
        "{kept} of {all} messages recovered"
    );
    for (_, t) in seen["topics"].as_object().unwrap() {
        assert_eq!(t["count"], t["metadata_count"], "{t}");
    }
}

#[test]
fn playing_the_bag_into_a_fresh_suite_reproduces_the_goals_answer() {
    let (bag, _) = serving_bag();
    let recorded = rosbags("read", bag)["targets"].clone();
    let dir = tempfile::tempdir().unwrap();
    let _suite = serve("86", dir.path());
    let listener = Command::new(env!("CARGO_BIN_EXE_pqm"))
        .args([
            "echo",
            "pqm/target",
            "--count",
            "3",
            "--timeout",
            "30",
            "--domain-id",
            "86",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let played = pqm(&[
        "bag",
        "play",
        bag.to_str().unwrap(),
        "--topics",
        "/pqm/goal",
        "--domain-id",
        "86",
    ]);
    assert!(played.status.success(), "{}", text(&played));
    assert!(
        text(&played).contains("/pqm/goal  pqm_msgs/msg/Goal  1 published"),
        "{}",
        text(&played)
    );
    let heard = listener.wait_with_output().unwrap();
    assert!(heard.status.success(), "{}", text(&heard));
    let heard: Vec<Value> = String::from_utf8_lossy(&heard.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let floats = |v: &Value| -> Vec<f64> { serde_json::from_value(v.clone()).unwrap() };
    // The first step answered in both (the aimer may see an episode's
    // first state before its goal and answer from the second step on).
    let (target, recorded) = heard
        .iter()
        .find_map(|t| {
            let r = recorded
                .as_array()?
                .iter()
                .find(|r| r["step"] == t["step"])?;
            Some((t.clone(), r.clone()))
        })
        .unwrap_or_else(|| panic!("no step answered in both: {heard:?} vs {recorded}"));
    // float32 fields: the echo prints them shortest, rosbags as float64.
    let same = |a: &[f64], b: &[f64], tol: f64| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
    };
    assert!(
        same(&floats(&target["goal"]), &floats(&recorded["goal"]), 1e-6),
        "{target} vs recorded {recorded}"
    );
    // The same arm at rest, the same weights: the same answer (the target
    // gripper position within 2 mm; the idle arm settles a little longer
    // or shorter before the goal).
    assert!(
        same(
            &floats(&target["target_state"])[..3],
            &floats(&recorded["target_state"])[..3],
            2e-3
        ),
        "{target} vs recorded {recorded}"
    );
}

#[test]
fn playback_keeps_the_recorded_timing_scaled_by_the_rate() {
    let (bag, _) = serving_bag();
    let span_s = rosbags("read", bag)["topics"]["/pqm/state"]
        .as_object()
        .map(|t| (t["last_ns"].as_u64().unwrap() - t["first_ns"].as_u64().unwrap()) as f64 * 1e-9)
        .unwrap();
    let play = |rate: &str| {
        let started = std::time::Instant::now();
        let out = pqm(&[
            "bag",
            "play",
            bag.to_str().unwrap(),
            "--topics",
            "/pqm/state",
            "--rate",
            rate,
            "--wait",
            "0",
            "--domain-id",
            "87",
        ]);
        assert!(out.status.success(), "{}", text(&out));
        assert!(
            text(&out).contains("/pqm/state  pqm_msgs/msg/State"),
            "{}",
            text(&out)
        );
        started.elapsed().as_secs_f64()
    };
    // The 1 s linger and start-up beside the bag's span over the rate.
    let fast = play("4");
    assert!(
        fast >= span_s / 4.0 && fast < span_s / 4.0 + 4.0,
        "rate 4: {fast:.1} s for {span_s:.1} s"
    );
    let slow = play("1");
    assert!(
        slow >= span_s && slow < span_s + 4.0,
        "rate 1: {slow:.1} s for {span_s:.1} s"
    );
    let out = pqm(&["bag", "play", bag.to_str().unwrap(), "--rate", "0"]);
    assert!(
        !out.status.success() && text(&out).contains("--rate"),
        "{}",
        text(&out)
    );
}

#[test]
fn bad_bags_and_topics_are_refused_naming_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothing");
    let out = pqm(&["bag", "info", missing.to_str().unwrap()]);
    assert!(
        !out.status.success() && text(&out).contains("does not exist"),
        "{}",
        text(&out)
    );
    let out = pqm(&["bag", "play", dir.path().to_str().unwrap()]);
    assert!(
        !out.status.success() && text(&out).contains("is not a bag"),
        "{}",
        text(&out)
    );
    let (bag, _) = serving_bag();
    let out = pqm(&[
        "bag",
        "play",
        bag.to_str().unwrap(),
        "--topics",
        "/nope",
        "--domain-id",
        "87",
    ]);
    assert!(
        text(&out).contains("`/nope` is not in the bag") && text(&out).contains("/pqm/state"),
        "{}",
        text(&out)
    );
    // A bag written by another tool whose Goal is not pqm's Goal.
    let forged = dir.path().join("forged");
    rosbags("forge", &forged);
    let out = pqm(&["bag", "play", forged.to_str().unwrap(), "--domain-id", "87"]);
    let said = text(&out);
    assert!(
        !out.status.success() && said.contains("/pqm/goal") && said.contains("another definition"),
        "{said}"
    );
    // Recording into a folder that holds something: refused, nothing written.
    let busy = dir.path().join("busy");
    std::fs::create_dir(&busy).unwrap();
    std::fs::write(busy.join("keep.txt"), "mine").unwrap();
    let out = pqm(&[
        "record",
        "-o",
        busy.to_str().unwrap(),
        "--duration",
        "1",
        "--domain-id",
        "87",
    ]);
    assert!(
        !out.status.success() && text(&out).contains("not empty"),
        "{}",
        text(&out)
    );
    let entries: Vec<_> = std::fs::read_dir(&busy).unwrap().collect();
    assert_eq!(entries.len(), 1);
    let out = pqm(&[
        "record",
        "-o",
        dir.path().join("x").to_str().unwrap(),
        "--exclude",
        "(",
        "--domain-id",
        "87",
    ]);
    assert!(
        !out.status.success() && text(&out).contains("--exclude"),
        "{}",
        text(&out)
    );
}

/// A training suite's episodes as a bag: fetch_sim training FetchReach
/// with random actions (no policy node) on domain 88, its
/// `/pqm/transitions` recorded.
fn training_bag(dir: &Path) -> PathBuf {
    let bag = dir.join("episodes");
    let recorder = Command::new(env!("CARGO_BIN_EXE_pqm"))
        .args(["record", "-o", bag.to_str().unwrap(), "/pqm/transitions"])
        .args(["--wait", "20", "--duration", "12", "--domain-id", "88"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let bin = Path::new(env!("CARGO_BIN_EXE_pqm")).parent().unwrap();
    let log = std::fs::File::create(dir.join("training_sim.log")).unwrap();
    let _sim = Node(
        Command::new(bin.join("fetch_sim"))
            .args([
                "--ros-args",
                "-p",
                "env:=fetch-reach",
                "-p",
                "policy:=random",
            ])
            .args(["-p", "clock_mode:=realtime", "-p", "rate_hz:=200.0"])
            .args(["-p", "max_episodes:=40"])
            .env("ROS_DOMAIN_ID", "88")
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap(),
    );
    let recorded = recorder.wait_with_output().unwrap();
    assert!(recorded.status.success(), "pqm record: {}", text(&recorded));
    bag
}

#[test]
fn training_from_a_bag_resumes_exactly_and_bad_bags_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let bag = training_bag(dir.path());
    let path = |p: &str| dir.path().join(p).to_str().unwrap().to_string();
    // Two cycles of two recorded episodes an epoch, tiny networks.
    let mut config = pqm_core::continuous::ContinuousTrainConfig::fetch(
        "fetch-reach",
        pqm_core::ContinuousAlgo::Pqm,
        3,
        2,
    );
    config.cycles_per_epoch = 2;
    config.episodes_per_cycle = 2;
    config.opt_steps_per_cycle = 5;
    config.test_episodes = 2;
    config.pqm.hidden = vec![16];
    config.pqm.aimer_hidden = vec![16];
    let file = path("reach.yaml");
    std::fs::write(&file, serde_norway::to_string(&config).unwrap()).unwrap();
    let train = |extra: &[&str]| {
        let mut args = vec!["train"];
        if !extra.contains(&"--resume") {
            args.extend(["--config", &file]);
        }
        args.extend(extra);
        let out = pqm(&args);
        assert!(out.status.success(), "pqm train {extra:?}: {}", text(&out));
    };
    let (whole, halves) = (path("whole"), path("halves"));
    let bag_arg = bag.to_str().unwrap();
    train(&["--from-bag", bag_arg, "--out", &whole]);
    train(&["--from-bag", bag_arg, "--epochs", "1", "--out", &halves]);
    train(&["--env", "fetch-reach", "--resume", &halves, "--epochs", "2"]);
    // Curves (wall time left out) and weights: the same bytes.
    let curve = |run: &str| -> Vec<String> {
        let text = std::fs::read_to_string(format!("{run}/curve.csv")).unwrap();
        text.lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    };
    assert_eq!(curve(&whole), curve(&halves));
    assert_eq!(curve(&whole).len(), 3, "{:?}", curve(&whole));
    // 2 cycles x 2 recorded episodes x 50 steps an epoch.
    assert!(
        curve(&whole)[1].starts_with("1,200,10,"),
        "{:?}",
        curve(&whole)
    );
    assert!(
        curve(&whole)[2].starts_with("2,400,20,"),
        "{:?}",
        curve(&whole)
    );
    let weights = |run: &str| std::fs::read(format!("{run}/model/weights.safetensors")).unwrap();
    assert!(
        weights(&whole) == weights(&halves),
        "resumed weights differ"
    );
    let manifest = std::fs::read_to_string(format!("{whole}/model/config.yaml")).unwrap();
    assert!(manifest.contains("recorded_from:"), "{manifest}");

    // A bag without training episodes, a folder that is no bag, another
    // environment: refused naming why, no run written.
    let (serving, _) = serving_bag();
    for (bag, env, why) in [
        (
            serving.to_str().unwrap(),
            "fetch-reach",
            "no training episode",
        ),
        (dir.path().to_str().unwrap(), "fetch-reach", "is not a bag"),
        (bag_arg, "fetch-push", "this run trains fetch-push"),
    ] {
        let out_dir = path("refused");
        let out = pqm(&[
            "train",
            "--env",
            env,
            "--from-bag",
            bag,
            "--epochs",
            "1",
            "--out",
            &out_dir,
        ]);
        assert!(
            !out.status.success() && text(&out).contains(why),
            "{why}: {}",
            text(&out)
        );
        assert!(!Path::new(&out_dir)
            .join("model/weights.safetensors")
            .exists());
    }
}
