//! Early stopping on the test goals for `trainer_node` (`hold_success`):
//! the simulators' greedy test episodes name the weights version that
//! drove them; once the success over the last `window` of them reaches
//! the threshold, training stops and the weights of the newest version
//! among them are kept and served. What a user of an online learner wants
//! of a new task: learn it until it is good, then keep it, instead of
//! training on while the aimer drifts on a frozen metric (docs/RESULTS.md,
//! "A new task online").

use std::collections::VecDeque;

/// Published versions kept for a hold (a version is a few MB; at one
/// publication every 2 s this covers about a minute, longer than a
/// window of test episodes takes).
const KEPT_VERSIONS: usize = 32;

/// The test episodes' record and the recent weights.
#[derive(Debug)]
pub struct TestScore {
    /// Success rate over the window that stops training (0: never).
    threshold: f64,
    window: usize,
    /// `(weights version, success)` of the latest test episodes.
    recent: VecDeque<(u64, bool)>,
    /// The serialised weights of the latest published versions.
    published: VecDeque<(u64, Vec<u8>)>,
    /// The version held, once training has stopped.
    held: Option<u64>,
}

/// Training stops: these weights (of `version`) are what the window of
/// test episodes reached `rate` with.
#[derive(Debug, PartialEq)]
pub struct Hold {
    pub version: u64,
    pub rate: f64,
    pub bytes: Vec<u8>,
}

impl TestScore {
    /// A record that holds at `threshold` (0 < t <= 1; 0 turns holding
    /// off) over `window` test episodes.
    pub fn new(threshold: f64, window: usize) -> Self {
        Self {
            threshold,
            window: window.max(1),
            recent: VecDeque::new(),
            published: VecDeque::new(),
            held: None,
        }
    }

    /// Restores a hold from a checkpoint: `version` stays held.
    pub fn restore_hold(&mut self, version: u64) {
        self.held = Some(version);
        self.published.clear();
    }

    /// The version held, if training has stopped.
    pub fn held(&self) -> Option<u64> {
        self.held
    }

    /// Success over the latest test episodes (up to `window`), if any.
    pub fn rate(&self) -> Option<f64> {
        (!self.recent.is_empty()).then(|| {
            self.recent.iter().filter(|(_, s)| *s).count() as f64 / self.recent.len() as f64
        })
    }

    /// Keeps the weights just published as `version`.
    pub fn published(&mut self, version: u64, bytes: Vec<u8>) {
        if self.threshold > 0.0 && self.held.is_none() {
            self.published.push_back((version, bytes));
            while self.published.len() > KEPT_VERSIONS {
                self.published.pop_front();
            }
        }
    }

    /// Records a test episode driven by weights `version`; `Some` when
    /// this one completes a window at or above the threshold and the
    /// newest version of the window is still kept (a version published
    /// before this trainer started, 0 or too old, never holds).
    pub fn record(&mut self, version: u64, success: bool) -> Option<Hold> {
        self.recent.push_back((version, success));
        while self.recent.len() > self.window {
            self.recent.pop_front();
        }
        if self.threshold <= 0.0 || self.held.is_some() || self.recent.len() < self.window {
            return None;
        }
        let rate = self.rate()?;
        if rate < self.threshold {
            return None;
        }
        let newest = self.recent.iter().map(|(v, _)| *v).max()?;
        let k = self.published.iter().position(|(v, _)| *v == newest)?;
        let (version, bytes) = self.published.remove(k)?;
        self.held = Some(version);
        self.published.clear();
        Some(Hold {
            version,
            rate,
            bytes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_at_the_threshold_holds_the_newest_version_it_ran_on() {
        let mut score = TestScore::new(0.75, 4);
        for v in 1..=5 {
            score.published(v, vec![v as u8]);
        }
        // Three of four: 0.75, but the window is not full before the 4th.
        assert_eq!(score.record(2, true), None);
        assert_eq!(score.record(3, false), None);
        assert_eq!(score.record(3, true), None);
        let hold = score.record(4, true).expect("3 of 4 = 0.75 holds");
        assert_eq!(
            hold,
            Hold {
                version: 4,
                rate: 0.75,
                bytes: vec![4]
            }
        );
        assert_eq!(score.held(), Some(4));
        // Held: nothing more is kept or held, the rate is still followed.
        score.published(6, vec![6]);
        assert_eq!(score.record(6, false), None);
        assert_eq!(score.rate(), Some(0.5));
    }

    #[test]
    fn below_the_threshold_off_or_on_unknown_weights_training_goes_on() {
        let mut below = TestScore::new(0.8, 2);
        below.published(1, vec![1]);
        assert_eq!(below.record(1, true), None);
        assert_eq!(below.record(1, false), None);
        assert_eq!(below.held(), None);
        let mut off = TestScore::new(0.0, 1);
        off.published(1, vec![1]);
        assert_eq!(off.record(1, true), None);
        assert_eq!(off.rate(), Some(1.0));
        // Episodes driven by weights this trainer never published (its
        // start-up weights, version 0, or a version no longer kept).
        let mut unknown = TestScore::new(0.5, 1);
        assert_eq!(unknown.record(0, true), None);
        for v in 1..=(KEPT_VERSIONS as u64 + 1) {
            unknown.published(v, vec![]);
        }
        assert_eq!(unknown.record(1, true), None);
        assert!(unknown.record(2, true).is_some());
        // A hold restored from a checkpoint stays.
        let mut restored = TestScore::new(0.5, 1);
        restored.restore_hold(7);
        restored.published(8, vec![8]);
        assert_eq!(restored.record(8, true), None);
        assert_eq!(restored.held(), Some(7));
    }
}
