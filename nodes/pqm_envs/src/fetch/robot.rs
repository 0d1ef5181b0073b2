//! The Fetch robot as ROS 2 tools know a robot, read from the MuJoCo model
//! the simulation loads (never written by hand): its links (every body of
//! the arm's kinematic tree below `base_link`), the joint that places each
//! link in its parent, and the geometry and inertia it carries. From it
//! come the URDF ([`Robot::urdf`], in `urdf.rs`) and each link's frame in
//! its parent for `/tf` and `/tf_static` ([`Robot::link_frames`]).
//!
//! A link's frame is its MuJoCo body's frame. A joint's origin is the
//! body's compiled pose moved back by the joint's reference position
//! (`qpos0`: MuJoCo places a body at its compiled pose when the joint is at
//! its reference, URDF when it is at 0), so that forward kinematics of the
//! URDF from the joint positions on `/joint_states` (MuJoCo's `qpos`) gives
//! the simulated link poses. Names drop MuJoCo's `robot0:` prefix, as
//! `/joint_states` does.

use super::pose::Pose;
use super::sim::{BodyInfo, GeomInfo, JointInfo, MeshInfo, Sim};
use crate::EnvError;
use std::path::{Path, PathBuf};

/// The body the robot description hangs from.
pub const ROOT_BODY: &str = "robot0:base_link";
/// MuJoCo's name prefix of the robot's bodies and joints.
const PREFIX: &str = "robot0:";

/// How a link moves in its parent.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    Fixed,
    /// A hinge without limits.
    Continuous,
    /// A hinge with limits (radians).
    Revolute {
        lower: f64,
        upper: f64,
    },
    /// A slide (metres; unlimited slides get MuJoCo's range as given).
    Prismatic {
        lower: f64,
        upper: f64,
    },
}

/// The joint placing a link in its parent.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkJoint {
    pub name: String,
    pub motion: Motion,
    /// Unit axis in the link's frame (unused when fixed).
    pub axis: [f64; 3],
    /// The link in its parent at joint position 0.
    pub origin: Pose,
    /// Where the position is in `qpos` (moving joints).
    pub qpos_adr: Option<usize>,
}

/// A shape as URDF draws it (sizes in metres).
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// `file`: the mesh file's absolute path.
    Mesh {
        file: PathBuf,
        scale: [f64; 3],
    },
    Box {
        size: [f64; 3],
    },
    Sphere {
        radius: f64,
    },
    Cylinder {
        radius: f64,
        length: f64,
    },
}

/// A geom of a link: where its shape's frame is in the link's.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    pub origin: Pose,
    pub shape: Shape,
    pub rgba: [f32; 4],
    /// Whether the simulation collides with it (a URDF `<collision>` too).
    pub collides: bool,
    /// The MuJoCo mesh, for mesh geoms.
    pub mesh_id: Option<usize>,
    /// The geom's own compiled pose in the link.
    pub geom_pose: Pose,
}

/// A link's mass and inertia (diagonal in `origin`'s axes).
#[derive(Debug, Clone, PartialEq)]
pub struct Inertial {
    pub origin: Pose,
    pub mass: f64,
    pub diagonal: [f64; 3],
}

/// One link of the description.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub name: String,
    /// Its MuJoCo body.
    pub body: usize,
    /// Index of the parent link; the root has none.
    pub parent: Option<usize>,
    /// The joint placing it in the parent; the root has none.
    pub joint: Option<LinkJoint>,
    pub inertial: Option<Inertial>,
    pub geometry: Vec<Geometry>,
}

/// The robot's links, the root first and every parent before its children.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    pub links: Vec<Link>,
}

/// A link's frame in its parent's, by names.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkFrame<'a> {
    pub parent: &'a str,
    pub child: &'a str,
    pub pose: Pose,
}

fn unprefixed(name: &str) -> String {
    name.strip_prefix(PREFIX).unwrap_or(name).to_string()
}

/// The name of the fixed joint above link `child`: `estop_link` ->
/// `estop_joint`, as the Fetch URDF names them.
fn fixed_joint_name(child: &str) -> String {
    format!("{}_joint", child.strip_suffix("_link").unwrap_or(child))
}

impl Robot {
    /// Reads the robot below [`ROOT_BODY`] from a loaded model; `xml` is
    /// the model file (named in errors). A
    /// body with more than one joint (but the root, whose slides place the
    /// base), a ball or free joint, or a hinge whose anchor is off the
    /// body's origin has no URDF equivalent here and is refused by name.
    pub fn from_model(sim: &Sim, xml: &Path) -> Result<Self, EnvError> {
        let fail = |reason: String| EnvError::Model {
            path: xml.display().to_string(),
            reason,
        };
        let (bodies, joints, geoms, meshes) =
            (sim.bodies(), sim.joints(), sim.geoms(), sim.meshes());
        let root = bodies
            .iter()
            .position(|b| b.name == ROOT_BODY)
            .ok_or_else(|| {
                fail(format!(
                    "no body named `{ROOT_BODY}` to describe the robot from"
                ))
            })?;
        // Body id -> link index, for the root's subtree (ids are in tree order).
        let mut link_of = vec![None; bodies.len()];
        let mut links = Vec::new();
        for (b, body) in bodies.iter().enumerate().skip(root) {
            let parent = if b == root {
                None
            } else {
                match link_of[body.parent] {
                    Some(p) => Some(p),
                    None => continue,
                }
            };
            let name = unprefixed(&body.name);
            let joint = match parent {
                None => None,
                Some(_) => Some(link_joint(body, &name, &joints).map_err(|e| fail(e.to_string()))?),
            };
            let geometry = body
                .geoms
                .clone()
                .map(|g| geometry(&geoms[g], &meshes, xml))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|r| fail(format!("body `{}`: {r}", body.name)))?;
            link_of[b] = Some(links.len());
            links.push(Link {
                name,
                body: b,
                parent,
                joint,
                inertial: (body.mass > 0.0).then(|| Inertial {
                    origin: Pose::new(body.ipos, body.iquat),
                    mass: body.mass,
                    diagonal: body.inertia,
                }),
                geometry,
            });
        }
        Ok(Self { links })
    }

    /// Each link's frame in its parent's with the joints at `qpos` (the
    /// simulation's positions), root excluded: those on a joint that moves
    /// (`moving`, for `/tf`) or those on a fixed joint (for `/tf_static`).
    pub fn link_frames<'a>(&'a self, qpos: &[f64], moving: bool) -> Vec<LinkFrame<'a>> {
        self.links
            .iter()
            .filter_map(|link| {
                let (parent, joint) = (link.parent?, link.joint.as_ref()?);
                (joint.qpos_adr.is_some() == moving).then(|| LinkFrame {
                    parent: &self.links[parent].name,
                    child: &link.name,
                    pose: joint.pose_at(qpos),
                })
            })
            .collect()
    }

    /// The moving joints' names, in link order.
    pub fn joint_names(&self) -> Vec<&str> {
        self.links
            .iter()
            .filter_map(|l| l.joint.as_ref())
            .filter(|j| j.qpos_adr.is_some())
            .map(|j| j.name.as_str())
            .collect()
    }
}

impl LinkJoint {
    /// The link in its parent with the joint at its position in `qpos`.
    pub fn pose_at(&self, qpos: &[f64]) -> Pose {
        let q = self.qpos_adr.map_or(0.0, |a| qpos[a]);
        let motion = match self.motion {
            Motion::Fixed => Pose::IDENTITY,
            Motion::Continuous | Motion::Revolute { .. } => Pose::turn(self.axis, q),
            Motion::Prismatic { .. } => Pose::shift(self.axis.map(|a| a * q)),
        };
        self.origin.then(&motion)
    }
}

/// What of the MuJoCo model this description cannot put in a URDF (or
/// could not read), named; [`Robot::from_model`] reports it as the model's
/// error.
#[derive(Debug, thiserror::Error)]
pub enum NoUrdfEquivalent {
    #[error("body `{body}` has {count} joints; a URDF link has one")]
    ManyJoints { body: String, count: usize },
    #[error("hinge `{joint}` turns about {anchor:?}, off its body's origin")]
    HingeOffOrigin { joint: String, anchor: [f64; 3] },
    #[error("joint `{joint}` is of MuJoCo type {kind} (free or ball), which URDF cannot express")]
    JointKind { joint: String, kind: i32 },
    #[error("mesh `{mesh}` has no file")]
    MeshWithoutFile { mesh: String },
    #[error("mesh `{mesh}`: {path}: {source}")]
    MeshFile {
        mesh: String,
        path: String,
        source: std::io::Error,
    },
    #[error("geom of MuJoCo type {kind} has no URDF shape")]
    GeomKind { kind: i32 },
}

/// The joint above `body` (link `name`): fixed without a MuJoCo joint.
fn link_joint(
    body: &BodyInfo,
    name: &str,
    joints: &[JointInfo],
) -> Result<LinkJoint, NoUrdfEquivalent> {
    let at_rest = Pose::new(body.pos, body.quat);
    if body.joints.is_empty() {
        return Ok(LinkJoint {
            name: fixed_joint_name(name),
            motion: Motion::Fixed,
            axis: [1.0, 0.0, 0.0],
            origin: at_rest,
            qpos_adr: None,
        });
    }
    if body.joints.len() > 1 {
        return Err(NoUrdfEquivalent::ManyJoints {
            body: body.name.clone(),
            count: body.joints.len(),
        });
    }
    let j = &joints[body.joints.start];
    let n = j.axis.iter().map(|a| a * a).sum::<f64>().sqrt();
    let axis = j.axis.map(|a| a / n);
    let (origin, motion) = match j.kind {
        // mjJNT_HINGE: the body turns about the axis through its origin.
        3 if j.anchor.iter().any(|a| a.abs() > 1e-12) => {
            return Err(NoUrdfEquivalent::HingeOffOrigin {
                joint: j.name.clone(),
                anchor: j.anchor,
            })
        }
        3 => (
            at_rest.then(&Pose::turn(axis, -j.qpos0)),
            if j.limited {
                Motion::Revolute {
                    lower: j.range[0],
                    upper: j.range[1],
                }
            } else {
                Motion::Continuous
            },
        ),
        // mjJNT_SLIDE.
        2 => (
            at_rest.then(&Pose::shift(axis.map(|a| -a * j.qpos0))),
            Motion::Prismatic {
                lower: j.range[0],
                upper: j.range[1],
            },
        ),
        kind => {
            return Err(NoUrdfEquivalent::JointKind {
                joint: j.name.clone(),
                kind,
            })
        }
    };
    Ok(LinkJoint {
        name: unprefixed(&j.name),
        motion,
        axis,
        origin,
        qpos_adr: Some(j.qpos_adr),
    })
}

/// MuJoCo's default geom colour: a geom showing it takes its material's.
const DEFAULT_RGBA: [f32; 4] = [0.5, 0.5, 0.5, 1.0];

/// A geom as URDF geometry in its body's frame; `xml`: the model file,
/// where a mesh path MuJoCo did not resolve is taken from.
fn geometry(g: &GeomInfo, meshes: &[MeshInfo], xml: &Path) -> Result<Geometry, NoUrdfEquivalent> {
    let geom_pose = Pose::new(g.pos, g.quat);
    let mut origin = geom_pose;
    let shape = match (g.kind, g.mesh) {
        (7, Some(m)) => {
            let mesh = &meshes[m];
            // The compiled geom sits at the mesh's inertial frame; the
            // file's frame is that frame undone.
            origin = geom_pose.then(&Pose::new(mesh.pos, mesh.quat).inverse());
            let named = mesh
                .file
                .as_deref()
                .ok_or_else(|| NoUrdfEquivalent::MeshWithoutFile {
                    mesh: mesh.name.clone(),
                })?;
            // MuJoCo keeps the path it opened (the model's folder and
            // meshdir included); made absolute for URIs.
            let path = Path::new(named);
            let path = if path.exists() {
                path.to_path_buf()
            } else {
                xml.parent().unwrap_or(Path::new(".")).join(path)
            };
            let file =
                std::fs::canonicalize(&path).map_err(|source| NoUrdfEquivalent::MeshFile {
                    mesh: mesh.name.clone(),
                    path: path.display().to_string(),
                    source,
                })?;
            Shape::Mesh {
                file,
                scale: mesh.scale,
            }
        }
        (6, _) => Shape::Box {
            size: [2.0 * g.size[0], 2.0 * g.size[1], 2.0 * g.size[2]],
        },
        (2, _) => Shape::Sphere { radius: g.size[0] },
        (5, _) => Shape::Cylinder {
            radius: g.size[0],
            length: 2.0 * g.size[1],
        },
        (kind, _) => return Err(NoUrdfEquivalent::GeomKind { kind }),
    };
    let rgba = match g.material_rgba {
        Some(mat) if g.rgba == DEFAULT_RGBA => mat,
        _ => g.rgba,
    };
    Ok(Geometry {
        origin,
        shape,
        rgba,
        collides: g.collides,
        mesh_id: g.mesh,
        geom_pose,
    })
}
