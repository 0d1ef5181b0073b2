//! `pqm train`'s flags of the learner settings declared in the core
//! ([`KNOBS`]): one `--name` each, its help, range and default taken from
//! the declaration, so a setting added there is a flag here unchanged.

use clap::{Arg, ArgMatches, Args, Command, FromArgMatches};
use pqm_core::continuous::knobs::{Knob, KNOBS};
use pqm_core::continuous::ContinuousTrainConfig;

/// The learner settings given on the command line.
#[derive(Debug, Clone, Default)]
pub struct KnobArgs {
    given: Vec<(&'static Knob, f64)>,
}

/// `--moved-share` for `moved_share`.
pub fn flag(knob: &Knob) -> String {
    knob.name.replace('_', "-")
}

impl KnobArgs {
    /// Whether none was given.
    pub fn is_empty(&self) -> bool {
        self.given.is_empty()
    }

    /// The flags given (`--batch-size, --replay-k`).
    pub fn flags(&self) -> Vec<String> {
        self.given
            .iter()
            .map(|(k, _)| format!("--{}", flag(k)))
            .collect()
    }

    /// Sets each given value in `config`.
    pub fn apply(&self, config: &mut ContinuousTrainConfig) -> pqm_core::Result<()> {
        for (knob, value) in &self.given {
            knob.set(config, *value)?;
        }
        Ok(())
    }
}

impl FromArgMatches for KnobArgs {
    fn from_arg_matches(matches: &ArgMatches) -> Result<Self, clap::Error> {
        let given = KNOBS
            .iter()
            .filter_map(|k| matches.get_one::<f64>(k.name).map(|v| (k, *v)))
            .collect();
        Ok(Self { given })
    }

    fn update_from_arg_matches(&mut self, matches: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(matches)?;
        Ok(())
    }
}

impl Args for KnobArgs {
    fn augment_args(cmd: Command) -> Command {
        KNOBS.iter().fold(cmd, |cmd, knob| {
            let help = format!(
                "{} ({}) [default: {}]",
                knob.doc,
                knob.range_text(),
                knob.default_text()
            );
            cmd.arg(
                Arg::new(knob.name)
                    .long(flag(knob))
                    .value_name(
                        if knob.kind == pqm_core::continuous::knobs::KnobKind::Integer {
                            "N"
                        } else {
                            "X"
                        },
                    )
                    .help(help)
                    .help_heading(crate::train_args::FETCH)
                    .value_parser(move |text: &str| knob.parse(text)),
            )
        })
    }

    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}
