//! A node's health: named counters (rate-limited warnings for each) and the
//! status, published on `/diagnostics`.

use crate::counters::Counter;
use pqm_msgs::diagnostic_msgs::{DiagnosticStatus, KeyValue};
use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::sync::Mutex;

/// Named counters and the current health, published on `/diagnostics`.
#[derive(Debug, Default)]
pub struct Health {
    inner: Mutex<HealthState>,
    /// Asks the diagnostics thread to publish now ([`Health::flush`]).
    flush: std::sync::atomic::AtomicBool,
}

#[derive(Debug, Default)]
struct HealthState {
    level: u8,
    message: String,
    counters: BTreeMap<String, u64>,
    values: BTreeMap<String, String>,
    /// Per counter: tokens left, when last refilled, lines not logged.
    log_budget: BTreeMap<String, (f64, std::time::Instant, u64)>,
}

/// Warning lines per counter: a burst, then a steady rate per second.
const LOG_BURST: f64 = 20.0;
const LOG_RATE: f64 = 2.0;

impl Health {
    /// Asks for the counters to be published at once rather than at the
    /// next period (within 100 ms): before a node ends its run, so the
    /// last counts reach `/diagnostics`.
    pub fn flush(&self) {
        self.flush.store(true, Ordering::Relaxed);
    }

    /// Whether a flush was asked for since the last call (the diagnostics
    /// thread's wake-up).
    pub(crate) fn take_flush(&self) -> bool {
        self.flush.swap(false, Ordering::Relaxed)
    }

    /// Adds `n` to a counter (created at 0).
    pub fn count(&self, counter: Counter, n: u64) {
        let mut s = self.inner.lock().expect("health");
        *s.counters.entry(counter.as_str().to_string()).or_default() += n;
    }

    /// Counts one event (a refused input, a fault) under `counter` and logs
    /// `why` as a warning: every line up to a burst of 20, then 2 per second per
    /// counter, so that a flood of bad input cannot flood the logs; the
    /// next line logged says how many were left out.
    pub fn warn(&self, counter: Counter, why: impl std::fmt::Display) {
        let now = std::time::Instant::now();
        let counter = counter.as_str();
        let mut s = self.inner.lock().expect("health");
        *s.counters.entry(counter.to_string()).or_default() += 1;
        let budget = s
            .log_budget
            .entry(counter.to_string())
            .or_insert((LOG_BURST, now, 0));
        budget.0 =
            (budget.0 + now.duration_since(budget.1).as_secs_f64() * LOG_RATE).min(LOG_BURST);
        budget.1 = now;
        if budget.0 < 1.0 {
            budget.2 += 1;
            return;
        }
        budget.0 -= 1.0;
        let left_out = std::mem::take(&mut budget.2);
        drop(s);
        if left_out > 0 {
            tracing::warn!(target: "pqm", counter, "{why} ({left_out} more like it not logged)");
        } else {
            tracing::warn!(target: "pqm", counter, "{why}");
        }
    }

    /// A counter's value.
    pub fn counter(&self, counter: Counter) -> u64 {
        let s = self.inner.lock().expect("health");
        s.counters.get(counter.as_str()).copied().unwrap_or(0)
    }

    /// Sets a reported value.
    pub fn set(&self, key: Counter, value: impl ToString) {
        self.set_key(key.as_str().to_string(), value);
    }

    /// Sets a reported value of one task or env (`key@qualifier`).
    pub fn set_at(&self, key: Counter, qualifier: &str, value: impl ToString) {
        self.set_key(key.at(qualifier), value);
    }

    fn set_key(&self, key: String, value: impl ToString) {
        let mut s = self.inner.lock().expect("health");
        s.values.insert(key, value.to_string());
    }

    /// Sets level (`diagnostic_msgs::level`) and message.
    pub fn status(&self, level: u8, message: &str) {
        let mut s = self.inner.lock().expect("health");
        s.level = level;
        s.message = message.to_string();
    }

    pub(crate) fn snapshot(&self, name: &str) -> DiagnosticStatus {
        let s = self.inner.lock().expect("health");
        let mut values: Vec<KeyValue> = s
            .counters
            .iter()
            .map(|(k, v)| KeyValue {
                key: k.clone(),
                value: v.to_string(),
            })
            .collect();
        values.extend(s.values.iter().map(|(k, v)| KeyValue {
            key: k.clone(),
            value: v.clone(),
        }));
        DiagnosticStatus {
            level: pqm_msgs::Byte(s.level),
            name: name.to_string(),
            message: if s.message.is_empty() {
                "ok".into()
            } else {
                s.message.clone()
            },
            hardware_id: String::new(),
            values,
        }
    }
}
