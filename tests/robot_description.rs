//! The robot description generated from the MuJoCo model against an
//! independent URDF library (yourdfpy and trimesh, in `.deps/venv`, which
//! `scripts/setup.sh` installs): the URDF parses, its actuated joints are
//! `/joint_states`' names, forward kinematics of the URDF matches MuJoCo's
//! own link poses on 100 random joint configurations (within 1 mm and
//! 1 mrad), every mesh visual lies where MuJoCo simulates that mesh, and
//! the link frames the simulator publishes on `/tf` and `/tf_static`
//! compose to the same poses.

use pqm_envs::fetch::frames::WORLD;
use pqm_envs::fetch::pose::Pose;
use pqm_envs::fetch::robot::Motion;
use pqm_envs::fetch::urdf::MeshUris;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const CONFIGS: usize = 100;
const ROOT_LINK: &str = "base_link";

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn env() -> FetchEnv {
    FetchEnv::new(
        FetchModel::PickAndPlace,
        &find_assets(None).expect("run ./scripts/setup.sh"),
    )
    .unwrap()
}

/// Puts the robot's moving joints at random positions (within limits;
/// continuous joints anywhere on the circle), and returns them by name.
fn random_configuration(env: &mut FetchEnv, rng: &mut ChaCha8Rng) -> BTreeMap<String, f64> {
    let mut state = env.state();
    let mut joints = BTreeMap::new();
    for link in &env.robot().links {
        let Some(j) = &link.joint else { continue };
        let Some(adr) = j.qpos_adr else { continue };
        let q = match j.motion {
            Motion::Revolute { lower, upper } | Motion::Prismatic { lower, upper } => {
                rng.random_range(lower..=upper)
            }
            Motion::Continuous => rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            Motion::Fixed => unreachable!("fixed joints have no position"),
        };
        state.qpos[adr] = q;
        joints.insert(j.name.clone(), q);
    }
    env.set_state(&state).unwrap();
    joints
}

/// Every link's pose relative to the root link, as MuJoCo computed it.
fn mujoco_link_poses(env: &FetchEnv) -> BTreeMap<String, Pose> {
    let world = env.link_world_poses();
    let root = world.iter().find(|(n, _)| n == ROOT_LINK).unwrap().1;
    world
        .into_iter()
        .map(|(n, p)| (n, root.inverse().then(&p)))
        .collect()
}

/// The same from the frames the simulator publishes: each link's frame
/// in its parent (parents come first), composed from the root.
fn published_link_poses(env: &FetchEnv) -> BTreeMap<String, Pose> {
    let mut poses = BTreeMap::from([(ROOT_LINK.to_string(), Pose::IDENTITY)]);
    let frames: Vec<_> = env
        .fixed_frames()
        .into_iter()
        .chain(env.moving_frames())
        .filter(|f| f.parent != WORLD)
        .collect();
    while poses.len() < frames.len() + 1 {
        let before = poses.len();
        for f in &frames {
            if let (Some(parent), false) = (poses.get(&f.parent), poses.contains_key(&f.child)) {
                let [x, y, z, w] = f.rotation;
                let pose = parent.then(&Pose::new(f.translation, [w, x, y, z]));
                poses.insert(f.child.clone(), pose);
            }
        }
        assert!(
            poses.len() > before,
            "frames not connected to {ROOT_LINK}: {frames:?}"
        );
    }
    poses
}

fn largest_error(a: &BTreeMap<String, Pose>, b: &BTreeMap<String, Pose>) -> (f64, f64) {
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    let (mut pos, mut rot) = (0.0f64, 0.0f64);
    for (name, p) in a {
        let d = p.inverse().then(&b[name]);
        pos = pos.max(d.translation.iter().map(|v| v * v).sum::<f64>().sqrt());
        rot = rot.max(2.0 * d.rotation[0].abs().min(1.0).acos());
    }
    (pos, rot)
}

fn as_array(p: &Pose) -> Vec<f64> {
    p.translation.iter().chain(&p.rotation).copied().collect()
}

#[test]
fn the_urdf_matches_the_simulated_robot_in_an_independent_library() {
    let mut env = env();
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("fetch.urdf");
    std::fs::write(&urdf, env.urdf(&MeshUris::LocalFiles)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut configs = Vec::new();
    let (mut tf_pos, mut tf_rot) = (0.0f64, 0.0f64);
    for _ in 0..CONFIGS {
        let joints = random_configuration(&mut env, &mut rng);
        let simulated = mujoco_link_poses(&env);
        let (p, r) = largest_error(&simulated, &published_link_poses(&env));
        (tf_pos, tf_rot) = (tf_pos.max(p), tf_rot.max(r));
        let links: BTreeMap<&String, Vec<f64>> =
            simulated.iter().map(|(n, p)| (n, as_array(p))).collect();
        configs.push(json!({"joints": joints, "links": links}));
    }
    assert!(
        tf_pos < 1e-9 && tf_rot < 1e-9,
        "/tf frames vs MuJoCo: {tf_pos} m, {tf_rot} rad"
    );
    let bounds: Vec<Value> = env
        .mesh_bounds()
        .into_iter()
        .map(|(link, lo, hi)| json!([link, lo, hi]))
        .collect();
    assert!(bounds.len() >= 15, "mesh visuals: {bounds:?}");
    let input = dir.path().join("check.json");
    let spec = json!({"urdf": urdf, "root": ROOT_LINK, "configs": configs, "mesh_bounds": bounds});
    std::fs::write(&input, spec.to_string()).unwrap();
    let python = root().join(".deps/venv/bin/python");
    assert!(
        python.exists(),
        "{} missing: run ./scripts/setup.sh",
        python.display()
    );
    let out = Command::new(python)
        .arg(root().join("tests/python/urdf_check.py"))
        .arg(&input)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seen: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{seen}");

    let mut actuated: Vec<&str> = seen["actuated_joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    actuated.sort_unstable();
    let mut published: Vec<String> = env.joint_states().into_iter().map(|j| j.0).collect();
    published.sort_unstable();
    assert_eq!(actuated, published, "URDF joints vs /joint_states");
    let mut links: Vec<&str> = seen["links"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    links.sort_unstable();
    let simulated = mujoco_link_poses(&env);
    assert_eq!(
        links,
        simulated.keys().map(String::as_str).collect::<Vec<_>>()
    );
    for key in ["max_position_error_m", "max_rotation_error_rad"] {
        let err = seen[key].as_f64().unwrap();
        assert!(err < 1e-3, "{key} = {err} ({seen})");
    }
    for row in seen["mesh_bound_errors_m"].as_array().unwrap() {
        let err = row[1].as_f64().unwrap_or(f64::INFINITY);
        assert!(err < 1e-3, "mesh of {} misplaced by {err} m", row[0]);
    }
}

#[test]
fn the_urdf_names_the_robot_joints_as_joint_states_and_every_mesh_exists() {
    let env = env();
    let text = env.urdf(&MeshUris::LocalFiles);
    assert!(
        !text.contains("robot0:"),
        "MuJoCo's prefix left in the URDF"
    );
    for file in text.split("filename=\"file://").skip(1) {
        let path = file.split('"').next().unwrap();
        assert!(Path::new(path).is_file(), "mesh {path} does not exist");
    }
    let prefixed = env.urdf(&MeshUris::Prefix(
        "package://fetch_description/meshes/".into(),
    ));
    assert!(prefixed
        .contains("filename=\"package://fetch_description/meshes/base_link_collision.stl\""));
    let mut joints: Vec<String> = env
        .robot()
        .joint_names()
        .into_iter()
        .map(String::from)
        .collect();
    let mut published: Vec<String> = env.joint_states().into_iter().map(|j| j.0).collect();
    joints.sort_unstable();
    published.sort_unstable();
    assert_eq!(joints, published);
    // The fingers slide, the arm turns, the rolls have no limits.
    let motion = |name: &str| {
        env.robot()
            .links
            .iter()
            .filter_map(|l| l.joint.as_ref())
            .find(|j| j.name == name)
            .map(|j| j.motion.clone())
            .unwrap()
    };
    assert!(matches!(
        motion("r_gripper_finger_joint"),
        Motion::Prismatic { .. }
    ));
    assert!(matches!(
        motion("shoulder_pan_joint"),
        Motion::Revolute { .. }
    ));
    assert_eq!(motion("upperarm_roll_joint"), Motion::Continuous);
    assert_eq!(motion("estop_joint"), Motion::Fixed);
}
