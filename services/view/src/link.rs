//! The link to a viewer, never in the way of a shutdown.
//!
//! Rerun's gRPC sink blocks its caller while a viewer is slow or absent, and its
//! drop waits for a flush with no limit: a service given `--rerun-connect` to an
//! address where nobody listens could then never stop. Here the gRPC sink lives
//! on a thread of its own behind a bounded queue: a full queue drops messages
//! (the viewer sees a gap, the recording file does not), a flush waits at most
//! its timeout, and at the end the sink gets [`crate::FLUSH_TIMEOUT`] to send
//! what it holds and is then let go without its unbounded drop.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::Duration;

use re_sdk::log::LogMsg;
use re_sdk::sink::{GrpcSink, LogSink, SinkFlushError};

/// Messages the link holds for a viewer before it drops.
const QUEUE: usize = 4096;

enum Cmd {
    Msg(Box<LogMsg>),
    Flush(Duration, SyncSender<Result<(), SinkFlushError>>),
}

pub struct ViewerLink {
    tx: Option<SyncSender<Cmd>>,
    dropped: AtomicU64,
}

impl ViewerLink {
    pub fn new(uri: re_sdk::external::re_uri::ProxyUri) -> Self {
        let (tx, rx) = sync_channel(QUEUE);
        let spawned = std::thread::Builder::new()
            .name("rerun-viewer-link".into())
            .spawn(move || forward(GrpcSink::new(uri), rx));
        if let Err(e) = spawned {
            tracing::warn!("rerun: no viewer link ({e}); nothing is streamed");
        }
        Self {
            tx: Some(tx),
            dropped: AtomicU64::new(0),
        }
    }
}

fn forward(sink: GrpcSink, rx: Receiver<Cmd>) {
    while let Ok(cmd) = rx.recv() {
        match cmd {
            Cmd::Msg(m) => sink.send(*m),
            Cmd::Flush(timeout, done) => {
                let _ = done.send(sink.flush_blocking(timeout));
            }
        }
    }
    // The link was closed: one bounded flush, then let the sink go without
    // running its drop (which would wait for the viewer forever).
    if let Err(e) = sink.flush_blocking(crate::FLUSH_TIMEOUT) {
        tracing::warn!("rerun: the viewer did not take the last of the stream: {e}");
    }
    std::mem::forget(sink);
}

impl LogSink for ViewerLink {
    fn send(&self, msg: LogMsg) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(Cmd::Msg(Box::new(msg))) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                if self.dropped.fetch_add(1, Relaxed) == 0 {
                    tracing::warn!("rerun: the viewer is not keeping up; messages for it are dropped");
                }
            }
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        let Some(tx) = &self.tx else { return Ok(()) };
        // The recording's drop asks with no limit (`Duration::MAX`): never more
        // than the documented bound here.
        let timeout = timeout.min(crate::FLUSH_TIMEOUT);
        let (done_tx, done_rx) = sync_channel(1);
        // A full queue is a viewer not keeping up: no wait at all.
        if tx.try_send(Cmd::Flush(timeout, done_tx)).is_err() {
            return Err(SinkFlushError::Timeout);
        }
        done_rx.recv_timeout(timeout).unwrap_or(Err(SinkFlushError::Timeout))
    }
}

impl Drop for ViewerLink {
    fn drop(&mut self) {
        // Closing the queue ends the forwarding loop; nothing here waits on it.
        self.tx.take();
    }
}
