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

/// A body of the model's kinematic tree, as compiled (MuJoCo's
/// quaternions are `[w, x, y, z]`).
#[derive(Debug, Clone, PartialEq)]
pub struct BodyInfo {
    pub name: String,
    /// Parent body id (the world body, 0, is its own parent).
    pub parent: usize,
    /// Pose in the parent's frame with every joint at its reference.
    pub pos: [f64; 3],
    pub quat: [f64; 4],
    /// Its joints' ids.
    pub joints: std::ops::Range<usize>,
    /// Its geoms' ids.
    pub geoms: std::ops::Range<usize>,
    pub mass: f64,
    /// Centre of mass and principal axes in the body frame, and the
    /// diagonal inertia in those axes.
    pub ipos: [f64; 3],
    pub iquat: [f64; 4],
    pub inertia: [f64; 3],
}

/// A joint, as compiled.
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    pub name: String,
    /// `mjtJoint`: free 0, ball 1, slide 2, hinge 3.
    pub kind: i32,
    pub qpos_adr: usize,
    /// Axis and anchor in the body frame.
    pub axis: [f64; 3],
    pub anchor: [f64; 3],
    /// `[lower, upper]`, meaningful when `limited`.
    pub range: [f64; 2],
    pub limited: bool,
    /// The position at which the body sits at its compiled pose (`ref`).
    pub qpos0: f64,
}

/// A geom, as compiled (a mesh geom's pose is that of the mesh's
/// inertial frame, see [`MeshInfo`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GeomInfo {
    /// `mjtGeom`: plane 0, sphere 2, capsule 3, ellipsoid 4, cylinder 5,
    /// box 6, mesh 7.
    pub kind: i32,
    pub size: [f64; 3],
    pub pos: [f64; 3],
    pub quat: [f64; 4],
    pub rgba: [f32; 4],
    /// The mesh id of a mesh geom.
    pub mesh: Option<usize>,
    /// Its material's colour, when it has a material.
    pub material_rgba: Option<[f32; 4]>,
    /// Whether it takes part in contacts (contype or conaffinity set).
    pub collides: bool,
}

/// A mesh asset: MuJoCo moves a mesh's vertices to its inertial frame at
/// compile time; `pos` and `quat` are that frame in the asset file's.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshInfo {
    pub name: String,
    /// The asset file, as the model names it (relative to its `meshdir`).
    pub file: Option<String>,
    pub pos: [f64; 3],
    pub quat: [f64; 4],
    pub scale: [f64; 3],
}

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
            .map(|j| self.name_of(m.name_jntadr, j))
            .collect()
    }

    /// The NUL-terminated name at `adr[i]` in the model's `names`.
    fn name_of(&self, adr: *mut i32, i: usize) -> String {
        // SAFETY: name_*adr index NUL-terminated strings in `names`.
        unsafe {
            let at = *adr.add(i) as usize;
            std::ffi::CStr::from_ptr(self.model().names.add(at))
                .to_string_lossy()
                .into_owned()
        }
    }

    /// `N` values of row `i` of a model array of rows of `N`.
    fn row<T: Copy, const N: usize>(&self, p: *mut T, i: usize) -> [T; N] {
        // SAFETY: callers index rows within the array's model-defined length.
        unsafe { std::array::from_fn(|k| *p.add(N * i + k)) }
    }

    /// Every body, in id order (a parent before its children).
    pub fn bodies(&self) -> Vec<BodyInfo> {
        let m = self.model();
        let range = |adr: *mut i32, num: *mut i32, b: usize| {
            let (a, n) = (
                self.int_at(adr, b).max(0) as usize,
                self.int_at(num, b) as usize,
            );
            a..a + n
        };
        (0..m.nbody as usize)
            .map(|b| BodyInfo {
                name: self.name_of(m.name_bodyadr, b),
                parent: self.int_at(m.body_parentid, b) as usize,
                pos: self.row(m.body_pos, b),
                quat: self.row(m.body_quat, b),
                joints: range(m.body_jntadr, m.body_jntnum, b),
                geoms: range(m.body_geomadr, m.body_geomnum, b),
                mass: self.row::<f64, 1>(m.body_mass, b)[0],
                ipos: self.row(m.body_ipos, b),
                iquat: self.row(m.body_iquat, b),
                inertia: self.row(m.body_inertia, b),
            })
            .collect()
    }

    /// Every joint, in id order.
    pub fn joints(&self) -> Vec<JointInfo> {
        let m = self.model();
        (0..m.njnt as usize)
            .map(|j| {
                let qpos_adr = self.int_at(m.jnt_qposadr, j) as usize;
                JointInfo {
                    name: self.name_of(m.name_jntadr, j),
                    kind: self.int_at(m.jnt_type, j),
                    qpos_adr,
                    axis: self.row(m.jnt_axis, j),
                    anchor: self.row(m.jnt_pos, j),
                    range: self.row(m.jnt_range, j),
                    limited: self.row::<bool, 1>(m.jnt_limited, j)[0],
                    qpos0: self.row::<f64, 1>(m.qpos0, qpos_adr)[0],
                }
            })
            .collect()
    }

    /// Every geom, in id order.
    pub fn geoms(&self) -> Vec<GeomInfo> {
        let m = self.model();
        let id = |p: *mut i32, g: usize| usize::try_from(self.int_at(p, g)).ok();
        (0..m.ngeom as usize)
            .map(|g| {
                let kind = self.int_at(m.geom_type, g);
                GeomInfo {
                    kind,
                    size: self.row(m.geom_size, g),
                    pos: self.row(m.geom_pos, g),
                    quat: self.row(m.geom_quat, g),
                    rgba: self.row(m.geom_rgba, g),
                    // mjGEOM_MESH = 7; other types use dataid for hfields and sdfs.
                    mesh: id(m.geom_dataid, g).filter(|_| kind == 7),
                    material_rgba: id(m.geom_matid, g).map(|mat| self.row(m.mat_rgba, mat)),
                    collides: self.int_at(m.geom_contype, g) != 0
                        || self.int_at(m.geom_conaffinity, g) != 0,
                }
            })
            .collect()
    }

    /// Every mesh asset, in id order.
    pub fn meshes(&self) -> Vec<MeshInfo> {
        let m = self.model();
        (0..m.nmesh as usize)
            .map(|i| {
                let path = self.int_at(m.mesh_pathadr, i);
                MeshInfo {
                    name: self.name_of(m.name_meshadr, i),
                    file: (path >= 0).then(|| {
                        // SAFETY: a non-negative path address indexes a
                        // NUL-terminated string in `paths`.
                        unsafe {
                            std::ffi::CStr::from_ptr(m.paths.add(path as usize))
                                .to_string_lossy()
                                .into_owned()
                        }
                    }),
                    pos: self.row(m.mesh_pos, i),
                    quat: self.row(m.mesh_quat, i),
                    scale: self.row(m.mesh_scale, i),
                }
            })
            .collect()
    }

    /// The compiled vertices of mesh `i` (in its inertial frame).
    pub fn mesh_vertices(&self, i: usize) -> Vec<[f32; 3]> {
        let m = self.model();
        assert!(i < m.nmesh as usize);
        let adr = self.int_at(m.mesh_vertadr, i) as usize;
        let num = self.int_at(m.mesh_vertnum, i) as usize;
        (adr..adr + num).map(|v| self.row(m.mesh_vert, v)).collect()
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
