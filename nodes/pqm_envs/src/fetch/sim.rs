//! A thin owner of one MuJoCo model and its data, over mujoco-rs's C API.
//!
//! All unsafe code of the Fetch environment is here: loading, stepping,
//! slices over the model's and data's arrays, and name look-ups (done once,
//! at construction, never per step).

use crate::EnvError;
use mujoco_rs::mujoco_c as mj;
use std::ffi::CString;
use std::path::Path;

/// MuJoCo object types used for name look-ups (`mjtObj`).
#[derive(Debug, Clone, Copy)]
pub enum Obj {
    Body = 1,
    Joint = 3,
    Site = 6,
}

/// Joint types (`mjtJoint`).
pub const JNT_FREE: i32 = 0;
pub const JNT_BALL: i32 = 1;
/// Equality type of a weld (`mjEQ_WELD`).
pub const EQ_WELD: i32 = 1;
/// Numbers per equality constraint's data (`mjNEQDATA`).
pub const NEQDATA: usize = mj::mjNEQDATA as usize;

/// One model and its data, owned.
pub struct Sim {
    m: *mut mj::mjModel,
    d: *mut mj::mjData,
}

// SAFETY: a Sim exclusively owns its model and data; MuJoCo keeps no
// thread-local state for them.
unsafe impl Send for Sim {}

impl Drop for Sim {
    fn drop(&mut self) {
        // SAFETY: both pointers come from mj_loadXML / mj_makeData and are freed once.
        unsafe {
            mj::mj_deleteData(self.d);
            mj::mj_deleteModel(self.m);
        }
    }
}

macro_rules! data_slice {
    ($name:ident, $name_mut:ident, $field:ident, $len:expr) => {
        pub fn $name(&self) -> &[f64] {
            // SAFETY: the array has `$len` elements for this model.
            unsafe { std::slice::from_raw_parts((*self.d).$field, $len(self)) }
        }
        pub fn $name_mut(&mut self) -> &mut [f64] {
            // SAFETY: as above; &mut self gives exclusive access.
            unsafe { std::slice::from_raw_parts_mut((*self.d).$field, $len(self)) }
        }
    };
}

impl Sim {
    /// Loads an MJCF file.
    pub fn load(path: &Path) -> Result<Self, EnvError> {
        let fail = |reason: String| EnvError::Model {
            path: path.display().to_string(),
            reason,
        };
        if !path.exists() {
            return Err(fail("the file does not exist".into()));
        }
        let c_path =
            CString::new(path.to_string_lossy().as_bytes()).map_err(|e| fail(e.to_string()))?;
        let mut err = vec![0 as std::os::raw::c_char; 1000];
        // SAFETY: valid NUL-terminated path and error buffer of the given size.
        let m = unsafe {
            mj::mj_loadXML(
                c_path.as_ptr(),
                std::ptr::null(),
                err.as_mut_ptr(),
                err.len() as i32,
            )
        };
        if m.is_null() {
            // SAFETY: MuJoCo writes a NUL-terminated message into `err`.
            let msg = unsafe { std::ffi::CStr::from_ptr(err.as_ptr()) };
            return Err(fail(msg.to_string_lossy().into_owned()));
        }
        // SAFETY: m is a valid model.
        let d = unsafe { mj::mj_makeData(m) };
        if d.is_null() {
            // SAFETY: m was allocated by mj_loadXML.
            unsafe { mj::mj_deleteModel(m) };
            return Err(fail("mj_makeData failed".into()));
        }
        Ok(Self { m, d })
    }

    fn model(&self) -> &mj::mjModel {
        // SAFETY: valid for the life of self.
        unsafe { &*self.m }
    }

    fn nq(&self) -> usize {
        self.model().nq as usize
    }
    fn nv(&self) -> usize {
        self.model().nv as usize
    }
    fn nu(&self) -> usize {
        self.model().nu as usize
    }
    fn nmocap3(&self) -> usize {
        3 * self.model().nmocap as usize
    }
    fn nmocap4(&self) -> usize {
        4 * self.model().nmocap as usize
    }
    fn nbody3(&self) -> usize {
        3 * self.model().nbody as usize
    }
    fn nbody4(&self) -> usize {
        4 * self.model().nbody as usize
    }
    fn nsite3(&self) -> usize {
        3 * self.model().nsite as usize
    }
    fn nsite9(&self) -> usize {
        9 * self.model().nsite as usize
    }

    data_slice!(qpos, qpos_mut, qpos, Self::nq);
    data_slice!(qvel, qvel_mut, qvel, Self::nv);
    data_slice!(_ctrl, ctrl_mut, ctrl, Self::nu);
    data_slice!(mocap_pos, mocap_pos_mut, mocap_pos, Self::nmocap3);
    data_slice!(mocap_quat, mocap_quat_mut, mocap_quat, Self::nmocap4);
    data_slice!(xpos, _xpos_mut, xpos, Self::nbody3);
    data_slice!(xquat, _xquat_mut, xquat, Self::nbody4);
    data_slice!(site_xpos, _site_xpos_mut, site_xpos, Self::nsite3);
    data_slice!(site_xmat, _site_xmat_mut, site_xmat, Self::nsite9);

    /// Simulation time.
    pub fn time(&self) -> f64 {
        // SAFETY: valid data.
        unsafe { (*self.d).time }
    }

    /// Sets the simulation time.
    pub fn set_time(&mut self, t: f64) {
        // SAFETY: valid data, exclusive access.
        unsafe { (*self.d).time = t }
    }

    /// Physics time step of the model.
    pub fn timestep(&self) -> f64 {
        self.model().opt.timestep
    }

    /// Number of position / velocity coordinates.
    pub fn dims(&self) -> (usize, usize) {
        (self.nq(), self.nv())
    }

    /// Id of a named object.
    pub fn id(&self, obj: Obj, name: &str) -> Result<usize, EnvError> {
        let c = CString::new(name).expect("names have no NUL");
        // SAFETY: valid model, NUL-terminated name.
        let id = unsafe { mj::mj_name2id(self.m, obj as i32, c.as_ptr()) };
        usize::try_from(id).map_err(|_| EnvError::MissingName {
            kind: format!("{obj:?}").to_lowercase(),
            name: name.into(),
        })
    }

    /// Names of all joints, in id order.
    pub fn joint_names(&self) -> Vec<String> {
        let m = self.model();
        (0..m.njnt as usize)
            .map(|j| {
                // SAFETY: name_jntadr indexes NUL-terminated strings in `names`.
                unsafe {
                    let adr = *m.name_jntadr.add(j) as usize;
                    std::ffi::CStr::from_ptr(m.names.add(adr))
                        .to_string_lossy()
                        .into_owned()
                }
            })
            .collect()
    }

    fn int_at(&self, p: *mut i32, i: usize) -> i32 {
        // SAFETY: callers index within the array's model-defined length.
        unsafe { *p.add(i) }
    }

    /// `(type, qposadr, dofadr)` of joint `j`.
    pub fn joint(&self, j: usize) -> (i32, usize, usize) {
        let m = self.model();
        assert!(j < m.njnt as usize);
        (
            self.int_at(m.jnt_type, j),
            self.int_at(m.jnt_qposadr, j) as usize,
            self.int_at(m.jnt_dofadr, j) as usize,
        )
    }

    /// Mocap index of a body (-1: none).
    pub fn body_mocapid(&self, body: usize) -> i32 {
        assert!(body < self.model().nbody as usize);
        self.int_at(self.model().body_mocapid, body)
    }

    /// Equality constraints: `(type, obj1, obj2)`.
    pub fn equalities(&self) -> Vec<(i32, usize, usize)> {
        let m = self.model();
        (0..m.neq as usize)
            .map(|i| {
                (
                    self.int_at(m.eq_type, i),
                    self.int_at(m.eq_obj1id, i) as usize,
                    self.int_at(m.eq_obj2id, i) as usize,
                )
            })
            .collect()
    }

    /// The data of equality constraint `i`, mutable.
    pub fn eq_data_mut(&mut self, i: usize) -> &mut [f64] {
        let m = self.model();
        assert!(i < m.neq as usize);
        // SAFETY: eq_data holds neq * NEQDATA numbers.
        unsafe { std::slice::from_raw_parts_mut(m.eq_data.add(i * NEQDATA), NEQDATA) }
    }

    /// Actuators: `(biastype, transmission joint id)`.
    pub fn actuators(&self) -> Vec<(i32, usize)> {
        let m = self.model();
        (0..m.nu as usize)
            .map(|i| {
                (
                    self.int_at(m.actuator_biastype, i),
                    self.int_at(m.actuator_trnid, 2 * i) as usize,
                )
            })
            .collect()
    }

    /// `mj_resetData`.
    pub fn reset_data(&mut self) {
        // SAFETY: valid model and data.
        unsafe { mj::mj_resetData(self.m, self.d) }
    }

    /// `mj_forward`.
    pub fn forward(&mut self) {
        // SAFETY: valid model and data.
        unsafe { mj::mj_forward(self.m, self.d) }
    }

    /// `mj_kinematics` then `mj_comPos`: every position-dependent quantity
    /// the observation and the next step read (body and site poses, the
    /// quantities site Jacobians use), without the rest of `mj_forward`.
    pub fn kinematics(&mut self) {
        // SAFETY: valid model and data.
        unsafe {
            mj::mj_kinematics(self.m, self.d);
            mj::mj_comPos(self.m, self.d);
        }
    }

    /// `n` calls of `mj_step`.
    pub fn step(&mut self, n: usize) {
        for _ in 0..n {
            // SAFETY: valid model and data.
            unsafe { mj::mj_step(self.m, self.d) }
        }
    }

    /// Translational and rotational site Jacobians into `(3 * nv)` buffers.
    pub fn jac_site(&self, site: usize, jacp: &mut [f64], jacr: &mut [f64]) {
        let nv = self.nv();
        assert!(jacp.len() == 3 * nv && jacr.len() == 3 * nv);
        // SAFETY: buffers of 3 * nv; valid site id checked at look-up.
        unsafe {
            mj::mj_jacSite(
                self.m,
                self.d,
                jacp.as_mut_ptr(),
                jacr.as_mut_ptr(),
                site as i32,
            )
        }
    }

    /// Total number of MuJoCo warnings raised so far (instability, bad
    /// accelerations, ...); reset by `mj_resetData`.
    pub fn warnings(&self) -> i64 {
        // SAFETY: valid data.
        unsafe { (*self.d).warning.iter().map(|w| i64::from(w.number)).sum() }
    }
}
