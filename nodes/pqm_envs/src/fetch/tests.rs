//! The Fetch tasks' names, sizes, sampling and dynamics.

use super::*;
use crate::GraspedStarts;

#[test]
fn tasks_are_named_once_as_environments_and_as_goal_spaces() {
    for task in FetchModel::ALL {
        assert_eq!(FetchModel::parse(task.name()).unwrap(), task);
        assert_eq!(FetchModel::of_space(task.space_name()).unwrap(), task);
    }
    assert_eq!(
        FetchModel::of_space("pick_and_place").unwrap().name(),
        "fetch-pick-and-place"
    );
    assert!(FetchModel::of_space("fetch-push").is_err());
    // The relative object position is a difference block where there is an object.
    assert!(FetchModel::Reach.state_differences().is_empty());
    let d = FetchModel::Push.state_differences();
    assert_eq!(
        (d[0].at, d[0].minuend, d[0].subtrahend, d[0].len),
        (6, 3, 0, 3)
    );
}
use rand::SeedableRng;

fn env(task: FetchModel) -> FetchEnv {
    FetchEnv::new(task, &find_assets(None).expect("run ./scripts/setup.sh")).unwrap()
}

/// Grasped starts lift the object by U(0.02, max_lift): up to 0.10 m by
/// default, as high as pick-and-place's goals with max_lift 0.45.
#[test]
fn a_grasped_start_lifts_the_object_up_to_its_max_lift() {
    let mut e = env(FetchModel::PickAndPlace);
    let table = e.reset_f64(&mut ChaCha8Rng::seed_from_u64(0)).observation[5];
    let mut lifts = |max_lift: f64| -> Vec<f64> {
        e.set_grasped_starts(GraspedStarts {
            share: 1.0,
            max_lift,
        })
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        (0..12)
            .map(|_| f64::from(e.reset_for_training(&mut rng).0[5]) - table)
            .collect()
    };
    let low = lifts(GraspedStarts::DEFAULT_MAX_LIFT);
    assert!(low.iter().all(|&h| h < 0.12), "{low:?}");
    let high = lifts(0.45);
    assert!(high.iter().all(|&h| h < 0.47), "{high:?}");
    assert!(high.iter().filter(|&&h| h > 0.2).count() >= 4, "{high:?}");
}

#[test]
fn a_grasped_start_holds_the_object_and_lifts_it_with_the_gripper() {
    let mut e = env(FetchModel::PickAndPlace);
    let mut held = 0;
    for seed in 0..10 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let before = e
            .reset_f64(&mut ChaCha8Rng::seed_from_u64(seed))
            .observation;
        let s = e.reset_grasped(&mut rng, 0.05).unwrap();
        assert!(s.unstable.is_none());
        // The same reset draws, then the grasp: the object was where the
        // plain reset put it, and the episode's step count starts now.
        assert_eq!(e.steps, 0);
        let moved = ((s.observation[3] - before[3]).powi(2)
            + (s.observation[4] - before[4]).powi(2))
        .sqrt();
        assert!(moved < 0.02, "seed {seed}: the object slid {moved} m");
        if e.is_holding() {
            held += 1;
            // Up by 5 cm with the fingers closed: the object follows.
            let z0 = s.observation[5];
            let mut last = s;
            for _ in 0..3 {
                last = e.step_f64(&[0.0, 0.0, 0.33, -1.0]).unwrap();
            }
            let dz = last.observation[5] - z0;
            assert!(dz > 0.03, "seed {seed}: the held object rose only {dz} m");
        }
    }
    assert!(held >= 9, "{held} of 10 grasps held the object");
    // Push blocks the gripper: nothing to grasp with, a plain reset.
    let mut push = env(FetchModel::Push);
    let plain = push.reset_f64(&mut ChaCha8Rng::seed_from_u64(3));
    let grasped = push
        .reset_grasped(&mut ChaCha8Rng::seed_from_u64(3), 0.05)
        .unwrap();
    assert_eq!(plain.observation, grasped.observation);
    assert!(e.set_grasped_starts(GraspedStarts::share(1.5)).is_err());
    for max_lift in [0.02, 0.5, f64::NAN] {
        let err = e
            .set_grasped_starts(GraspedStarts {
                share: 0.5,
                max_lift,
            })
            .unwrap_err()
            .to_string();
        assert!(err.contains("grasped_start_max_lift"), "{err}");
    }
}

fn arm(space: &str) -> FetchEnv {
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    let space = GoalSpace::builtin(space).unwrap();
    FetchEnv::with_goal_space(FetchModel::PickAndPlace, space, &assets).unwrap()
}

#[test]
fn the_arm_taking_pick_and_place_goals_is_fetch_pick_and_place() {
    let (mut plain, mut one_arm) = (env(FetchModel::PickAndPlace), arm("pick_and_place"));
    let mut r1 = ChaCha8Rng::seed_from_u64(5);
    let mut r2 = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..3 {
        assert_eq!(plain.reset_f64(&mut r1), one_arm.reset_f64(&mut r2));
        for t in 0..10 {
            let a = [0.3, -0.2, 0.1 * t as f64 - 0.5, 0.4];
            assert_eq!(plain.step_f64(&a).unwrap(), one_arm.step_f64(&a).unwrap());
        }
    }
}

#[test]
fn a_goal_is_judged_on_its_own_task_coordinates() {
    let mut reach = arm("reach");
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let first = reach.reset_f64(&mut rng);
    assert_eq!(first.observation.len(), 25, "the arm keeps its object");
    assert_eq!(first.achieved_goal, first.observation[0..3]);
    // The goal point on the gripper: reached for reach, not for
    // pick-and-place (the object lies at least 10 cm away).
    let mut state = reach.state();
    state.goal = first.observation[0..3].to_vec();
    let at = reach.set_state(&state).unwrap();
    assert!(at.is_success && at.desired_goal == at.achieved_goal);
    reach
        .set_goal_space(GoalSpace::builtin("pick_and_place").unwrap())
        .unwrap();
    let now = reach.set_state(&state).unwrap();
    assert!(!now.is_success, "the object is not at the gripper");
    assert_eq!(now.achieved_goal, now.observation[3..6]);
    let s: Vec<f32> = now.observation.iter().map(|&x| x as f32).collect();
    let g: Vec<f32> = now.observation[3..6].iter().map(|&x| x as f32).collect();
    assert!(reach.is_success(&s, &g));
    // A task of one coordinate: the object's height alone.
    let lift = GoalSpace {
        name: "lift".into(),
        coordinates: vec![Coordinate::ObjectZ],
        region: GoalSpace::builtin("pick_and_place").unwrap().region,
        tolerance: 0.02,
    };
    reach.set_goal_space(lift).unwrap();
    let mut table = reach.state();
    table.goal = vec![0.0, 0.0, now.observation[5]];
    let on = reach.set_state(&table).unwrap();
    assert!(on.is_success && on.desired_goal.len() == 1, "{on:?}");
    // Reach's model has no object: an object task is refused.
    let e = FetchEnv::with_goal_space(
        FetchModel::Reach,
        GoalSpace::builtin("push").unwrap(),
        &find_assets(None).unwrap(),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("no object"), "{e}");
}

#[test]
fn unknown_env_names_list_the_valid_ones() {
    let err = FetchModel::parse("fetch-juggle").unwrap_err();
    assert!(
        matches!(&err, crate::EnvError::UnknownEnv { name, valid }
            if name == "fetch-juggle" && valid.contains("fetch-pick-and-place")),
        "{err}"
    );
}

#[test]
fn missing_assets_name_where_they_were_looked_for_and_the_fix() {
    let err = find_assets(Some(Path::new("/nonexistent/assets")))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("/nonexistent/assets") && err.contains("scripts/setup.sh"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("fetch")).unwrap();
    std::fs::write(
        dir.path().join("fetch/push.xml"),
        "<mujoco><worldbody></mujoco>",
    )
    .unwrap();
    let err = FetchEnv::new(FetchModel::Push, dir.path())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("push.xml"), "{err}");
}

#[test]
fn bad_states_and_actions_are_refused_with_the_field_named() {
    let mut e = env(FetchModel::Push);
    let mut state = e.state();
    state.qpos.pop();
    let (nq, _) = e.dims();
    let err = e.set_state(&state).unwrap_err().to_string();
    assert_eq!(err, format!("`qpos` has length {}, expected {nq}", nq - 1));
    let mut state = e.state();
    state.goal = vec![1.0, f64::NAN, 0.4];
    assert!(e
        .set_state(&state)
        .unwrap_err()
        .to_string()
        .contains("`goal` holds NaN"));
    let err = e
        .step_f64(&[0.0, f64::NAN, 0.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(err.contains("`action` holds NaN"), "{err}");
    assert!(e
        .step_f64(&[0.0; 3])
        .unwrap_err()
        .to_string()
        .contains("expected 4"));
}

#[test]
fn an_unstable_step_is_reported_instead_of_returning_silently() {
    let mut e = env(FetchModel::Push);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    e.reset_f64(&mut rng);
    let mut state = e.state();
    state.qvel.iter_mut().for_each(|v| *v = 1e30);
    e.set_state(&state).unwrap();
    let step = e.step_f64(&[0.0; 4]).unwrap();
    let reason = step.unstable.expect("a 1e30 velocity must be reported");
    assert!(
        reason.contains("unstable") || reason.contains("non-finite"),
        "{reason}"
    );
}

#[test]
fn resets_follow_gymnasium_robotics_sampling_and_the_seed() {
    let mut push = env(FetchModel::Push);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let g0 = push.initial_gripper_xpos;
    for _ in 0..20 {
        let s = push.reset_f64(&mut rng);
        let obj = &s.achieved_goal;
        let planar = ((obj[0] - g0[0]).powi(2) + (obj[1] - g0[1]).powi(2)).sqrt();
        assert!(
            planar >= 0.1 - 1e-9 && planar <= 0.15 * 2f64.sqrt() + 1e-9,
            "object at {planar}"
        );
        assert!(
            (s.desired_goal[2] - push.height_offset).abs() < 1e-12,
            "push goals lie on the table"
        );
        assert_eq!(s.observation.len(), 25);
        let after = push.step_f64(&[0.0, 0.0, 0.0, 1.0]).unwrap();
        assert_eq!(
            (after.observation[9], after.observation[10]),
            (0.0, 0.0),
            "blocked gripper"
        );
    }
    let mut pick = env(FetchModel::PickAndPlace);
    let airborne = (0..100)
        .filter(|_| pick.reset_f64(&mut rng).desired_goal[2] > pick.height_offset + 1e-9)
        .count();
    assert!(
        (30..=70).contains(&airborne),
        "about half the goals in the air, got {airborne}/100"
    );
    let mut slide = env(FetchModel::Slide);
    let far = slide.reset_f64(&mut rng).desired_goal[0] - slide.initial_gripper_xpos[0];
    assert!(
        (0.1..=0.7).contains(&far),
        "slide goals are offset by +0.4 m in x: {far}"
    );
    let mut reach = env(FetchModel::Reach);
    assert_eq!(reach.reset_f64(&mut rng).observation.len(), 10);
    let (mut a, mut b) = (env(FetchModel::Push), env(FetchModel::Push));
    let (mut ra, mut rb) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
    assert_eq!(a.reset_f64(&mut ra), b.reset_f64(&mut rb));
    assert_eq!(
        a.step_f64(&[0.3, -0.2, 0.1, 1.0]).unwrap(),
        b.step_f64(&[0.3, -0.2, 0.1, 1.0]).unwrap()
    );
}

#[test]
fn the_hold_action_keeps_the_gripper_where_it_is_and_the_finger_command() {
    let mut e = env(FetchModel::PickAndPlace);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    e.reset(&mut rng);
    let moving = [0.8f32, -0.5, 0.6, -0.7];
    let before = e.step(&Action::Continuous(moving.to_vec())).unwrap().state;
    let hold = e.hold_action(&moving).unwrap();
    assert_eq!(hold, vec![0.0, 0.0, 0.0, -0.7]);
    let mut s = before.clone();
    for _ in 0..10 {
        s = e.step(&Action::Continuous(hold.clone())).unwrap().state;
    }
    let drift: f32 = (0..3)
        .map(|i| (s[i] - before[i]).powi(2))
        .sum::<f32>()
        .sqrt();
    // The policy's motion would have moved it 10 x ~3 cm.
    assert!(drift < 0.01, "gripper drifted {drift} m while held");
}
