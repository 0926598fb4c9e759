//! Recorded telemetry through twins offline, as fast as possible, into a Rerun
//! recording: an engineer's way to inspect a past throw.

use repoint_api::SwitchRef;
use std::collections::BTreeMap;
use std::sync::Arc;

use repoint_api::{Encoding, EventMessage, Key, decode_telemetry};
use repoint_plant::Switch;
use repoint_twin_core::view::{ViewConfig, ViewSink};
use repoint_twin_core::{Twin, TwinConfig, TwinOutput};

use crate::{RerunSink, ViewError};

/// What a replay did.
#[derive(Debug, Default, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ReplayStats {
    pub batches: u64,
    pub events: u64,
    /// Messages refused (not telemetry or events of the contract, or invalid).
    pub refused: u64,
    pub switches: usize,
    pub throws: u64,
    /// Frames and events logged to the recording, and dropped (none when offline:
    /// the replay waits for the sink).
    pub logged: u64,
    pub dropped: u64,
}

/// Feed `messages` (key, encoding, payload, in recorded order) to one twin per
/// switch found, each a `switch`, and log them as `cfg` says.
pub fn replay<'a>(
    messages: impl IntoIterator<Item = (&'a str, &'a str, &'a [u8])>,
    switch: &Switch,
    cfg: &ViewConfig,
) -> Result<ReplayStats, ViewError> {
    let sink = RerunSink::start(cfg)?;
    let view: Arc<dyn ViewSink> = sink.clone();
    let sync = TwinConfig::default();
    let mut stats = ReplayStats::default();
    let mut out = TwinOutput::default();
    let mut twins: BTreeMap<SwitchRef, Twin> = BTreeMap::new();
    for (key, encoding, payload) in messages {
        match Key::parse(key) {
            Ok(Key::Telemetry { site, switch: sw, .. }) => {
                let batch = Encoding::parse(encoding).and_then(|enc| decode_telemetry(payload, enc, Some(key)));
                let Ok(batch) = batch else {
                    stats.refused += 1;
                    continue;
                };
                let twin = twin_for(&mut twins, SwitchRef::new(site, sw), switch, &sync, &view, cfg)?;
                backpressure(&sink);
                if twin.ingest(&batch, &mut out).is_err() {
                    stats.refused += 1;
                    continue;
                }
                stats.batches += 1;
                stats.throws += out.throws.len() as u64;
                out.rows.clear();
                out.throws.clear();
            }
            Ok(Key::Events { site, switch: sw }) => match EventMessage::decode(payload, Some(key)) {
                Ok(ev) => {
                    twin_for(&mut twins, SwitchRef::new(site, sw), switch, &sync, &view, cfg)?.event(&ev);
                    stats.events += 1;
                }
                Err(_) => stats.refused += 1,
            },
            _ => stats.refused += 1,
        }
    }
    for t in twins.values_mut() {
        t.flush(&mut out);
        stats.throws += out.throws.len() as u64;
        out.throws.clear();
    }
    stats.switches = twins.len();
    sink.close();
    stats.logged = sink.logged();
    stats.dropped = sink.dropped();
    Ok(stats)
}

fn twin_for<'t>(
    twins: &'t mut BTreeMap<SwitchRef, Twin>,
    key: SwitchRef,
    switch: &Switch,
    sync: &TwinConfig,
    view: &Arc<dyn ViewSink>,
    cfg: &ViewConfig,
) -> Result<&'t mut Twin, ViewError> {
    if !twins.contains_key(&key) {
        let mut t = Twin::new(&key, 0, switch.clone(), sync).map_err(|e| ViewError::Rerun(e.to_string()))?;
        t.set_view(view.clone(), cfg);
        twins.insert(key.clone(), t);
    }
    twins
        .get_mut(&key)
        .ok_or_else(|| ViewError::Rerun("twin vanished".into()))
}

/// Offline there is no live ingest to protect: wait for the sink rather than drop.
fn backpressure(sink: &RerunSink) {
    while sink.queued() > sink.capacity() / 2 {
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
}
