//! A Fetch episode's dynamics: resets (gymnasium-robotics' sampling, the
//! grasped start), state save and restore, steps and the observation.

use super::*;

impl FetchEnv {
    /// New episode with gymnasium-robotics' sampling (object at least 0.1 m
    /// from the gripper in the plane; goals on the table, or in the air half
    /// of the time for PickAndPlace; Slide's far goals).
    pub fn reset_f64(&mut self, rng: &mut ChaCha8Rng) -> FetchStep {
        self.sim.reset_data();
        self.sim.set_time(self.initial_time);
        let q0 = self.initial_qpos.clone();
        self.sim.qpos_mut().copy_from_slice(&q0);
        let v0 = self.initial_qvel.clone();
        self.sim.qvel_mut().copy_from_slice(&v0);
        let g = self.initial_gripper_xpos;
        if let Some(q) = self.object_qpos {
            let mut xy = [g[0], g[1]];
            while ((xy[0] - g[0]).powi(2) + (xy[1] - g[1]).powi(2)).sqrt() < 0.1 {
                let r = self.p.obj_range;
                xy = [
                    g[0] + rng.random_range(-r..r),
                    g[1] + rng.random_range(-r..r),
                ];
            }
            self.sim.qpos_mut()[q..q + 2].copy_from_slice(&xy);
        }
        self.sim.forward();
        let goal = self
            .space
            .sample_point(self.initial_gripper_xpos, self.height_offset, rng);
        self.goal = goal;
        self.steps = 0;
        self.observe(None)
    }

    /// A reset (as [`Self::reset_f64`]), then a scripted grasp with the
    /// real dynamics: open the fingers over the object, descend, close, lift
    /// by `lift` metres. The episode's step count starts after it. Returns
    /// the first state; the grasp may slip (the state is a real one either
    /// way), which [`Self::is_holding`] tells.
    pub fn reset_grasped(
        &mut self,
        rng: &mut ChaCha8Rng,
        lift: f64,
    ) -> Result<FetchStep, EnvError> {
        let mut s = self.reset_f64(rng);
        let Some(site) = self.object_site else {
            return Ok(s);
        };
        if self.p.block_gripper {
            return Ok(s);
        }
        let object = self.site_xpos(site);
        // (waypoint, fingers, steps at most, done within): above, down,
        // close (all its steps), lift.
        let above = [object[0], object[1], object[2] + 0.06];
        let at = [object[0], object[1], object[2]];
        let up = [object[0], object[1], object[2] + lift];
        // A held object rises about 3 cm a step: 12 steps lift it 0.3 m,
        // higher lifts get the steps they need.
        let lift_steps = 12.max((lift / 0.025).ceil() as usize);
        for (target, fingers, max_steps, tolerance) in [
            (above, 1.0, 20, 0.01),
            (at, 1.0, 12, 0.006),
            (at, -1.0, 6, f64::INFINITY),
            (up, -1.0, lift_steps, 0.01),
        ] {
            for k in 0..max_steps {
                let grip = self.site_xpos(self.grip_site);
                let delta: [f64; 3] = std::array::from_fn(|i| target[i] - grip[i]);
                let dist = delta.iter().map(|d| d * d).sum::<f64>().sqrt();
                // Closing runs all its steps; moving stops once there.
                if dist < tolerance && k > 0 {
                    break;
                }
                let a: Vec<f64> = delta
                    .iter()
                    .map(|d| (d / POSITION_STEP_M * 2.0).clamp(-1.0, 1.0))
                    .chain([fingers])
                    .collect();
                s = self.step_f64(&a)?;
                if s.unstable.is_some() {
                    return Ok(s);
                }
            }
        }
        self.steps = 0;
        Ok(s)
    }

    /// Whether the object sits between the fingers (centred under the grip
    /// site within 1.5 cm, at most 4 cm below it) and off the table: what a
    /// successful grasp leaves.
    pub fn is_holding(&self) -> bool {
        let Some(site) = self.object_site else {
            return false;
        };
        let (o, g) = (self.site_xpos(site), self.site_xpos(self.grip_site));
        let planar = ((o[0] - g[0]).powi(2) + (o[1] - g[1]).powi(2)).sqrt();
        planar < 0.015 && (0.0..0.04).contains(&(g[2] - o[2])) && o[2] > self.height_offset + 0.01
    }

    /// Name, position and velocity of the robot's joints (torso, head,
    /// arm, fingers): what `/joint_states` carries, named as in the Fetch
    /// robot's URDF (`shoulder_pan_joint`, ...: MuJoCo's `robot0:` prefix
    /// dropped). The base's slide joints (`robot0:slide0..2`, which the
    /// tasks never move) are left out, as is the object's free joint.
    pub fn joint_states(&self) -> Vec<(String, f64, f64)> {
        let (qpos, qvel) = (self.sim.qpos(), self.sim.qvel());
        self.sim
            .joint_names()
            .into_iter()
            .enumerate()
            .filter_map(|(j, name)| {
                let (kind, qa, va) = self.sim.joint(j);
                let urdf = name.strip_prefix("robot0:")?;
                // mjJNT_SLIDE = 2, mjJNT_HINGE = 3.
                let robot_joint = (kind == 2 || kind == 3) && !urdf.starts_with("slide");
                robot_joint.then(|| (urdf.to_string(), qpos[qa], qvel[va]))
            })
            .collect()
    }

    /// Simulation time in seconds (what `state().time` holds, without
    /// copying the state).
    pub fn time(&self) -> f64 {
        self.sim.time()
    }

    /// The state to save (qpos, qvel, time, goal, mocap).
    pub fn state(&self) -> FetchState {
        FetchState {
            qpos: self.sim.qpos().to_vec(),
            qvel: self.sim.qvel().to_vec(),
            time: self.sim.time(),
            goal: self.goal.to_vec(),
            mocap_pos: Some(self.sim.mocap_pos().to_vec()),
            mocap_quat: Some(self.sim.mocap_quat().to_vec()),
        }
    }

    /// Starts from a saved state, exactly as a reset that drew it would.
    pub fn set_state(&mut self, s: &FetchState) -> Result<FetchStep, EnvError> {
        let (nq, nv) = self.sim.dims();
        let check = |field: &'static str, v: &[f64], n: usize| -> Result<(), EnvError> {
            if v.len() != n {
                return Err(EnvError::WrongLength {
                    field,
                    got: v.len(),
                    expected: n,
                });
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(EnvError::NonFinite { field });
            }
            Ok(())
        };
        check("qpos", &s.qpos, nq)?;
        check("qvel", &s.qvel, nv)?;
        check("goal", &s.goal, 3)?;
        check("time", &[s.time], 1)?;
        let nm = self.sim.mocap_pos().len();
        if let Some(mp) = &s.mocap_pos {
            check("mocap_pos", mp, nm)?;
        }
        if let Some(mq) = &s.mocap_quat {
            check("mocap_quat", mq, nm / 3 * 4)?;
        }
        self.sim.reset_data();
        self.sim.set_time(s.time);
        self.sim.qpos_mut().copy_from_slice(&s.qpos);
        self.sim.qvel_mut().copy_from_slice(&s.qvel);
        if let Some(mp) = &s.mocap_pos {
            self.sim.mocap_pos_mut().copy_from_slice(mp);
        }
        if let Some(mq) = &s.mocap_quat {
            self.sim.mocap_quat_mut().copy_from_slice(mq);
        }
        self.goal = [s.goal[0], s.goal[1], s.goal[2]];
        self.sim.forward();
        self.steps = 0;
        Ok(self.observe(None))
    }

    /// One control step with a float64 action (dx, dy, dz, gripper),
    /// clipped and scaled in float64 as gymnasium-robotics does a float64
    /// array.
    pub fn step_f64(&mut self, action: &[f64]) -> Result<FetchStep, EnvError> {
        check_action(action.len(), action.iter().all(|a| a.is_finite()))?;
        let a: [f64; ACTION_DIM] = std::array::from_fn(|i| action[i].clamp(-1.0, 1.0));
        self.apply(std::array::from_fn(|i| a[i] * POSITION_STEP_M), a[3])
    }

    /// One control step with a float32 action, as gymnasium-robotics steps
    /// the float32 array a PyTorch policy (or `/pqm/action`) gives it: the
    /// clip (`np.clip` against the float32 action space) and the position
    /// scaling (`pos_ctrl *= 0.05` on the float32 array) happen in float32;
    /// only then do the values meet the float64 mocap and controls.
    pub fn step_f32(&mut self, action: &[f32]) -> Result<FetchStep, EnvError> {
        check_action(action.len(), action.iter().all(|a| a.is_finite()))?;
        let a: [f32; ACTION_DIM] = std::array::from_fn(|i| action[i].clamp(-1.0, 1.0));
        self.apply(
            std::array::from_fn(|i| f64::from(a[i] * POSITION_STEP_M as f32)),
            f64::from(a[3]),
        )
    }

    /// The step shared by both precisions: `pos` (already scaled, m) moves
    /// the mocap, `fingers` drives the gripper actuators (none when the
    /// gripper is blocked).
    pub(super) fn apply(&mut self, pos: [f64; 3], fingers: f64) -> Result<FetchStep, EnvError> {
        let grip = if self.p.block_gripper { 0.0 } else { fingers };
        // ctrl_set_action: the gripper part of the action.
        for (i, &(bias, joint)) in self.actuators.iter().enumerate().take(2) {
            let value = if bias == 0 {
                grip
            } else {
                let q = self.sim.joint(joint).1;
                self.sim.qpos()[q] + grip
            };
            self.sim.ctrl_mut()[i] = value;
        }
        // mocap_set_action: re-seat each welded mocap on its body, then move it.
        for k in 0..self.welds.len() {
            let (m, body) = self.welds[k];
            let mut xp = [0.0; 3];
            let mut xq = [0.0; 4];
            xp.copy_from_slice(&self.sim.xpos()[3 * body..3 * body + 3]);
            xq.copy_from_slice(&self.sim.xquat()[4 * body..4 * body + 4]);
            self.sim.mocap_pos_mut()[3 * m..3 * m + 3].copy_from_slice(&xp);
            self.sim.mocap_quat_mut()[4 * m..4 * m + 4].copy_from_slice(&xq);
        }
        for p in self.sim.mocap_pos_mut().chunks_exact_mut(3) {
            p.iter_mut().zip(pos).for_each(|(x, d)| *x += d);
        }
        for q in self.sim.mocap_quat_mut().chunks_exact_mut(4) {
            q.iter_mut()
                .zip([1.0, 0.0, 1.0, 0.0])
                .for_each(|(x, d)| *x += d);
        }
        let warnings_before = self.sim.warnings();
        let start = std::time::Instant::now();
        self.sim.step(N_SUBSTEPS);
        self.physics += start.elapsed();
        if self.p.block_gripper {
            for q in self.finger_qpos {
                self.sim.qpos_mut()[q] = 0.0;
            }
            // gymnasium-robotics runs mj_forward here. Only its kinematics
            // and com stages feed what follows (the observation, the mocap
            // re-seating; the next mj_step recomputes everything else and
            // its warm start is only written by mj_step), so they suffice:
            // the parity test checks the trajectories stay identical.
            let start = std::time::Instant::now();
            self.sim.kinematics();
            self.callback_physics += start.elapsed();
        }
        self.steps += 1;
        let unstable = if self.sim.warnings() > warnings_before {
            Some(format!(
                "MuJoCo raised {} warning(s) during the step (simulation unstable)",
                self.sim.warnings() - warnings_before
            ))
        } else if self
            .sim
            .qpos()
            .iter()
            .chain(self.sim.qvel())
            .any(|x| !x.is_finite())
        {
            Some("the simulation state became non-finite".into())
        } else {
            None
        };
        Ok(self.observe(unstable))
    }

    /// Seconds spent by `step_f64` so far inside the 20 `mj_step`s, and
    /// inside the blocked-gripper callback's kinematics: the physics the
    /// environment cannot avoid, for benchmarks.
    pub fn physics_seconds(&self) -> (f64, f64) {
        (
            self.physics.as_secs_f64(),
            self.callback_physics.as_secs_f64(),
        )
    }

    pub(super) fn observe(&mut self, unstable: Option<String>) -> FetchStep {
        let dt = self.dt();
        let grip_pos = self.site_xpos(self.grip_site);
        let velp = |env: &mut Self, site: usize| -> ([f64; 3], [f64; 3]) {
            env.sim.jac_site(site, &mut env.jacp, &mut env.jacr);
            let qvel = env.sim.qvel();
            let nv = qvel.len();
            let mut p = [0.0; 3];
            let mut r = [0.0; 3];
            for i in 0..3 {
                p[i] = (0..nv).map(|k| env.jacp[i * nv + k] * qvel[k]).sum();
                r[i] = (0..nv).map(|k| env.jacr[i * nv + k] * qvel[k]).sum();
            }
            (p, r)
        };
        let (gp, _) = velp(self, self.grip_site);
        let grip_velp = gp.map(|v| v * dt);
        let n = self.robot_joints.len();
        let qpos = self.sim.qpos();
        let qvel = self.sim.qvel();
        let gripper_state = [
            qpos[self.robot_joints[n - 2].0],
            qpos[self.robot_joints[n - 1].0],
        ];
        let gripper_vel = [
            qvel[self.robot_joints[n - 2].1] * dt,
            qvel[self.robot_joints[n - 1].1] * dt,
        ];
        let mut obs = Vec::with_capacity(self.task.obs_dim());
        obs.extend_from_slice(&grip_pos);
        if let Some(o) = self.object_site {
            let object_pos = self.site_xpos(o);
            let mat = &self.sim.site_xmat()[9 * o..9 * o + 9];
            let rot = mat2euler(mat);
            let (op, or) = velp(self, o);
            let object_velp: Vec<f64> =
                op.iter().zip(&grip_velp).map(|(v, g)| v * dt - g).collect();
            let object_velr: Vec<f64> = or.iter().map(|v| v * dt).collect();
            obs.extend_from_slice(&object_pos);
            obs.extend(object_pos.iter().zip(&grip_pos).map(|(o, g)| o - g));
            obs.extend_from_slice(&gripper_state);
            obs.extend_from_slice(&rot);
            obs.extend(object_velp);
            obs.extend(object_velr);
        } else {
            obs.extend_from_slice(&gripper_state);
        }
        obs.extend_from_slice(&grip_velp);
        obs.extend_from_slice(&gripper_vel);
        let achieved = self.space.achieved(&obs);
        let desired = self.space.goal_of(self.goal);
        let d = achieved
            .iter()
            .zip(&desired)
            .map(|(a, g)| (a - g) * (a - g))
            .sum::<f64>()
            .sqrt();
        FetchStep {
            observation: obs,
            achieved_goal: achieved,
            desired_goal: desired,
            reward: match self.reward_type {
                RewardType::Sparse if d > self.space.tolerance => -1.0,
                RewardType::Sparse => 0.0,
                RewardType::Dense => -d,
            },
            is_success: d < self.space.tolerance,
            qpos: self.sim.qpos().to_vec(),
            unstable,
        }
    }
}
