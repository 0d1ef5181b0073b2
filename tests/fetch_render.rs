//! MuJoCo's renderer on the Fetch scenes (EGL; Mesa's software rasteriser
//! on a machine without a GPU, as `scripts/setup.sh` installs it): frames
//! show the scene, the goal where the camera's projection puts it (and
//! still visible under the aimer's translucent target), the
//! object where the state puts it, and the aimer's target only when one is
//! given; bad cameras and sizes are refused naming what is allowed.

use pqm_envs::fetch::render::{
    CameraChoice, FetchRenderer, Frame, RenderError, TargetMarks, GOAL_PIN_HEIGHT,
};
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel, FetchState};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const W: u32 = 320;
const H: u32 = 240;

fn renderer(task: FetchModel) -> FetchRenderer {
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    FetchRenderer::new(task, &assets, W, H, &CameraChoice::Default).expect("a renderer")
}

/// A push scene after a seeded reset: object on the table, goal set.
fn push_state() -> FetchState {
    let assets = find_assets(None).unwrap();
    let mut env = FetchEnv::new(FetchModel::Push, &assets).unwrap();
    env.reset_f64(&mut ChaCha8Rng::seed_from_u64(4));
    env.state()
}

/// Pixels where two frames differ (any channel by more than 8).
fn changed(a: &Frame, b: &Frame) -> Vec<(f64, f64)> {
    a.rgb
        .chunks_exact(3)
        .zip(b.rgb.chunks_exact(3))
        .enumerate()
        .filter(|(_, (p, q))| p.iter().zip(q.iter()).any(|(x, y)| x.abs_diff(*y) > 8))
        .map(|(i, _)| ((i % W as usize) as f64 + 0.5, (i / W as usize) as f64 + 0.5))
        .collect()
}

fn centroid(pixels: &[(f64, f64)]) -> (f64, f64) {
    let n = pixels.len() as f64;
    (
        pixels.iter().map(|p| p.0).sum::<f64>() / n,
        pixels.iter().map(|p| p.1).sum::<f64>() / n,
    )
}

fn near(a: (f64, f64), b: (f64, f64), tolerance: f64) -> bool {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt() <= tolerance
}

#[test]
fn a_frame_shows_the_scene_and_the_goal_where_the_camera_projects_it() {
    let mut r = renderer(FetchModel::Push);
    let mut state = push_state();
    let frame = r.render(&state, None).unwrap();
    assert_eq!((frame.width, frame.height), (W, H));
    assert_eq!(frame.rgb.len(), (W * H * 3) as usize);
    let mean = frame.rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / frame.rgb.len() as f64;
    let var = frame
        .rgb
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / frame.rgb.len() as f64;
    assert!(var > 200.0, "a blank frame (pixel variance {var})");

    // The goal (the model's target0 site, its disc and its pin) on the
    // table's near half, clear of the arm, then out of view under the
    // floor: what changed is the goal's marks, around the goal and up to
    // the pin's head.
    let goal = [1.20, 0.95, 0.43];
    state.goal = goal.to_vec();
    let with_goal = r.render(&state, None).unwrap();
    let predicted = r.project(goal).expect("the goal is in front of the camera");
    let head = r
        .project([goal[0], goal[1], goal[2] + GOAL_PIN_HEIGHT])
        .unwrap();
    state.goal = vec![1.30, 0.85, -2.0];
    let without = r.render(&state, None).unwrap();
    let marks = changed(&with_goal, &without);

    assert!(marks.len() > 10, "the goal drew {} pixels", marks.len());
    for (what, at) in [("goal", predicted), ("pin head", head)] {
        assert!(
            marks.iter().any(|p| near(*p, at, 2.0)),
            "nothing drawn at the {what} {at:?}"
        );
    }
    let far = marks
        .iter()
        .filter(|p| !near(**p, predicted, 30.0) && !near(**p, head, 30.0))
        .count();
    assert!(
        far * 20 < marks.len(),
        "{far} of {} pixels far from the goal",
        marks.len()
    );
}

/// Whether the pixel at `at` is red: red well above green and blue.
fn red_at(frame: &Frame, at: (f64, f64)) -> bool {
    let i = 3 * (at.1 as usize * W as usize + at.0 as usize);
    let [r, g, b] = [frame.rgb[i], frame.rgb[i + 1], frame.rgb[i + 2]].map(i32::from);
    r > 120 && r > 2 * g && r > 2 * b
}

#[test]
fn the_goal_stays_visible_when_the_target_covers_it() {
    let mut r = renderer(FetchModel::PickAndPlace);
    let assets = find_assets(None).unwrap();
    let mut env = FetchEnv::new(FetchModel::PickAndPlace, &assets).unwrap();
    let obs = env.reset_f64(&mut ChaCha8Rng::seed_from_u64(2)).observation;
    let mut state = env.state();
    // A push-like target: the object copy exactly on the goal, on the table.
    let goal = [1.25, 0.70, 0.425];
    state.goal = goal.to_vec();
    let mut target: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
    target[3..6].copy_from_slice(&goal.map(|v| v as f32));
    let marks = TargetMarks::from_observation(FetchModel::PickAndPlace, &target).unwrap();
    let covered = r.render(&state, Some(&marks)).unwrap();
    let head = r
        .project([goal[0], goal[1], goal[2] + GOAL_PIN_HEIGHT])
        .unwrap();
    let around = (-2..=2)
        .flat_map(|dx| (-2..=2).map(move |dy| (head.0 + f64::from(dx), head.1 + f64::from(dy))))
        .filter(|p| red_at(&covered, *p))
        .count();
    assert!(
        around >= 5,
        "the pin's head at {head:?} shows {around} red pixels of 25"
    );
}

#[test]
fn moving_the_object_moves_its_pixels_as_the_projection_says() {
    let mut r = renderer(FetchModel::Push);
    let mut state = push_state();
    state.goal = vec![1.3, 0.75, -2.0];
    // object0:joint is the last free joint: qpos[-7..-4] is its position.
    let n = state.qpos.len();
    let before = r.render(&state, None).unwrap();
    let from = [state.qpos[n - 7], state.qpos[n - 6], state.qpos[n - 5]];
    let p_from = r.project(from).unwrap();
    state.qpos[n - 6] += 0.12;
    let to = [state.qpos[n - 7], state.qpos[n - 6], state.qpos[n - 5]];
    let after = r.render(&state, None).unwrap();
    let p_to = r.project(to).unwrap();
    let moved = changed(&before, &after);
    assert!(
        moved.len() > 20,
        "moving the object changed {} pixels",
        moved.len()
    );
    // The change lies around both positions: its centroid between them,
    // and nothing changed far from both.
    let mid = ((p_from.0 + p_to.0) / 2.0, (p_from.1 + p_to.1) / 2.0);
    let span = ((p_from.0 - p_to.0).powi(2) + (p_from.1 - p_to.1).powi(2)).sqrt();
    assert!(span > 10.0, "a 12 cm move spans {span} pixels");
    assert!(
        near(centroid(&moved), mid, span / 2.0),
        "{:?} vs {mid:?}",
        centroid(&moved)
    );
    let far = moved
        .iter()
        .filter(|p| !near(**p, p_from, 40.0) && !near(**p, p_to, 40.0))
        .count();
    assert!(
        far * 20 < moved.len(),
        "{far} of {} changed pixels far from the object",
        moved.len()
    );
}

#[test]
fn the_target_copy_appears_only_when_a_target_is_given() {
    let mut r = renderer(FetchModel::PickAndPlace);
    let assets = find_assets(None).unwrap();
    let mut env = FetchEnv::new(FetchModel::PickAndPlace, &assets).unwrap();
    let obs = env.reset_f64(&mut ChaCha8Rng::seed_from_u64(2)).observation;
    let state = env.state();
    let plain = r.render(&state, None).unwrap();
    assert_eq!(
        plain,
        r.render(&state, None).unwrap(),
        "rendering is deterministic"
    );
    // A target 10 cm to the side of the object, the gripper above it.
    let mut target: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
    target[4] += 0.10;
    target[0] = target[3];
    target[1] = target[4];
    target[2] = target[5] + 0.08;
    let marks = TargetMarks::from_observation(FetchModel::PickAndPlace, &target).unwrap();
    let marked = r.render(&state, Some(&marks)).unwrap();
    let diff = changed(&plain, &marked);
    assert!(diff.len() > 20, "the target drew {} pixels", diff.len());
    let object = r.project(marks.object.unwrap()).unwrap();
    let gripper = r.project(marks.gripper).unwrap();
    assert!(
        diff.iter().any(|p| near(*p, object, 2.0)),
        "nothing drawn at the target object {object:?}"
    );
    assert!(
        diff.iter().any(|p| near(*p, gripper, 2.0)),
        "nothing drawn at the target gripper {gripper:?}"
    );
    assert!(TargetMarks::from_observation(FetchModel::Reach, &target).is_err());
    let reach = TargetMarks::from_observation(FetchModel::Reach, &target[..10]).unwrap();
    assert_eq!(reach.object, None);
}

#[test]
fn bad_cameras_and_sizes_are_refused_naming_what_is_allowed() {
    let assets = find_assets(None).unwrap();
    let named = |name: &str| {
        FetchRenderer::new(
            FetchModel::Push,
            &assets,
            W,
            H,
            &CameraChoice::Named(name.into()),
        )
    };
    let err = named("ceiling")
        .err()
        .expect("an unknown camera")
        .to_string();
    assert!(
        err.contains("`ceiling`")
            && err.contains("head_camera_rgb")
            && err.contains("gripper_camera_rgb"),
        "{err}"
    );
    let mut head = named("head_camera_rgb").unwrap();
    assert!(head.cameras().contains(&"head_camera_rgb".to_string()));
    let frame = head.render(&push_state(), None).unwrap();
    assert!(frame.rgb.iter().any(|&v| v != frame.rgb[0]));
    let err = FetchRenderer::new(FetchModel::Push, &assets, 5000, 100, &CameraChoice::Default)
        .err()
        .unwrap();
    assert!(
        matches!(err, RenderError::BadSize { max: 4096, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("4096"), "{err}");
    // Larger than the model's 640x480 offscreen buffer: enlarged.
    let mut big =
        FetchRenderer::new(FetchModel::Reach, &assets, 800, 600, &CameraChoice::Default).unwrap();
    let mut env = FetchEnv::new(FetchModel::Reach, &assets).unwrap();
    env.reset_f64(&mut ChaCha8Rng::seed_from_u64(0));
    let frame = big.render(&env.state(), None).unwrap();
    assert_eq!(frame.rgb.len(), 800 * 600 * 3);
    let k = big.intrinsics().unwrap();
    assert!(
        (k.cx - 400.0).abs() < 1.0 && (k.cy - 300.0).abs() < 1.0,
        "{k:?}"
    );
    // A state of another model is refused, naming the field.
    let err = big.render(&push_state(), None).err().unwrap().to_string();
    assert!(err.contains("qpos"), "{err}");
}
