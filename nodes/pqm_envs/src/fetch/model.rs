//! The four Fetch environment models (`FetchModel`): their names
//! (environment and goal space), sizes,
//! goal coordinates, state layout and gymnasium-robotics parameters, and
//! where the MJCF assets are.

use super::*;

/// Which Fetch environment: the MJCF scene, its state layout and its own
/// goal space (a model of the world, not a goal space: see [`GoalSpace`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FetchModel {
    Reach,
    Push,
    Slide,
    PickAndPlace,
}

impl FetchModel {
    /// Environment names accepted on command lines.
    pub const NAMES: [&'static str; 4] = [
        "fetch-reach",
        "fetch-push",
        "fetch-slide",
        "fetch-pick-and-place",
    ];

    /// Parses `fetch-reach`, `fetch-push`, `fetch-slide`, `fetch-pick-and-place`.
    pub fn parse(name: &str) -> Result<Self, EnvError> {
        match name {
            "fetch-reach" => Ok(Self::Reach),
            "fetch-push" => Ok(Self::Push),
            "fetch-slide" => Ok(Self::Slide),
            "fetch-pick-and-place" => Ok(Self::PickAndPlace),
            _ => Err(EnvError::UnknownEnv {
                name: name.into(),
                valid: Self::NAMES.join(", "),
            }),
        }
    }

    /// Every task, in the order of [`Self::NAMES`] and [`GoalSpace::BUILTIN`].
    pub const ALL: [Self; 4] = [Self::Reach, Self::Push, Self::Slide, Self::PickAndPlace];

    /// The task of a goal-space name (`pick_and_place` ->
    /// [`Self::PickAndPlace`], whose environment is `fetch-pick-and-place`).
    pub fn of_space(name: &str) -> Result<Self, EnvError> {
        GoalSpace::BUILTIN
            .iter()
            .position(|t| *t == name)
            .map(|k| Self::ALL[k])
            .ok_or_else(|| EnvError::UnknownEnv {
                name: name.into(),
                valid: GoalSpace::BUILTIN.join(", "),
            })
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Reach => Self::NAMES[0],
            Self::Push => Self::NAMES[1],
            Self::Slide => Self::NAMES[2],
            Self::PickAndPlace => Self::NAMES[3],
        }
    }

    pub(super) fn params(self) -> Params {
        let arm = |x: f64| {
            vec![
                ("robot0:slide0", vec![x]),
                ("robot0:slide1", vec![0.48]),
                ("robot0:slide2", vec![0.0]),
            ]
        };
        let with_object = |x: f64, obj: [f64; 3]| {
            let mut q = arm(x);
            q.push((
                "object0:joint",
                vec![obj[0], obj[1], obj[2], 1.0, 0.0, 0.0, 0.0],
            ));
            q
        };
        match self {
            Self::Reach => Params {
                xml: "reach.xml",
                has_object: false,
                block_gripper: true,
                gripper_extra_height: 0.2,
                obj_range: 0.15,
                initial_qpos: arm(0.4049),
            },
            Self::Push => Params {
                xml: "push.xml",
                has_object: true,
                block_gripper: true,
                gripper_extra_height: 0.0,
                obj_range: 0.15,
                initial_qpos: with_object(0.405, [1.25, 0.53, 0.4]),
            },
            Self::Slide => Params {
                xml: "slide.xml",
                has_object: true,
                block_gripper: true,
                gripper_extra_height: -0.02,
                obj_range: 0.1,
                initial_qpos: with_object(0.05, [1.7, 1.1, 0.41]),
            },
            Self::PickAndPlace => Params {
                xml: "pick_and_place.xml",
                has_object: true,
                block_gripper: false,
                gripper_extra_height: 0.2,
                obj_range: 0.15,
                initial_qpos: with_object(0.405, [1.25, 0.53, 0.4]),
            },
        }
    }

    /// The task's MJCF file in the asset folder's `fetch/`.
    pub fn model_file(self) -> &'static str {
        self.params().xml
    }

    /// Observation size: 25, or 10 for Reach.
    pub fn obs_dim(self) -> usize {
        if self == Self::Reach {
            10
        } else {
            25
        }
    }

    /// The observation's relative object position, `obs[6..9]` =
    /// `obs[3..6] - obs[0..3]` (none in Reach's 10 coordinates), whose
    /// violation the PQM's validity term measures in centimetres.
    pub fn state_differences(self) -> Vec<crate::StateDifference> {
        if self.obs_dim() == 10 {
            return Vec::new();
        }
        vec![crate::StateDifference {
            at: 6,
            minuend: 3,
            subtrahend: 0,
            len: 3,
            per_unit: 100.0,
        }]
    }

    /// The observation coordinates a goal constrains: the object position
    /// `obs[3..6]`, or the gripper position `obs[0..3]` for Reach.
    pub fn goal_indices(self) -> Vec<usize> {
        self.goal_space().obs_indices()
    }

    /// The task's name as a goal space on the arm (`reach`, `push`,
    /// `slide`, `pick_and_place`): what multi-task checkpoints and goals call it.
    pub fn space_name(self) -> &'static str {
        GoalSpace::BUILTIN[self as usize]
    }

    /// The built-in goal space of the task (gymnasium-robotics' sampling).
    pub fn goal_space(self) -> GoalSpace {
        GoalSpace::builtin(self.space_name()).expect("a built-in goal space per task")
    }
}

pub(super) struct Params {
    pub(super) xml: &'static str,
    pub(super) has_object: bool,
    pub(super) block_gripper: bool,
    pub(super) gripper_extra_height: f64,
    pub(super) obj_range: f64,
    pub(super) initial_qpos: Vec<(&'static str, Vec<f64>)>,
}

/// Environment variable naming the asset folder (holding `fetch/`).
pub const ASSETS_ENV: &str = "PQM_FETCH_ASSETS";

/// Finds the asset folder: `explicit`, else `$PQM_FETCH_ASSETS`, else the
/// project-local `.deps/assets` (made by `scripts/setup.sh`), looked up
/// from the current directory and from the source tree.
pub fn find_assets(explicit: Option<&Path>) -> Result<PathBuf, EnvError> {
    let mut tried = Vec::new();
    let candidates: Vec<PathBuf> = if let Some(p) = explicit {
        vec![p.to_path_buf()]
    } else if let Some(p) = std::env::var_os(ASSETS_ENV) {
        vec![PathBuf::from(p)]
    } else {
        vec![
            PathBuf::from(".deps/assets"),
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.deps/assets"),
        ]
    };
    for c in candidates {
        if c.join("fetch").join("push.xml").is_file() {
            return Ok(c);
        }
        tried.push(c.display().to_string());
    }
    Err(EnvError::MissingAssets {
        tried: tried.join(", "),
    })
}
