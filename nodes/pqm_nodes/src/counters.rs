//! Every counter and value the nodes report on `/diagnostics` (the keys of
//! their `DiagnosticStatus`), declared once: the nodes count by variant,
//! the tests read by variant, so a renamed counter cannot leave a test
//! checking a name nobody reports.

macro_rules! counters {
    ($($(#[doc = $doc:literal])+ $variant:ident = $name:literal,)*) => {
        /// A `/diagnostics` key.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Counter {
            $($(#[doc = $doc])+ $variant,)*
        }

        impl Counter {
            /// Every key, in declaration order.
            pub const ALL: &'static [Counter] = &[$(Counter::$variant),*];

            /// The key as `/diagnostics` carries it.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $(Counter::$variant => $name,)*
                }
            }
        }
    };
}

counters! {
    /// pqm_node: actions published.
    Actions = "actions",
    /// fetch_sim: actions of another episode or step, dropped.
    ActionsStale = "actions_stale",
    /// fetch_sim: actions of the wrong size or not finite, refused.
    ActionsRejected = "actions_rejected",
    /// fetch_sim: action samples that could not be decoded.
    ActionsUndecodable = "actions_undecodable",
    /// fetch_sim: steps whose action did not come within `action_timeout_s`.
    ActionTimeouts = "action_timeouts",
    /// fetch_sim: camera frames published.
    CameraFrames = "camera_frames",
    /// fetch_sim: camera frames dropped while the last was still rendering.
    CameraFramesSkipped = "camera_frames_skipped",
    /// fetch_sim: frames the renderer failed on.
    CameraErrors = "camera_errors",
    /// fetch_sim: steps driven by a policy's action.
    ControlledSteps = "controlled_steps",
    /// fetch_sim: training episodes finished.
    Episodes = "episodes",
    /// trainer_node: episodes taken into a replay buffer.
    EpisodesTrainedOn = "episodes_trained_on",
    /// aimer_node, fetch_sim: goals taken.
    GoalsAccepted = "goals_accepted",
    /// aimer_node, fetch_sim: goals moved into the workspace (`out_of_workspace: clamp`).
    GoalsClamped = "goals_clamped",
    /// aimer_node: goals of another known task, left to its aimer.
    GoalsOtherTask = "goals_other_task",
    /// aimer_node, fetch_sim: malformed goals refused.
    GoalsRejected = "goals_rejected",
    /// aimer_node, fetch_sim: goal samples that could not be decoded.
    GoalsUndecodable = "goals_undecodable",
    /// aimer_node, fetch_sim: goals of a task nobody serves.
    GoalsUnknownTask = "goals_unknown_task",
    /// fetch_sim: `/clicked_point` and `/goal_pose` goals in a frame it does not know.
    GoalsUnknownFrame = "goals_unknown_frame",
    /// fetch_sim: teleop commands applied (`cmd_twist`).
    TeleopCommands = "teleop_commands",
    /// fetch_sim: teleop commands refused (not finite, or while a goal executes).
    TeleopRefused = "teleop_refused",
    /// pqm_node: greedy steps at the goal held still (`hold_at_goal`).
    HeldAtGoal = "held_at_goal",
    /// trainer_node: the weights version held (`hold_success`), 0 for none.
    HeldVersion = "held_version",
    /// fetch_sim (real time): steps that held a zero action for want of one.
    HeldZeroSteps = "held_zero_steps",
    /// aimer_node, pqm_node: states of the idle robot (episode 0), skipped.
    IdleStates = "idle_states",
    /// trainer_node: optimisation steps taken.
    OptSteps = "opt_steps",
    /// fetch_sim (real time): steps that started late.
    Overruns = "overruns",
    /// trainer_node: episodes in the replay buffers (`@<env>`: per task).
    ReplayEpisodes = "replay_episodes",
    /// trainer_node: samples that could not be decoded.
    SamplesUndecodable = "samples_undecodable",
    /// trainer_node: restarts of a simulator seen (its sequence began again).
    SimRestarts = "sim_restarts",
    /// aimer_node: states whose goal (of another task) never came.
    StatesOfOtherGoals = "states_of_other_goals",
    /// aimer_node, pqm_node: malformed states refused.
    StatesRejected = "states_rejected",
    /// pqm_node: states replaced by a newer one of the same episode.
    StatesSkipped = "states_skipped",
    /// aimer_node, pqm_node: state samples that could not be decoded.
    StatesUndecodable = "states_undecodable",
    /// pqm_node: states whose target did not come within `target_wait_s`.
    StatesWithoutTarget = "states_without_target",
    /// fetch_sim: training episodes that reached their goal.
    Successes = "successes",
    /// aimer_node: targets published.
    Targets = "targets",
    /// fetch_sim: greedy test episodes finished.
    TestEpisodes = "test_episodes",
    /// trainer_node: test episodes received (scored, never trained on).
    TestEpisodesReceived = "test_episodes_received",
    /// fetch_sim: test episodes that reached their goal.
    TestSuccesses = "test_successes",
    /// trainer_node: success over the last `hold_window` test episodes, in %.
    TestSuccessPercent = "test_success_percent",
    /// trainer_node: transitions numbered as already received.
    TransitionsDuplicate = "transitions_duplicate",
    /// trainer_node: gaps in a simulator's numbering.
    TransitionsLost = "transitions_lost",
    /// fetch_sim: transition batches published.
    TransitionsPublished = "transitions_published",
    /// trainer_node: transition batches received.
    TransitionsReceived = "transitions_received",
    /// trainer_node: malformed transition batches refused.
    TransitionsRejected = "transitions_rejected",
    /// trainer_node: transition samples that could not be decoded.
    TransitionsUndecodable = "transitions_undecodable",
    /// fetch_sim: episodes dropped because the simulation became unstable.
    UnstableEpisodes = "unstable_episodes",
    /// aimer_node, pqm_node: weights files refused (hash, names, shapes).
    WeightsRefused = "weights_refused",
    /// aimer_node, pqm_node: weights files swapped in.
    WeightsSwapped = "weights_swapped",
    /// aimer_node, pqm_node: weights chunks that could not be decoded.
    WeightsUndecodable = "weights_undecodable",
    /// aimer_node, pqm_node: the weights version in use.
    WeightsVersion = "weights_version",
}

impl Counter {
    /// The key a name stands for, if any (`replay_episodes@fetch-push`
    /// stands for [`Counter::ReplayEpisodes`]).
    pub fn parse(key: &str) -> Option<Self> {
        let name = key.split('@').next().unwrap_or(key);
        Self::ALL.iter().copied().find(|c| c.as_str() == name)
    }

    /// The key of this counter for one task or env: `name@qualifier`.
    pub fn at(self, qualifier: &str) -> String {
        format!("{}@{qualifier}", self.as_str())
    }
}

impl std::fmt::Display for Counter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_unique_and_parse_back() {
        let mut names: Vec<&str> = Counter::ALL.iter().map(|c| c.as_str()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), Counter::ALL.len());
        for c in Counter::ALL {
            assert_eq!(Counter::parse(c.as_str()), Some(*c));
        }
        assert_eq!(
            Counter::parse(&Counter::ReplayEpisodes.at("fetch-push")),
            Some(Counter::ReplayEpisodes)
        );
        assert_eq!(Counter::parse("weights_swaped"), None);
    }
}
