//! `tracing` logs of every node: to stderr, and this suite's events to
//! `/rosout` once the node exists.

use ros2_client::{Publisher, TimeSource};
use std::sync::{Mutex, OnceLock};

/// The `/rosout` writer, set once the node exists (logs before that go to
/// stderr only).
pub(crate) static ROSOUT: OnceLock<(Mutex<Publisher<ros2_client::Log>>, String, TimeSource)> =
    OnceLock::new();

/// Forwards this suite's `tracing` events (targets `pqm*`) to `/rosout`.
struct RosoutLayer;

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for RosoutLayer {
    fn on_event(
        &self,
        event: &tracing::Event<'_>,
        _ctx: tracing_subscriber::layer::Context<'_, S>,
    ) {
        let meta = event.metadata();
        if !meta.target().starts_with("pqm") {
            return;
        }
        let Some((writer, name, clock)) = ROSOUT.get() else {
            return;
        };
        let mut text = String::new();
        event.record(&mut FieldText(&mut text));
        let level = match *meta.level() {
            tracing::Level::ERROR => ros2_client::Log::ERROR,
            tracing::Level::WARN => ros2_client::Log::WARN,
            tracing::Level::INFO => ros2_client::Log::INFO,
            _ => ros2_client::Log::DEBUG,
        };
        let log = ros2_client::Log {
            stamp: clock.now().into(),
            level,
            name: name.clone(),
            msg: text,
            file: meta.file().unwrap_or("").to_string(),
            // The module the event came from (tracing records no function).
            function: meta.module_path().unwrap_or(meta.target()).to_string(),
            line: meta.line().unwrap_or(0),
        };
        if let Ok(w) = writer.try_lock() {
            let _ = w.publish(log);
        }
    }
}

/// Renders an event's fields as `message key=value ...`.
struct FieldText<'a>(&'a mut String);

impl tracing::field::Visit for FieldText<'_> {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if !self.0.is_empty() {
            self.0.push(' ');
        }
        if field.name() == "message" {
            self.0.push_str(&format!("{value:?}"));
        } else {
            self.0.push_str(&format!("{}={value:?}", field.name()));
        }
    }
    fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
        if field.name() == "message" {
            if !self.0.is_empty() {
                self.0.push(' ');
            }
            self.0.push_str(value);
        } else {
            self.record_debug(field, &value);
        }
    }
}

/// The DDS libraries stay quiet (RustDDS logs errors for every entity
/// dropped at shutdown); ros2-client reports errors.
const QUIET: &str = "ros2_client=error,rustdds=off,warn";

pub(crate) fn init_logging(level: Option<&str>) {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::EnvFilter;
    let filter = match level {
        Some(l) => EnvFilter::new(format!("pqm={l},pqm_nodes={l},{QUIET}")),
        None => EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| EnvFilter::new(format!("pqm=info,pqm_nodes=info,{QUIET}"))),
    };
    let _ = tracing_subscriber::registry()
        .with(filter)
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
                .with_target(false),
        )
        .with(RosoutLayer)
        .try_init();
}
