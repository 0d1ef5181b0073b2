//! Pictures: `pqm render` and `pqm echo` of the camera.

use super::*;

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
