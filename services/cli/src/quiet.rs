//! Log lines a user cannot act on, left out.
//!
//! Zenoh warns "Scouting delay elapsed before start conditions are met" when a
//! peer with `connect` endpoints opens before its peers have sent their
//! declarations: on every start of the demo, with nothing wrong. The message
//! is matched by its text (its target also carries Zenoh's connection failures,
//! which stay).

use tracing::field::{Field, Visit};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;

const HARMLESS: &[(&str, &str)] = &[(
    "zenoh::net::runtime::orchestrator",
    "Scouting delay elapsed before start conditions are met.",
)];

/// Formats as `F` does, except the events in `HARMLESS`.
pub struct Quiet<F>(pub F);

impl<S, N, F> FormatEvent<S, N> for Quiet<F>
where
    S: tracing::Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
    F: FormatEvent<S, N>,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        writer: Writer<'_>,
        event: &tracing::Event<'_>,
    ) -> std::fmt::Result {
        let target = event.metadata().target();
        if HARMLESS.iter().any(|(t, _)| *t == target) {
            let mut m = Message(String::new());
            event.record(&mut m);
            if HARMLESS.iter().any(|(t, text)| *t == target && m.0 == *text) {
                return Ok(());
            }
        }
        self.0.format_event(ctx, writer, event)
    }
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0 = value.to_string();
        }
    }
}
