//! Rigid transforms for the robot description: a translation and a unit
//! quaternion in MuJoCo's `[w, x, y, z]` order, composed as MuJoCo's
//! kinematics compose a body in its parent.

/// `child` placed in `parent`: a point `p` of the child frame is at
/// `translation + rotation * p` in the parent's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub translation: [f64; 3],
    /// Unit quaternion `[w, x, y, z]`.
    pub rotation: [f64; 4],
}

impl Pose {
    /// No motion.
    pub const IDENTITY: Self = Self {
        translation: [0.0; 3],
        rotation: [1.0, 0.0, 0.0, 0.0],
    };

    pub fn new(translation: [f64; 3], rotation: [f64; 4]) -> Self {
        Self {
            translation,
            rotation,
        }
    }

    /// A pure translation.
    pub fn shift(translation: [f64; 3]) -> Self {
        Self::new(translation, Self::IDENTITY.rotation)
    }

    /// A rotation of `angle` radians about the unit `axis`.
    pub fn turn(axis: [f64; 3], angle: f64) -> Self {
        let (s, c) = (0.5 * angle).sin_cos();
        Self::new([0.0; 3], [c, s * axis[0], s * axis[1], s * axis[2]])
    }

    /// `self` then `inner`: the pose of a frame placed by `inner` in the
    /// frame that `self` places.
    pub fn then(&self, inner: &Pose) -> Pose {
        let moved = rotate(self.rotation, inner.translation);
        Pose {
            translation: std::array::from_fn(|k| self.translation[k] + moved[k]),
            rotation: normalised(multiply(self.rotation, inner.rotation)),
        }
    }

    /// The parent seen from the child.
    pub fn inverse(&self) -> Pose {
        let [w, x, y, z] = self.rotation;
        let back = [w, -x, -y, -z];
        let t = rotate(back, self.translation);
        Pose::new([-t[0], -t[1], -t[2]], back)
    }

    /// Where the point `p` of the child frame lies in the parent's.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = rotate(self.rotation, p);
        std::array::from_fn(|k| self.translation[k] + r[k])
    }

    /// The rotation as URDF's fixed-axis roll, pitch, yaw (radians):
    /// `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    pub fn rpy(&self) -> [f64; 3] {
        let [w, x, y, z] = self.rotation;
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        [roll, pitch, yaw]
    }

    /// The rotation in tf2's `[x, y, z, w]` order.
    pub fn xyzw(&self) -> [f64; 4] {
        let [w, x, y, z] = self.rotation;
        [x, y, z, w]
    }
}

fn multiply(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [aw, ax, ay, az] = a;
    let [bw, bx, by, bz] = b;
    [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]
}

fn normalised(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| v / n)
}

fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let p = multiply(
        multiply(q, [0.0, v[0], v[1], v[2]]),
        [q[0], -q[1], -q[2], -q[3]],
    );
    [p[1], p[2], p[3]]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn composition_inverse_and_angles_agree() {
        let quarter_z = Pose::turn([0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2);
        assert!(close(quarter_z.apply([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]));
        let a = Pose::shift([1.0, 2.0, 3.0]).then(&quarter_z);
        let b = Pose::new([0.1, -0.2, 0.3], Pose::turn([0.6, 0.0, 0.8], 0.7).rotation);
        let ab = a.then(&b);
        let p = [0.3, -1.1, 2.5];
        assert!(close(ab.apply(p), a.apply(b.apply(p))));
        assert!(close(ab.inverse().apply(ab.apply(p)), p));
        let rpy = Pose::turn([1.0, 0.0, 0.0], 0.3).then(&Pose::IDENTITY).rpy();
        assert!(close(rpy, [0.3, 0.0, 0.0]));
        // R = Rz(yaw) Ry(pitch) Rx(roll) rebuilt from the angles.
        let [r, pi, y] = b.rpy();
        let rebuilt = Pose::turn([0.0, 0.0, 1.0], y)
            .then(&Pose::turn([0.0, 1.0, 0.0], pi))
            .then(&Pose::turn([1.0, 0.0, 0.0], r));
        assert!(close(
            rebuilt.apply(p),
            Pose::new([0.0; 3], b.rotation).apply(p)
        ));
    }
}
