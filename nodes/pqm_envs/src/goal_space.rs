//! Goal spaces: what a Fetch task asks of the arm, as data.
//!
//! A task is a goal space on one simulated arm: the observation coordinates
//! its goals constrain (gripper or object position, or some of their axes),
//! where its goals are drawn, and how close counts as reached. The four
//! gymnasium-robotics tasks are built-in goal spaces ([`GoalSpace::builtin`]);
//! others (`lift`, `carry`, ...) come from configuration
//! ([`GoalSpace::validate`] names the field that is wrong).
//!
//! Every goal is drawn as gymnasium-robotics draws it: a point around the
//! arm's initial gripper position (three uniform draws), its height then set
//! by the region (kept, the table's, or lifted above the table), and the
//! goal is that point's value on each of the task's coordinates.

use crate::EnvError;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One goal coordinate: a position axis of the gripper or of the object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Coordinate {
    GripperX,
    GripperY,
    GripperZ,
    ObjectX,
    ObjectY,
    ObjectZ,
}

impl Coordinate {
    /// Every coordinate, in observation order.
    pub const ALL: [Coordinate; 6] = [
        Self::GripperX,
        Self::GripperY,
        Self::GripperZ,
        Self::ObjectX,
        Self::ObjectY,
        Self::ObjectZ,
    ];

    /// The configuration name (`gripper_x`, ..., `object_z`).
    pub fn name(self) -> &'static str {
        match self {
            Self::GripperX => "gripper_x",
            Self::GripperY => "gripper_y",
            Self::GripperZ => "gripper_z",
            Self::ObjectX => "object_x",
            Self::ObjectY => "object_y",
            Self::ObjectZ => "object_z",
        }
    }

    /// Parses a configuration name; the error lists the valid ones.
    pub fn parse(name: &str) -> Result<Self, EnvError> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == name)
            .ok_or_else(|| EnvError::InvalidParameter {
                name: "coordinates",
                value: format!("`{name}`"),
                expected: format!("one of {}", Self::ALL.map(Coordinate::name).join(", ")),
            })
    }

    /// The observation index (gripper `obs[0..3]`, object `obs[3..6]`).
    pub fn obs_index(self) -> usize {
        self as usize
    }

    /// The axis (0 x, 1 y, 2 z) of the goal point it takes its value from.
    pub fn axis(self) -> usize {
        self as usize % 3
    }

    /// Whether it is an object coordinate (a model without an object has none).
    pub fn is_object(self) -> bool {
        self as usize >= 3
    }
}

/// How a goal's height is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalHeight {
    /// The point's own height (around the initial gripper: Reach).
    Free,
    /// The object's resting height on the table (Push, Slide), lifted
    /// above it by `U(0, max_lift)` for a share `lifted_share` of the goals
    /// (PickAndPlace: half of them, up to 0.45 m).
    Table,
}

/// Where a task's goals are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalRegion {
    /// Half-width (m) of the uniform box around the arm's initial gripper
    /// position from which the goal point is drawn, per axis alike
    /// (gymnasium's `target_range`: 0.15, Slide 0.3).
    pub half_width: f64,
    /// Offset (m) of the box's centre from the initial gripper position
    /// (gymnasium's `target_offset`: Slide `[0.4, 0, 0]`).
    #[serde(default)]
    pub offset: [f64; 3],
    /// How the height is drawn.
    pub height: GoalHeight,
    /// With `height: table`, the share of goals lifted above the table.
    #[serde(default)]
    pub lifted_share: f64,
    /// With `height: table`, the highest lift (m): goals are lifted by
    /// `U(0, max_lift)`.
    #[serde(default = "default_max_lift")]
    pub max_lift: f64,
}

fn default_max_lift() -> f64 {
    0.45
}

/// gymnasium-robotics' `distance_threshold`.
pub const DEFAULT_TOLERANCE: f64 = 0.05;

fn default_tolerance() -> f64 {
    DEFAULT_TOLERANCE
}

/// A task as a goal space on the arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalSpace {
    /// The task's name (`reach`, `push`, `lift`, ...): what goals and
    /// checkpoints call it.
    pub name: String,
    /// The coordinates its goals constrain, in goal order.
    pub coordinates: Vec<Coordinate>,
    /// Where its goals are drawn.
    pub region: GoalRegion,
    /// Reached when the Euclidean distance over the coordinates is below
    /// this (m).
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
}

const GRIPPER: [Coordinate; 3] = [
    Coordinate::GripperX,
    Coordinate::GripperY,
    Coordinate::GripperZ,
];
const OBJECT: [Coordinate; 3] = [
    Coordinate::ObjectX,
    Coordinate::ObjectY,
    Coordinate::ObjectZ,
];

impl GoalSpace {
    /// Names of the built-in goal spaces (the gymnasium-robotics tasks).
    pub const BUILTIN: [&'static str; 4] = ["reach", "push", "slide", "pick_and_place"];

    /// A built-in goal space by name, as gymnasium-robotics samples its
    /// goals; `None` for another name.
    pub fn builtin(name: &str) -> Option<Self> {
        let table = |half_width, offset, lifted_share| GoalRegion {
            half_width,
            offset,
            height: GoalHeight::Table,
            lifted_share,
            max_lift: default_max_lift(),
        };
        let (coordinates, region) = match name {
            "reach" => (
                GRIPPER,
                GoalRegion {
                    half_width: 0.15,
                    offset: [0.0; 3],
                    height: GoalHeight::Free,
                    lifted_share: 0.0,
                    max_lift: default_max_lift(),
                },
            ),
            "push" => (OBJECT, table(0.15, [0.0; 3], 0.0)),
            "slide" => (OBJECT, table(0.3, [0.4, 0.0, 0.0], 0.0)),
            "pick_and_place" => (OBJECT, table(0.15, [0.0; 3], 0.5)),
            _ => return None,
        };
        Some(Self {
            name: name.into(),
            coordinates: coordinates.to_vec(),
            region,
            tolerance: DEFAULT_TOLERANCE,
        })
    }

    /// The observation indices of its coordinates, in goal order.
    pub fn obs_indices(&self) -> Vec<usize> {
        self.coordinates.iter().map(|c| c.obs_index()).collect()
    }

    /// Checks the definition for a model with (`has_object`) or without an
    /// object; the error names the task and the field.
    pub fn validate(&self, has_object: bool) -> Result<(), EnvError> {
        let bad = |name: &'static str, value: String, expected: &str| {
            Err(EnvError::InvalidParameter {
                name,
                value: format!("{value} (task `{}`)", self.name),
                expected: expected.into(),
            })
        };
        if self.name.is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            return bad(
                "name",
                format!("`{}`", self.name),
                "a non-empty name of letters, digits and `_`",
            );
        }
        if self.coordinates.is_empty() {
            return bad("coordinates", "[]".into(), "at least one coordinate");
        }
        for (i, c) in self.coordinates.iter().enumerate() {
            if self.coordinates[..i].contains(c) {
                return bad("coordinates", c.name().into(), "each coordinate once");
            }
            if c.is_object() && !has_object {
                return bad(
                    "coordinates",
                    c.name().into(),
                    "a gripper coordinate: this model has no object",
                );
            }
        }
        if !(self.tolerance > 0.0 && self.tolerance.is_finite()) {
            return bad(
                "tolerance",
                self.tolerance.to_string(),
                "a finite distance > 0 (m)",
            );
        }
        let r = &self.region;
        if !(r.half_width > 0.0 && r.half_width.is_finite()) {
            return bad(
                "region.half_width",
                r.half_width.to_string(),
                "a finite distance > 0 (m)",
            );
        }
        if r.offset.iter().any(|x| !x.is_finite()) {
            return bad(
                "region.offset",
                format!("{:?}", r.offset),
                "three finite numbers (m)",
            );
        }
        if !(0.0..=1.0).contains(&r.lifted_share) {
            return bad(
                "region.lifted_share",
                r.lifted_share.to_string(),
                "a share in 0.0..=1.0",
            );
        }
        if !(r.max_lift > 0.0 && r.max_lift.is_finite()) {
            return bad(
                "region.max_lift",
                r.max_lift.to_string(),
                "a finite height > 0 (m)",
            );
        }
        if r.height == GoalHeight::Table && !has_object {
            return bad(
                "region.height",
                "table".into(),
                "`free`: this model has no object on the table",
            );
        }
        Ok(())
    }

    /// Draws a goal point (x, y, z) around `initial_gripper`, with the
    /// object's resting height `table_height`, consuming the RNG as
    /// gymnasium-robotics' `_sample_goal` does.
    pub fn sample_point(
        &self,
        initial_gripper: [f64; 3],
        table_height: f64,
        rng: &mut ChaCha8Rng,
    ) -> [f64; 3] {
        let r = &self.region;
        let mut p = [0.0; 3];
        for (i, pi) in p.iter_mut().enumerate() {
            *pi = initial_gripper[i] + rng.random_range(-r.half_width..r.half_width);
        }
        if r.height == GoalHeight::Table {
            for (pi, off) in p.iter_mut().zip(r.offset) {
                *pi += off;
            }
            p[2] = table_height;
            if r.lifted_share > 0.0 && rng.random_bool(r.lifted_share) {
                p[2] += rng.random_range(0.0..r.max_lift);
            }
        } else {
            for (pi, off) in p.iter_mut().zip(r.offset) {
                *pi += off;
            }
        }
        p
    }

    /// The goal a point stands for: its value on each coordinate.
    pub fn goal_of(&self, point: [f64; 3]) -> Vec<f64> {
        self.coordinates.iter().map(|c| point[c.axis()]).collect()
    }

    /// A goal point standing for `goal` (the values of this space's
    /// coordinates): `base` with each coordinate's axis set to its value
    /// (the first value where two coordinates share an axis). What a goal
    /// received as values becomes in the simulation (where it is drawn).
    pub fn point_of(&self, goal: &[f64], base: [f64; 3]) -> [f64; 3] {
        let mut p = base;
        let mut set = [false; 3];
        for (c, &v) in self.coordinates.iter().zip(goal) {
            if !set[c.axis()] {
                p[c.axis()] = v;
                set[c.axis()] = true;
            }
        }
        p
    }

    /// The achieved goal of an observation.
    pub fn achieved(&self, obs: &[f64]) -> Vec<f64> {
        self.coordinates
            .iter()
            .map(|c| obs[c.obs_index()])
            .collect()
    }
}

/// Reads a list of goal spaces (YAML: a list of [`GoalSpace`]) and checks
/// each, and that names differ; a built-in name may be used only for the
/// built-in definition's own name (it is then redefined).
pub fn parse_goal_spaces(yaml: &str, has_object: bool) -> Result<Vec<GoalSpace>, EnvError> {
    let spaces: Vec<GoalSpace> =
        serde_norway::from_str(yaml).map_err(|e| EnvError::InvalidParameter {
            name: "tasks",
            value: "the task definitions".into(),
            expected: format!("a YAML list of tasks (name, coordinates, region, tolerance): {e}"),
        })?;
    check_goal_spaces(&spaces, has_object)?;
    Ok(spaces)
}

/// The goal spaces `names` name: those `defined` (a task file's), else the
/// built-in ones; the error names an unknown task and lists the known.
pub fn resolve(names: &[String], defined: &[GoalSpace]) -> Result<Vec<GoalSpace>, EnvError> {
    names
        .iter()
        .map(|name| {
            defined
                .iter()
                .find(|s| &s.name == name)
                .cloned()
                .or_else(|| GoalSpace::builtin(name))
                .ok_or_else(|| {
                    let known: Vec<&str> = GoalSpace::BUILTIN
                        .iter()
                        .copied()
                        .chain(defined.iter().map(|s| s.name.as_str()))
                        .collect();
                    EnvError::UnknownGoalSpace {
                        name: name.clone(),
                        valid: known.join(", "),
                    }
                })
        })
        .collect()
}

/// Checks a list of goal spaces: each valid, at least one, names distinct.
pub fn check_goal_spaces(spaces: &[GoalSpace], has_object: bool) -> Result<(), EnvError> {
    if spaces.is_empty() {
        return Err(EnvError::InvalidParameter {
            name: "tasks",
            value: "[]".into(),
            expected: "at least one task".into(),
        });
    }
    for (i, s) in spaces.iter().enumerate() {
        s.validate(has_object)?;
        if spaces[..i].iter().any(|o| o.name == s.name) {
            return Err(EnvError::InvalidParameter {
                name: "name",
                value: format!("`{}`", s.name),
                expected: "task names that differ (this one is defined twice)".into(),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn builtins_constrain_the_gymnasium_coordinates() {
        assert_eq!(
            GoalSpace::builtin("reach").unwrap().obs_indices(),
            [0, 1, 2]
        );
        for t in ["push", "slide", "pick_and_place"] {
            assert_eq!(GoalSpace::builtin(t).unwrap().obs_indices(), [3, 4, 5]);
        }
        assert!(GoalSpace::builtin("lift").is_none());
        for t in GoalSpace::BUILTIN {
            GoalSpace::builtin(t).unwrap().validate(true).unwrap();
        }
    }

    #[test]
    fn goals_follow_their_region() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let g0 = [1.34, 0.75, 0.53];
        let pnp = GoalSpace::builtin("pick_and_place").unwrap();
        let push = GoalSpace::builtin("push").unwrap();
        let reach = GoalSpace::builtin("reach").unwrap();
        let (mut lifted, n) = (0, 400);
        for _ in 0..n {
            let p = pnp.sample_point(g0, 0.42, &mut rng);
            assert!((p[0] - g0[0]).abs() < 0.15 && (p[1] - g0[1]).abs() < 0.15);
            assert!((0.42..0.42 + 0.45).contains(&p[2]));
            lifted += usize::from(p[2] > 0.42);
            assert_eq!(push.sample_point(g0, 0.42, &mut rng)[2], 0.42);
            assert!((reach.sample_point(g0, 0.42, &mut rng)[2] - g0[2]).abs() < 0.15);
        }
        assert!((150..250).contains(&lifted), "{lifted} of {n} lifted");
    }

    #[test]
    fn a_task_from_configuration_reads_and_projects_its_coordinates() {
        let yaml = "- name: lift\n  coordinates: [object_z]\n  region: {half_width: 0.15, height: table, lifted_share: 1.0, max_lift: 0.3}\n  tolerance: 0.03\n";
        let spaces = parse_goal_spaces(yaml, true).unwrap();
        assert_eq!(spaces[0].obs_indices(), [5]);
        assert_eq!(spaces[0].goal_of([1.0, 2.0, 3.0]), [3.0]);
        assert_eq!(spaces[0].point_of(&[0.7], [1.0, 2.0, 3.0]), [1.0, 2.0, 0.7]);
        assert_eq!(spaces[0].tolerance, 0.03);
        let obs: Vec<f64> = (0..25).map(f64::from).collect();
        assert_eq!(spaces[0].achieved(&obs), [5.0]);
    }

    #[test]
    fn bad_task_definitions_name_the_field() {
        let cases = [
            ("- name: a\n  coordinates: [object_w]\n  region: {half_width: 0.1, height: free}\n", "object_w"),
            ("- name: a\n  coordinates: []\n  region: {half_width: 0.1, height: free}\n", "`coordinates`"),
            ("- name: a\n  coordinates: [gripper_x]\n  region: {half_width: 0.1, height: free}\n  tolerance: 0\n", "`tolerance`"),
            ("- name: a\n  coordinates: [gripper_x]\n  region: {half_width: 0.1, height: free}\n  tolerance: -1\n", "`tolerance`"),
            ("- name: a\n  coordinates: [gripper_x, gripper_x]\n  region: {half_width: 0.1, height: free}\n", "`coordinates`"),
            ("- name: a\n  coordinates: [gripper_x]\n  region: {half_width: 0, height: free}\n", "`region.half_width`"),
            ("- name: a\n  coordinates: [gripper_x]\n  region: {half_width: 0.1, height: table, lifted_share: 2}\n", "`region.lifted_share`"),
            ("- name: a\n  coordinates: [gripper_x]\n  region: {half_width: 0.1, height: free}\n- name: a\n  coordinates: [object_x]\n  region: {half_width: 0.1, height: free}\n", "defined twice"),
            ("[]", "at least one task"),
            ("- name: a b\n  coordinates: [gripper_x]\n  region: {half_width: 0.1, height: free}\n", "`name`"),
        ];
        for (yaml, expected) in cases {
            let e = parse_goal_spaces(yaml, true).unwrap_err().to_string();
            assert!(e.contains(expected), "{yaml}: {e}");
        }
        let e = parse_goal_spaces(
            "- name: a\n  coordinates: [object_x]\n  region: {half_width: 0.1, height: free}\n",
            false,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("no object") && e.contains("task `a`"), "{e}");
    }
}
