//! The robot description as URDF text: what `fetch_sim` publishes on
//! `/robot_description` and `pqm urdf` prints.

use super::pose::Pose;
use super::robot::{Geometry, Inertial, Link, LinkJoint, Motion, Robot, Shape};
use std::fmt::Write;
use std::path::Path;

/// The robot's name in the URDF.
pub const ROBOT_NAME: &str = "fetch";

/// Where the URDF's meshes are found: `file://` URIs of the files the
/// simulation loaded (rviz2 and robot_state_publisher's users on the same
/// machine), or `PREFIX<file name>` for another scheme
/// (`package://pkg/meshes/` once the meshes are copied into a ROS
/// package).
#[derive(Debug, Clone, PartialEq, Default)]
pub enum MeshUris {
    #[default]
    LocalFiles,
    Prefix(String),
}

impl Robot {
    /// The URDF of the robot, meshes named as `uris` says.
    pub fn urdf(&self, uris: &MeshUris) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "<?xml version=\"1.0\"?>");
        let _ = writeln!(
            out,
            "<!-- Generated from the MuJoCo model fetch_sim simulates (pqm urdf). -->"
        );
        let _ = writeln!(out, "<robot name=\"{ROBOT_NAME}\">");
        for link in &self.links {
            Self::write_link(&mut out, link, uris);
        }
        for link in &self.links {
            if let (Some(p), Some(j)) = (link.parent, &link.joint) {
                write_joint(&mut out, j, &self.links[p].name, &link.name);
            }
        }
        out.push_str("</robot>\n");
        out
    }

    fn mesh_uri(file: &Path, uris: &MeshUris) -> String {
        match uris {
            MeshUris::LocalFiles => format!("file://{}", file.display()),
            MeshUris::Prefix(p) => {
                let name = file.file_name().unwrap_or_default().to_string_lossy();
                format!("{p}{name}")
            }
        }
    }

    fn write_link(out: &mut String, link: &Link, uris: &MeshUris) {
        let _ = writeln!(out, "  <link name=\"{}\">", xml_escape(&link.name));
        if let Some(i) = &link.inertial {
            write_inertial(out, i);
        }
        for (k, g) in link.geometry.iter().enumerate() {
            let shape = Self::shape(&g.shape, uris);
            let [r, gr, b, a] = g.rgba;
            let _ = writeln!(out, "    <visual>");
            let _ = writeln!(out, "      {}", origin(&g.origin));
            let _ = writeln!(out, "      <geometry>{shape}</geometry>");
            let _ = writeln!(
                out,
                "      <material name=\"{}_{k}\"><color rgba=\"{r} {gr} {b} {a}\"/></material>",
                xml_escape(&link.name)
            );
            let _ = writeln!(out, "    </visual>");
            write_collision(out, g, &shape);
        }
        let _ = writeln!(out, "  </link>");
    }

    fn shape(shape: &Shape, uris: &MeshUris) -> String {
        match shape {
            Shape::Mesh { file, scale } => format!(
                "<mesh filename=\"{}\" scale=\"{}\"/>",
                xml_escape(&Self::mesh_uri(file, uris)),
                triple(*scale)
            ),
            Shape::Box { size } => format!("<box size=\"{}\"/>", triple(*size)),
            Shape::Sphere { radius } => format!("<sphere radius=\"{radius}\"/>"),
            Shape::Cylinder { radius, length } => {
                format!("<cylinder radius=\"{radius}\" length=\"{length}\"/>")
            }
        }
    }
}

fn write_collision(out: &mut String, g: &Geometry, shape: &str) {
    if g.collides {
        let _ = writeln!(out, "    <collision>");
        let _ = writeln!(out, "      {}", origin(&g.origin));
        let _ = writeln!(out, "      <geometry>{shape}</geometry>");
        let _ = writeln!(out, "    </collision>");
    }
}

fn write_inertial(out: &mut String, i: &Inertial) {
    let [ixx, iyy, izz] = i.diagonal;
    let _ = writeln!(out, "    <inertial>");
    let _ = writeln!(out, "      {}", origin(&i.origin));
    let _ = writeln!(out, "      <mass value=\"{}\"/>", i.mass);
    let _ = writeln!(
        out,
        "      <inertia ixx=\"{ixx}\" ixy=\"0\" ixz=\"0\" iyy=\"{iyy}\" iyz=\"0\" izz=\"{izz}\"/>"
    );
    let _ = writeln!(out, "    </inertial>");
}

fn write_joint(out: &mut String, j: &LinkJoint, parent: &str, child: &str) {
    let kind = match j.motion {
        Motion::Fixed => "fixed",
        Motion::Continuous => "continuous",
        Motion::Revolute { .. } => "revolute",
        Motion::Prismatic { .. } => "prismatic",
    };
    let _ = writeln!(
        out,
        "  <joint name=\"{}\" type=\"{kind}\">",
        xml_escape(&j.name)
    );
    let _ = writeln!(out, "    <parent link=\"{}\"/>", xml_escape(parent));
    let _ = writeln!(out, "    <child link=\"{}\"/>", xml_escape(child));
    let _ = writeln!(out, "    {}", origin(&j.origin));
    if j.motion != Motion::Fixed {
        let _ = writeln!(out, "    <axis xyz=\"{}\"/>", triple(j.axis));
    }
    if let Motion::Revolute { lower, upper } | Motion::Prismatic { lower, upper } = j.motion {
        // The model has no effort or velocity limits (the arm follows a
        // mocap weld); URDF requires both attributes: 0 reads "not given".
        let _ = writeln!(
            out,
            "    <limit lower=\"{lower}\" upper=\"{upper}\" effort=\"0\" velocity=\"0\"/>"
        );
    }
    let _ = writeln!(out, "  </joint>");
}

fn origin(p: &Pose) -> String {
    format!(
        "<origin xyz=\"{}\" rpy=\"{}\"/>",
        triple(p.translation),
        triple(p.rpy())
    )
}

/// Three numbers, rounding error (below 1e-12) written as 0.
fn triple(v: [f64; 3]) -> String {
    let [x, y, z] = v.map(|x| if x.abs() < 1e-12 { 0.0 } else { x });
    format!("{x} {y} {z}")
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}
