//! The serving simulator's camera: frames on its clock, decoded by a Cyclone peer.

use super::*;

/// fetch_sim's camera while serving: `sensor_msgs/Image` frames (rgb8,
/// `step == 3 * width`, `width * height * 3` bytes) with a `CameraInfo` of
/// the same stamp, stamped on the simulator's clock; off by default, when
/// it creates no renderer and publishes no frame; a bad camera stops
/// start-up naming the model's cameras.
#[test]
fn the_serving_simulator_publishes_camera_frames_on_its_clock() {
    use pqm_msgs::sensor_msgs::{CameraInfo, Image};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut peer = peer(domain);
    let images = peer
        .subscription::<Image>(&pqm_nodes::topics::CAMERA_IMAGE)
        .unwrap();
    let infos = peer
        .subscription::<CameraInfo>(&pqm_nodes::topics::CAMERA_INFO)
        .unwrap();
    let clock = peer
        .subscription::<pqm_msgs::rosgraph_msgs::Clock>(&pqm_nodes::topics::CLOCK)
        .unwrap();
    let goals = peer
        .publisher::<pqm_msgs::msg::Goal>(&pqm_nodes::topics::GOAL)
        .unwrap();
    let serve = |label: &str, extra: &[&str]| {
        let mut args = vec![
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
        ];
        args.extend_from_slice(extra);
        Proc::start(SIM, domain, d, label, &args)
    };
    let mut sim = serve(
        "sim",
        &[
            "-p",
            "camera_hz:=10.0",
            "-p",
            "camera_width:=200",
            "-p",
            "camera_height:=150",
        ],
    );
    await_reader(&peer, &goals);
    goals
        .publish(pqm_msgs::msg::Goal {
            stamp: pqm_msgs::builtin_interfaces::Time::now(),
            task: "push".into(),
            values: vec![1.3, 0.75, 0.42],
        })
        .unwrap();
    let (mut frames, mut info_stamps, mut clock_stamps) = (Vec::new(), Vec::new(), Vec::new());
    let started = Instant::now();
    while frames.len() < 5 && started.elapsed() < Duration::from_secs(60) {
        while let Ok(Some((m, _))) = images.take() {
            frames.push(m);
        }
        while let Ok(Some((m, _))) = infos.take() {
            info_stamps.push((m.header.stamp.as_nanos(), m));
        }
        while let Ok(Some((c, _))) = clock.take() {
            clock_stamps.push(c.clock.as_nanos());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    while let Ok(Some((m, _))) = infos.take() {
        info_stamps.push((m.header.stamp.as_nanos(), m));
    }
    while let Ok(Some((c, _))) = clock.take() {
        clock_stamps.push(c.clock.as_nanos());
    }
    let log = sim.log();
    sim.stop();
    assert!(frames.len() >= 5, "{} frames in 60 s\n{log}", frames.len());
    for f in &frames {
        assert_eq!((f.width, f.height, f.encoding.as_str()), (200, 150, "rgb8"));
        assert_eq!(f.step, 3 * f.width);
        assert_eq!(f.data.len(), (f.width * f.height * 3) as usize);
        assert_eq!(f.header.frame_id, "camera");
        assert!(f.data.iter().any(|&v| v != f.data[0]), "a blank frame");
        let stamp = f.header.stamp.as_nanos();
        assert!(
            clock_stamps.contains(&stamp),
            "frame stamp {stamp} is not a /clock time ({} clock samples)",
            clock_stamps.len()
        );
        let (_, info) = info_stamps
            .iter()
            .find(|(s, _)| *s == stamp)
            .unwrap_or_else(|| panic!("no camera_info stamped {stamp}"));
        assert_eq!((info.width, info.height), (200, 150));
        assert!(
            info.k[0] > 0.0 && (info.k[2] - 100.0).abs() < 1.0 && (info.k[5] - 75.0).abs() < 1.0,
            "{:?}",
            info.k
        );
    }
    assert!(log.contains("camera on"), "{log}");
    // The first simulator's last frames, still in flight when it stopped,
    // are its own: taken before the quiet one starts.
    std::thread::sleep(Duration::from_millis(300));
    while let Ok(Some(_)) = images.take() {}

    // Off (the default): no renderer, no frame. The quiet simulator also
    // gets the latched first goal when it joins; each new goal ends the
    // episode and is pursued next (it keeps stepping after every goal).
    let mut quiet = serve("quiet", &[]);
    let goal = |values: Vec<f64>| {
        goals
            .publish(pqm_msgs::msg::Goal {
                stamp: pqm_msgs::builtin_interfaces::Time::now(),
                task: "push".into(),
                values,
            })
            .unwrap()
    };
    // Steps heard on /clock (and no image) within `limit`.
    let steps_within = |limit: Duration| -> usize {
        let started = Instant::now();
        let mut steps = 0;
        while started.elapsed() < limit {
            assert!(
                images.take().unwrap().is_none(),
                "a frame with the camera off"
            );
            while let Ok(Some(_)) = clock.take() {
                steps += 1;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        steps
    };
    goal(vec![1.25, 0.8, 0.42]);
    let first = steps_within(Duration::from_secs(4));
    goal(vec![1.35, 0.7, 0.42]);
    steps_within(Duration::from_millis(500));
    let after_new_goal = steps_within(Duration::from_secs(1));
    let log = quiet.log();
    quiet.stop();
    assert!(first > 0, "the quiet simulator never stepped\n{log}");
    assert!(
        after_new_goal > 5,
        "{after_new_goal} steps in the second after a new goal: it was dropped\n{log}"
    );
    assert!(log.contains("new goal: ending episode"), "{log}");
    assert!(!log.contains("camera on"), "{log}");

    let mut bad = serve(
        "bad",
        &["-p", "camera_hz:=5.0", "-p", "camera_name:=ceiling"],
    );
    let status = bad.wait(Duration::from_secs(30)).expect("exits");
    let log = bad.log();
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("unknown camera `ceiling`") && log.contains("head_camera_rgb"),
        "{log}"
    );
}

/// fetch_sim's camera as ROS 2 image tools on rmw_cyclonedds see it: a
/// Cyclone DDS peer decodes the fragmented `sensor_msgs/Image` samples and
/// their `CameraInfo` with types written from the upstream definitions.
#[test]
fn a_cyclone_dds_peer_decodes_the_camera_images() {
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let mut sim = Proc::start(
        SIM,
        domain,
        dir.path(),
        "sim",
        &[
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
            "camera_hz:=10.0",
        ],
    );
    std::thread::sleep(Duration::from_secs(1));
    let summary = python_peer(
        "cyclone_camera.py",
        domain,
        &["3", "--timeout", "60"],
        &[&sim],
    );
    sim.stop();
    let infos = summary["infos"].as_array().unwrap();
    let info_stamps: Vec<u64> = infos
        .iter()
        .filter_map(|i| i["stamp_ns"].as_u64())
        .collect();
    let (first_info, last_info) = (
        *info_stamps.iter().min().unwrap(),
        *info_stamps.iter().max().unwrap(),
    );
    for image in summary["images"].as_array().unwrap() {
        assert_eq!(image["encoding"], "rgb8");
        assert_eq!(
            (image["width"].as_u64(), image["height"].as_u64()),
            (Some(320), Some(240))
        );
        assert_eq!(image["step"], 960);
        assert_eq!(image["bytes"], 320 * 240 * 3);
        assert_eq!(image["frame_id"], "camera");
        assert!(image["distinct_values"].as_u64().unwrap() > 5, "{image}");
        // Each image's camera_info follows it; the last image taken may be
        // ahead of its info, and one sent before the info writer matched
        // the peer (each topic matches on its own) has none.
        let stamp = image["stamp_ns"].as_u64().unwrap();
        assert!(
            stamp > last_info || stamp < first_info || info_stamps.contains(&stamp),
            "no camera_info with the stamp of {image}; infos stamped {info_stamps:?}"
        );
    }
    // The default view's fovy is 45 degrees: fy = 120 / tan(22.5 deg).
    let k = infos[0]["k"].as_array().unwrap();
    let fy = k[4].as_f64().unwrap();
    assert!(
        (fy - 120.0 / 22.5f64.to_radians().tan()).abs() < 0.5,
        "{k:?}"
    );
}
