//! The learner settings users change, each declared once here — name,
//! meaning, range, where it lives in the run's configuration — and taken
//! from there by `pqm train` (a `--name` flag each, its help and default
//! from here) and by trainer_node (a parameter each, its description,
//! range and default from here), as r2r's `RosParams` or ros2_control's
//! generate_parameter_library declare a parameter once.

use super::ContinuousTrainConfig;
use crate::{CoreError, Result};

/// Whether a knob holds a count or a real number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KnobKind {
    Integer,
    Real,
}

/// One learner setting.
#[derive(Debug, Clone, Copy)]
pub struct Knob {
    /// Its name: the configuration's field, trainer_node's parameter, and
    /// (with `-` for `_`) `pqm train`'s flag.
    pub name: &'static str,
    /// What it means, as `--help` and the parameter's description say it.
    pub doc: &'static str,
    pub kind: KnobKind,
    /// The allowed values, both ends included.
    pub min: f64,
    pub max: f64,
    /// A trainer_node learning a new task on a run keeps the run's value
    /// (what its data means: the replay's sampling) instead of its own
    /// parameter's.
    pub new_task_keeps_run: bool,
    get: fn(&ContinuousTrainConfig) -> f64,
    set: fn(&mut ContinuousTrainConfig, f64),
}

/// Every learner setting, in `--help` order.
pub static KNOBS: [Knob; 7] = [
    Knob {
        name: "batch_size",
        doc: "Minibatch size of each optimisation step",
        kind: KnobKind::Integer,
        min: 1.0,
        max: 65_536.0,
        new_task_keeps_run: false,
        get: |c| c.pqm.batch_size as f64,
        set: |c, v| {
            c.pqm.batch_size = v as usize;
            c.ddpg.batch_size = v as usize;
        },
    },
    Knob {
        name: "buffer_size",
        doc: "Replay capacity in transitions (per task)",
        kind: KnobKind::Integer,
        min: 1_000.0,
        max: 100_000_000.0,
        new_task_keeps_run: false,
        get: |c| c.buffer_size as f64,
        set: |c, v| c.buffer_size = v as usize,
    },
    Knob {
        name: "replay_k",
        doc: "HER relabelling ratio: k of every k + 1 sampled transitions take a later state of their episode as goal",
        kind: KnobKind::Real,
        min: 0.0,
        max: 64.0,
        new_task_keeps_run: true,
        get: |c| c.replay_k,
        set: |c, v| c.replay_k = v,
    },
    Knob {
        name: "moved_share",
        doc: "Share of the sampled transitions drawn from episodes whose object moved more than moved_min_motion (0 samples uniformly as the paper does; ours, for Push, docs/RESULTS.md)",
        kind: KnobKind::Real,
        min: 0.0,
        max: 1.0,
        new_task_keeps_run: true,
        get: |c| c.moved_share,
        set: |c, v| c.moved_share = v,
    },
    Knob {
        name: "moved_min_motion",
        doc: "How far (metres) an episode's object must get from its start to count as moved for moved_share",
        kind: KnobKind::Real,
        min: 0.0,
        max: 10.0,
        new_task_keeps_run: true,
        get: |c| f64::from(c.moved_min_motion),
        set: |c, v| c.moved_min_motion = v as f32,
    },
    Knob {
        name: "aimer_anchor_weight",
        doc: "PQM: weight of the aimer's anchor on the data, w |h - s_k|^2 toward the state each relabelled goal came from, so its targets stay near states the metric was trained on (0 turns it off, the paper's loss; a new task on a frozen metric: docs/RESULTS.md)",
        kind: KnobKind::Real,
        min: 0.0,
        max: 1000.0,
        new_task_keeps_run: false,
        get: |c| f64::from(c.pqm.aimer_anchor_weight),
        set: |c, v| c.pqm.aimer_anchor_weight = v as f32,
    },
    Knob {
        name: "new_task_critic_lr",
        doc: "PQM, a new task on a frozen metric: Adam rate at which the critic alone keeps learning from the new task's data, so the new aimer cannot exploit a critic that never sees its targets (0 freezes it too; the actor stays frozen either way)",
        kind: KnobKind::Real,
        min: 0.0,
        max: 1.0,
        new_task_keeps_run: false,
        get: |c| c.pqm.new_task_critic_lr,
        set: |c, v| c.pqm.new_task_critic_lr = v,
    },
];

impl Knob {
    /// Its value in `config`.
    pub fn get(&self, config: &ContinuousTrainConfig) -> f64 {
        (self.get)(config)
    }

    /// Its value in the Fetch preset ([`ContinuousTrainConfig::fetch`]),
    /// as written there: an `f32` field's 0.05, not its widened
    /// 0.05000000074505806 (every real knob's preset value is an `f32`'s or
    /// an `f64`'s that an `f32` holds exactly, so the shortest `f32`
    /// spelling is the one written).
    pub fn default_value(&self) -> f64 {
        let v = self.get(&ContinuousTrainConfig::fetch_defaults());
        match self.kind {
            KnobKind::Integer => v,
            KnobKind::Real => (v as f32).to_string().parse().unwrap_or(v),
        }
    }

    /// Its preset value as `--help` shows it.
    pub fn default_text(&self) -> String {
        self.default_value().to_string()
    }

    /// Refuses a value out of range, or not whole for a count, naming the
    /// knob and its range.
    pub fn check(&self, value: f64) -> Result<()> {
        let whole = self.kind == KnobKind::Real || value.fract() == 0.0;
        if !(self.min..=self.max).contains(&value) || !whole {
            return Err(CoreError::Config(format!(
                "`{}` = {value} is out of range: allowed {}",
                self.name,
                self.range_text()
            )));
        }
        Ok(())
    }

    /// Sets it in `config`, checked ([`Self::check`]).
    pub fn set(&self, config: &mut ContinuousTrainConfig, value: f64) -> Result<()> {
        self.check(value)?;
        (self.set)(config, value);
        Ok(())
    }

    /// `1..=65536` (a count) or `0..=1` (a real number).
    pub fn range_text(&self) -> String {
        match self.kind {
            KnobKind::Integer => format!("a whole number in {}..={}", self.min, self.max),
            KnobKind::Real => format!("{}..={}", self.min, self.max),
        }
    }

    /// Parses a value as the command line gives it, checked
    /// ([`Self::check`]).
    pub fn parse(&self, text: &str) -> std::result::Result<f64, String> {
        let value: f64 = text
            .trim()
            .parse()
            .map_err(|_| format!("`{text}` is not a number"))?;
        self.check(value).map_err(|e| e.to_string())?;
        Ok(value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::ContinuousAlgo;

    #[test]
    fn every_knob_reads_back_what_it_sets_and_refuses_out_of_range() {
        let preset = ContinuousTrainConfig::fetch("fetch-push", ContinuousAlgo::Pqm, 1, 1);
        for knob in KNOBS {
            let mut c = preset.clone();
            // The default as written sets the preset's very value.
            knob.set(&mut c, knob.default_value()).unwrap();
            assert_eq!(c, preset, "{}", knob.name);
            assert_eq!(knob.default_text().parse(), Ok(knob.default_value()));
            let value = if knob.kind == KnobKind::Integer {
                knob.min + 1.0
            } else {
                (knob.min + knob.max) / 4.0
            };
            knob.set(&mut c, value).unwrap();
            assert!((knob.get(&c) - value).abs() < 1e-6, "{}", knob.name);
            assert_ne!(c, preset, "{} changed nothing", knob.name);
            let err = knob.set(&mut c, knob.max + 1.0).unwrap_err().to_string();
            assert!(err.contains(&format!("`{}`", knob.name)), "{err}");
            assert!(knob.parse("x").unwrap_err().contains("not a number"));
        }
        let batch = &KNOBS[0];
        assert!(batch.parse("2.5").unwrap_err().contains("whole number"));
        assert_eq!(batch.parse("64"), Ok(64.0));
    }

    #[test]
    fn the_names_are_the_configurations_fields() {
        let yaml = serde_norway::to_string(&ContinuousTrainConfig::fetch(
            "fetch-push",
            ContinuousAlgo::Pqm,
            1,
            1,
        ))
        .unwrap();
        for knob in KNOBS {
            assert!(yaml.contains(&format!("{}:", knob.name)), "{}", knob.name);
        }
    }
}
