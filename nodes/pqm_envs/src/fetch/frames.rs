//! Where the Fetch scene's parts are, as tf2 frames: what a simulator node
//! publishes on `/tf` (every link on a moving joint in its parent, and the
//! gripper and the object in `world`) and `/tf_static` (the robot's base
//! and the table in `world`, every link on a fixed joint in its parent),
//! and where an observation puts the gripper and the object (for markers
//! of a target state).
//!
//! The links' frames come from the robot description ([`super::robot`])
//! at the simulation's joint positions, so they agree with the URDF and
//! `/joint_states` exactly. The `gripper` and `object` frames are the
//! observation's sites, which gymnasium-robotics reads one physics
//! sub-step (2 ms) behind the joint positions.

use super::pose::Pose;
use super::robot::{LinkFrame, Robot};
use super::sim::Obj;
use super::urdf::MeshUris;
use super::FetchEnv;

/// A frame placed in its parent: `translation` in metres, `rotation` a
/// unit quaternion `[x, y, z, w]` (tf2's order).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub parent: String,
    pub child: String,
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

/// The frame every other is placed in.
pub const WORLD: &str = "world";

impl FetchEnv {
    /// The moving frames: `gripper` (the grip site, as the observation's
    /// gripper position, oriented as the gripper link) and, in the object
    /// tasks, `object`, in `world`; then each link on a moving joint in
    /// its parent link.
    pub fn moving_frames(&self) -> Vec<Frame> {
        let mut frames = vec![self.frame("gripper", self.grip_site, "robot0:gripper_link")];
        if let Some(site) = self.object_site {
            frames.push(self.frame("object", site, "object0"));
        }
        let links = self.robot.link_frames(self.sim.qpos(), true);
        frames.extend(links.into_iter().map(Frame::from));
        frames
    }

    /// The fixed frames: `base_link` (the Fetch robot's base, the root of
    /// the robot description) and `table` in `world`; then each link on a
    /// fixed joint in its parent link.
    pub fn fixed_frames(&self) -> Vec<Frame> {
        let mut frames: Vec<Frame> = [("base_link", "robot0:base_link"), ("table", "table0")]
            .into_iter()
            .filter_map(|(child, body)| {
                let b = self.sim.id(Obj::Body, body).ok()?;
                Some(Frame {
                    parent: WORLD.into(),
                    child: child.into(),
                    translation: self.body_xpos(b),
                    rotation: self.body_xquat(b),
                })
            })
            .collect();
        let links = self.robot.link_frames(self.sim.qpos(), false);
        frames.extend(links.into_iter().map(Frame::from));
        frames
    }

    /// The robot description read from the model.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The robot's URDF, meshes named as `uris` says.
    pub fn urdf(&self, uris: &MeshUris) -> String {
        self.robot.urdf(uris)
    }

    /// Every link's pose in `world` as MuJoCo's kinematics last computed
    /// it (its body's `xpos`, `xquat`): what the description must
    /// reproduce.
    pub fn link_world_poses(&self) -> Vec<(String, Pose)> {
        self.robot
            .links
            .iter()
            .map(|l| {
                let [x, y, z, w] = self.body_xquat(l.body);
                (
                    l.name.clone(),
                    Pose::new(self.body_xpos(l.body), [w, x, y, z]),
                )
            })
            .collect()
    }

    /// For each mesh visual, its link and the bounding box, in the link's
    /// frame, of the vertices MuJoCo simulates (the compiled mesh at the
    /// geom's pose): where the URDF's mesh must lie.
    pub fn mesh_bounds(&self) -> Vec<(String, [f64; 3], [f64; 3])> {
        let mut out = Vec::new();
        for link in &self.robot.links {
            for g in &link.geometry {
                let Some(mesh) = g.mesh_id else { continue };
                let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
                for v in self.sim.mesh_vertices(mesh) {
                    let p = g.geom_pose.apply(v.map(f64::from));
                    for k in 0..3 {
                        lo[k] = lo[k].min(p[k]);
                        hi[k] = hi[k].max(p[k]);
                    }
                }
                out.push((link.name.clone(), lo, hi));
            }
        }
        out
    }

    /// `child` at site `site`, oriented as body `body` (identity if the
    /// model has no such body).
    fn frame(&self, child: &'static str, site: usize, body: &str) -> Frame {
        let rotation = self
            .sim
            .id(Obj::Body, body)
            .map_or([0.0, 0.0, 0.0, 1.0], |b| self.body_xquat(b));
        Frame {
            parent: WORLD.into(),
            child: child.into(),
            translation: self.site_xpos(site),
            rotation,
        }
    }

    fn body_xpos(&self, body: usize) -> [f64; 3] {
        let p = &self.sim.xpos()[3 * body..3 * body + 3];
        [p[0], p[1], p[2]]
    }

    /// MuJoCo's `[w, x, y, z]` as tf2's `[x, y, z, w]`.
    fn body_xquat(&self, body: usize) -> [f64; 4] {
        let q = &self.sim.xquat()[4 * body..4 * body + 4];
        [q[1], q[2], q[3], q[0]]
    }
}

impl From<LinkFrame<'_>> for Frame {
    fn from(f: LinkFrame<'_>) -> Self {
        Frame {
            parent: f.parent.to_string(),
            child: f.child.to_string(),
            translation: f.pose.translation,
            rotation: f.pose.xyzw(),
        }
    }
}

/// Where an observation (a state or an aimer's target state) puts the
/// gripper and, when it has one (25 values), the object: the Fetch
/// observation starts with the gripper's position, then the object's.
pub fn gripper_and_object(observation: &[f32]) -> Option<([f32; 3], Option<[f32; 3]>)> {
    let xyz = |i: usize| -> Option<[f32; 3]> {
        Some([
            *observation.get(i)?,
            *observation.get(i + 1)?,
            *observation.get(i + 2)?,
        ])
    };
    let gripper = xyz(0)?;
    let object = (observation.len() > 10).then(|| xyz(3)).flatten();
    Some((gripper, object))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fetch::{find_assets, FetchModel};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn env(task: FetchModel) -> FetchEnv {
        FetchEnv::new(task, &find_assets(None).expect("run ./scripts/setup.sh")).unwrap()
    }

    #[test]
    fn frames_are_where_the_observation_puts_gripper_and_object() {
        let mut e = env(FetchModel::PickAndPlace);
        let obs = e.reset_f64(&mut ChaCha8Rng::seed_from_u64(3)).observation;
        let moving = e.moving_frames();
        assert_eq!(
            moving[..2]
                .iter()
                .map(|f| f.child.as_str())
                .collect::<Vec<_>>(),
            ["gripper", "object"]
        );
        assert!(moving[2..].iter().all(|f| f.parent != WORLD), "{moving:?}");
        for (f, at) in moving.iter().zip([0, 3]) {
            assert_eq!(f.parent, WORLD);
            for k in 0..3 {
                assert!(
                    (f.translation[k] - obs[at + k]).abs() < 1e-9,
                    "{f:?} vs {obs:?}"
                );
            }
            let norm: f64 = f.rotation.iter().map(|q| q * q).sum();
            assert!((norm - 1.0).abs() < 1e-6, "{f:?}");
        }
        let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        let (g, o) = gripper_and_object(&obs32).unwrap();
        assert_eq!((g[0], o.unwrap()[0]), (obs32[0], obs32[3]));
        let fixed = e.fixed_frames();
        let in_world: Vec<&str> = fixed
            .iter()
            .filter(|f| f.parent == WORLD)
            .map(|f| f.child.as_str())
            .collect();
        assert_eq!(in_world, ["base_link", "table"]);
        // Reach has no object, and its observation (10 values) none either.
        let mut r = env(FetchModel::Reach);
        let obs = r.reset_f64(&mut ChaCha8Rng::seed_from_u64(3)).observation;
        let in_world = r.moving_frames().into_iter().filter(|f| f.parent == WORLD);
        assert_eq!(in_world.count(), 1);
        let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        assert_eq!(gripper_and_object(&obs32).unwrap().1, None);
        assert_eq!(gripper_and_object(&[1.0, 2.0]), None);
    }

    #[test]
    fn joint_states_carry_the_fetch_urdf_joint_names() {
        let e = env(FetchModel::Push);
        let names: Vec<String> = e.joint_states().into_iter().map(|j| j.0).collect();
        for urdf in [
            "torso_lift_joint",
            "head_pan_joint",
            "head_tilt_joint",
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "upperarm_roll_joint",
            "elbow_flex_joint",
            "forearm_roll_joint",
            "wrist_flex_joint",
            "wrist_roll_joint",
            "r_gripper_finger_joint",
            "l_gripper_finger_joint",
        ] {
            assert!(
                names.iter().any(|n| n == urdf),
                "{urdf} missing from {names:?}"
            );
        }
        assert_eq!(names.len(), 12, "{names:?}");
        assert!(names
            .iter()
            .all(|n| !n.contains(':') && !n.starts_with("slide")));
    }
}
