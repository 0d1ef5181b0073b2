//! Offscreen pictures of a Fetch scene with MuJoCo's own renderer (through
//! mujoco-rs's EGL renderer: a GPU driver or Mesa's software rasteriser,
//! no display needed).
//!
//! A [`FetchRenderer`] owns its own copy of the task's model and data: it
//! draws a [`FetchState`] (what [`super::FetchEnv::state`] returns), so it
//! can live on another thread than the simulation (the camera of
//! `fetch_sim`) and never touches the environment's physics. Besides the
//! scene it draws the goal (the model's `target0` site, moved to the goal
//! as gymnasium-robotics' render callback does, with a red pin above it and
//! a disc of the success distance around it, which stay visible when the
//! target covers the site) and, when given, the
//! aimer's target state s' = h(s, g): a translucent copy of the object
//! where s' puts it and a translucent ball where s' puts the gripper — extra
//! geoms in MuJoCo's scene, not paint on the image.
//!
//! The OpenGL context is current on the thread that built the renderer:
//! build it on the thread that renders.

use super::{FetchModel, FetchState};
use crate::EnvError;
use mujoco_rs::mujoco_c as mj;
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use std::path::Path;

/// Frame size used where none is given (4:3, small enough for GIFs).
pub const DEFAULT_WIDTH: u32 = 320;
pub const DEFAULT_HEIGHT: u32 = 240;
/// Largest frame side: the model's offscreen buffer is enlarged to the
/// frame asked for, up to this (a common OpenGL renderbuffer limit).
pub const MAX_SIDE: u32 = 4096;

/// The default view: the table, the arm and the goal region from the
/// front-left, a little above the table (a free camera).
pub const DEFAULT_LOOKAT: [f64; 3] = [1.2, 0.75, 0.6];
pub const DEFAULT_DISTANCE: f64 = 1.45;
pub const DEFAULT_AZIMUTH: f64 = 150.0;
pub const DEFAULT_ELEVATION: f64 = -35.0;

/// The goal's marks, drawn besides the model's goal site so that the goal
/// stays visible where the aimer's translucent target covers it (a push
/// target sits on its goal): an opaque red pin standing
/// [`GOAL_PIN_HEIGHT`] above the goal with a ball on top, and a flat
/// translucent red disc at the goal's height whose radius is the success
/// distance.
pub const GOAL_RGBA: [f32; 4] = [0.95, 0.05, 0.05, 1.0];
pub const GOAL_DISC_RGBA: [f32; 4] = [0.95, 0.05, 0.05, 0.45];
pub const GOAL_PIN_HEIGHT: f64 = 0.09;
pub const GOAL_PIN_RADIUS: f64 = 0.003;
pub const GOAL_PIN_HEAD_RADIUS: f64 = 0.012;
/// Half the thickness of the goal's disc.
const GOAL_DISC_HALF_HEIGHT: f64 = 0.001;

/// Colour of the target object copy (translucent blue).
pub const TARGET_OBJECT_RGBA: [f32; 4] = [0.15, 0.45, 1.0, 0.45];
/// Colour and radius of the target gripper marker (translucent green).
pub const TARGET_GRIPPER_RGBA: [f32; 4] = [0.1, 0.9, 0.25, 0.55];
pub const TARGET_GRIPPER_RADIUS: f64 = 0.018;

/// Why a renderer could not be made or could not draw.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("no OpenGL driver for offscreen rendering ({reason}): MuJoCo renders through EGL, which needs libEGL.so.1 and a driver: a GPU's, or Mesa's software one (Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri; ./scripts/setup.sh installs them when run as root)")]
    NoGl { reason: String },
    #[error("unknown camera `{name}`: this model's cameras are {valid}; leave the camera empty for the default view of the table")]
    UnknownCamera { name: String, valid: String },
    #[error("frame size {width}x{height} is out of range: each side must be 1..={max} pixels")]
    BadSize { width: u32, height: u32, max: u32 },
    #[error("cannot load the model {path} for rendering: {reason}")]
    Model { path: String, reason: String },
    #[error("the state does not fit the model: {0}")]
    State(#[from] EnvError),
    #[error("rendering failed: {0}")]
    Draw(String),
}

/// Which camera draws the frames.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum CameraChoice {
    /// The free camera at [`DEFAULT_LOOKAT`] and friends.
    #[default]
    Default,
    /// A camera of the model, by name (`head_camera_rgb`, ...).
    Named(String),
}

impl CameraChoice {
    /// `""` is the default view, anything else a model camera's name.
    pub fn parse(name: &str) -> Self {
        if name.is_empty() {
            Self::Default
        } else {
            Self::Named(name.to_string())
        }
    }
}

/// Where the aimer's target state puts the gripper and the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetMarks {
    pub gripper: [f64; 3],
    /// `None` for Reach (no object).
    pub object: Option<[f64; 3]>,
}

impl TargetMarks {
    /// Reads a target state laid out as the task's observation: gripper at
    /// `s'[0..3]`, the object (tasks with one) at `s'[3..6]`.
    pub fn from_observation(task: FetchModel, target: &[f32]) -> Result<Self, EnvError> {
        if target.len() != task.obs_dim() {
            return Err(EnvError::WrongLength {
                field: "target state",
                got: target.len(),
                expected: task.obs_dim(),
            });
        }
        let at = |i: usize| [0, 1, 2].map(|k| f64::from(target[i + k]));
        Ok(Self {
            gripper: at(0),
            object: (task != FetchModel::Reach).then(|| at(3)),
        })
    }
}

/// One RGB frame, rows top to bottom, 3 bytes a pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// A pinhole camera's intrinsics in pixels (`sensor_msgs/CameraInfo`'s K).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// The camera of the last drawn frame: pose and frustum as MuJoCo's
/// renderer uses them (`mjvGLCamera`, the average of both eyes).
#[derive(Debug, Clone, Copy)]
struct View {
    pos: [f64; 3],
    forward: [f64; 3],
    up: [f64; 3],
    center: f64,
    half_width: f64,
    bottom: f64,
    top: f64,
    near: f64,
}

/// An offscreen renderer for one Fetch task's scene.
pub struct FetchRenderer {
    task: FetchModel,
    data: MjData<Box<MjModel>>,
    renderer: MjRenderer,
    width: u32,
    height: u32,
    target_site: usize,
    /// `site_xpos - site_pos` of the target site: its body's position
    /// (a fixed body, so constant).
    target_offset: [f64; 3],
    /// Half sizes of the object's box geom, for the target copy.
    object_half_size: Option<[f64; 3]>,
    view: Option<View>,
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The cameras a model defines, in id order.
fn camera_names(model: &MjModel) -> Vec<String> {
    (0..model.ffi().ncam as usize)
        .filter_map(|i| model.id_to_name(MjtObjBase::mjOBJ_CAMERA, i))
        .map(str::to_string)
        .collect()
}

/// The camera `choice` names in `model`: the default free view, or a
/// camera of the model (an unknown name refused, listing the model's).
fn camera_of(model: &MjModel, choice: &CameraChoice) -> Result<MjvCamera, RenderError> {
    Ok(match choice {
        CameraChoice::Default => {
            let mut c = MjvCamera::new_free(model);
            c.lookat = DEFAULT_LOOKAT;
            c.distance = DEFAULT_DISTANCE;
            c.azimuth = DEFAULT_AZIMUTH;
            c.elevation = DEFAULT_ELEVATION;
            c
        }
        CameraChoice::Named(name) => match model.name_to_id(MjtObjBase::mjOBJ_CAMERA, name) {
            Some(id) => MjvCamera::new_fixed(id),
            None => {
                return Err(RenderError::UnknownCamera {
                    name: name.clone(),
                    valid: camera_names(model).join(", "),
                })
            }
        },
    })
}

impl FetchRenderer {
    /// Loads `task`'s model from `assets` (see [`super::find_assets`]) and
    /// makes an offscreen renderer of `width` x `height` drawing through
    /// `camera`. Fails with [`RenderError::NoGl`] where no OpenGL driver
    /// can be opened, naming what to install.
    pub fn new(
        task: FetchModel,
        assets: &Path,
        width: u32,
        height: u32,
        camera: &CameraChoice,
    ) -> Result<Self, RenderError> {
        if !(1..=MAX_SIDE).contains(&width) || !(1..=MAX_SIDE).contains(&height) {
            return Err(RenderError::BadSize {
                width,
                height,
                max: MAX_SIDE,
            });
        }
        let path = assets.join("fetch").join(task.model_file());
        let mut model = Box::new(MjModel::from_xml(&path).map_err(|e| RenderError::Model {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?);
        let cam = camera_of(&model, camera)?;
        // The offscreen buffer must hold the frame: enlarge it if needed.
        {
            // SAFETY: plain integer fields of the model's visual settings,
            // read only when the rendering context is made below.
            let global = unsafe { &mut model.ffi_mut().vis.global };
            global.offwidth = global.offwidth.max(width as i32);
            global.offheight = global.offheight.max(height as i32);
        }
        let target_site = model
            .name_to_id(MjtObjBase::mjOBJ_SITE, "target0")
            .ok_or_else(|| EnvError::MissingName {
                kind: "site".into(),
                name: "target0".into(),
            })?;
        let object_half_size = model
            .name_to_id(MjtObjBase::mjOBJ_GEOM, "object0")
            .map(|g| model.geom_size()[g]);
        let renderer = MjRenderer::builder()
            .width(width)
            .height(height)
            .num_visual_user_geom(5)
            .camera(cam)
            .build(&model)
            .map_err(|e| match e {
                RendererError::GlutinError(g) => RenderError::NoGl {
                    reason: g.to_string(),
                },
                other => RenderError::Draw(other.to_string()),
            })?;
        let mut data = MjData::new(model);
        data.forward();
        let site_pos = data.model().site_pos()[target_site];
        // SAFETY: site_xpos has 3 * nsite values after mj_forward.
        let site_xpos = unsafe {
            std::slice::from_raw_parts(data.ffi().site_xpos, 3 * data.model().ffi().nsite as usize)
        };
        let target_offset = std::array::from_fn(|k| site_xpos[3 * target_site + k] - site_pos[k]);
        Ok(Self {
            task,
            data,
            renderer,
            width,
            height,
            target_site,
            target_offset,
            object_half_size,
            view: None,
        })
    }

    /// The task whose scene this draws.
    pub fn task(&self) -> FetchModel {
        self.task
    }

    /// The model's cameras, by name (the default view is not among them).
    pub fn cameras(&self) -> Vec<String> {
        camera_names(self.data.model())
    }

    /// Puts the scene in `state`: positions, velocities, mocap, time, and
    /// the goal site at the state's goal; then the kinematics.
    fn set_state(&mut self, state: &FetchState) -> Result<(), RenderError> {
        let m = self.data.model().ffi();
        let (nq, nv, nmocap) = (m.nq as usize, m.nv as usize, m.nmocap as usize);
        let check = |field: &'static str, got: usize, expected: usize| {
            (got == expected)
                .then_some(())
                .ok_or(EnvError::WrongLength {
                    field,
                    got,
                    expected,
                })
        };
        check("qpos", state.qpos.len(), nq)?;
        check("qvel", state.qvel.len(), nv)?;
        check("goal", state.goal.len(), 3)?;
        let (site, offset) = (self.target_site, self.target_offset);
        // SAFETY: the model's site_pos has 3 * nsite values; `site` < nsite.
        unsafe {
            let p = self.data.model_mut().ffi_mut().site_pos.add(3 * site);
            for (k, (g, o)) in state.goal.iter().zip(offset).enumerate() {
                *p.add(k) = g - o;
            }
        }
        // SAFETY: the data's arrays have the model's sizes, checked above
        // for the state's vectors (mocap: only as many values as both hold).
        unsafe {
            let d = self.data.ffi_mut();
            std::slice::from_raw_parts_mut(d.qpos, nq).copy_from_slice(&state.qpos);
            std::slice::from_raw_parts_mut(d.qvel, nv).copy_from_slice(&state.qvel);
            if let Some(mp) = &state.mocap_pos {
                let dst = std::slice::from_raw_parts_mut(d.mocap_pos, 3 * nmocap);
                let n = dst.len().min(mp.len());
                dst[..n].copy_from_slice(&mp[..n]);
            }
            if let Some(mq) = &state.mocap_quat {
                let dst = std::slice::from_raw_parts_mut(d.mocap_quat, 4 * nmocap);
                let n = dst.len().min(mq.len());
                dst[..n].copy_from_slice(&mq[..n]);
            }
            d.time = state.time;
        }
        self.data.kinematics();
        Ok(())
    }

    /// Draws `state`, with the aimer's target when `target` is given.
    pub fn render(
        &mut self,
        state: &FetchState,
        target: Option<&TargetMarks>,
    ) -> Result<Frame, RenderError> {
        self.set_state(state)?;
        let g = [state.goal[0], state.goal[1], state.goal[2]];
        let above = |h: f64| [g[0], g[1], g[2] + h];
        let mut geoms = vec![
            (
                MjtGeom::mjGEOM_CYLINDER,
                [super::DISTANCE_THRESHOLD, GOAL_DISC_HALF_HEIGHT, 0.0],
                g,
                GOAL_DISC_RGBA,
            ),
            (
                MjtGeom::mjGEOM_CAPSULE,
                [GOAL_PIN_RADIUS, 0.5 * GOAL_PIN_HEIGHT, 0.0],
                above(0.5 * GOAL_PIN_HEIGHT),
                GOAL_RGBA,
            ),
            (
                MjtGeom::mjGEOM_SPHERE,
                [GOAL_PIN_HEAD_RADIUS; 3],
                above(GOAL_PIN_HEIGHT),
                GOAL_RGBA,
            ),
        ];
        if let Some(t) = target {
            if let (Some(at), Some(half)) = (t.object, self.object_half_size) {
                geoms.push((MjtGeom::mjGEOM_BOX, half, at, TARGET_OBJECT_RGBA));
            }
            geoms.push((
                MjtGeom::mjGEOM_SPHERE,
                [TARGET_GRIPPER_RADIUS; 3],
                t.gripper,
                TARGET_GRIPPER_RGBA,
            ));
        }
        let user = self.renderer.user_scene_mut();
        user.clear_geom();
        for (kind, size, at, rgba) in geoms {
            // SAFETY: plain geom types with finite sizes, positions and
            // colours; the user scene holds the five geoms made for it.
            unsafe { user.try_create_geom(kind, Some(size), Some(at), None, Some(rgba)) }
                .map_err(|e| RenderError::Draw(e.to_string()))?;
        }
        let draw = |e: RendererError| RenderError::Draw(e.to_string());
        self.renderer.sync_data(&mut self.data).map_err(draw)?;
        self.view = Some(self.scene_view());
        self.renderer.render().map_err(draw)?;
        let rgb = self
            .renderer
            .rgb_flat()
            .ok_or_else(|| RenderError::Draw("no RGB buffer".into()))?
            .to_vec();
        Ok(Frame {
            width: self.width,
            height: self.height,
            rgb,
        })
    }

    /// The scene's camera after the last update (both eyes averaged).
    fn scene_view(&self) -> View {
        let cams = &self.renderer.scene().ffi().camera;
        let avg = |f: fn(&mj::mjvGLCamera) -> [f32; 3]| -> [f64; 3] {
            std::array::from_fn(|k| 0.5 * f64::from(f(&cams[0])[k] + f(&cams[1])[k]))
        };
        let c = &cams[0];
        let (bottom, top) = (f64::from(c.frustum_bottom), f64::from(c.frustum_top));
        // As mjr_render: a zero width means "from the viewport's aspect".
        let half_width = if c.frustum_width > 0.0 {
            f64::from(c.frustum_width)
        } else {
            0.5 * f64::from(self.width) / f64::from(self.height) * (top - bottom)
        };
        View {
            pos: avg(|c| c.pos),
            forward: avg(|c| c.forward),
            up: avg(|c| c.up),
            center: f64::from(c.frustum_center),
            half_width,
            bottom,
            top,
            near: f64::from(c.frustum_near),
        }
    }

    /// Where the world point `p` lands in the last frame, as (column, row)
    /// in pixels from the top-left corner; `None` before the first frame or
    /// for a point behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        let v = self.view?;
        let rel = [p[0] - v.pos[0], p[1] - v.pos[1], p[2] - v.pos[2]];
        let right = cross(v.forward, v.up);
        let z = dot(rel, v.forward);
        if z <= 0.0 {
            return None;
        }
        let (x, y) = (dot(rel, right) * v.near / z, dot(rel, v.up) * v.near / z);
        let u = (x - (v.center - v.half_width)) / (2.0 * v.half_width) * f64::from(self.width);
        let row = (v.top - y) / (v.top - v.bottom) * f64::from(self.height);
        Some((u, row))
    }

    /// The pinhole intrinsics of the last frame's camera (consistent with
    /// [`Self::project`]); `None` before the first frame.
    pub fn intrinsics(&self) -> Option<Intrinsics> {
        let v = self.view?;
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        Some(Intrinsics {
            fx: w * v.near / (2.0 * v.half_width),
            fy: h * v.near / (v.top - v.bottom),
            cx: w * (v.half_width - v.center) / (2.0 * v.half_width),
            cy: h * v.top / (v.top - v.bottom),
        })
    }
}
