//! The twin service: a twin per installed switch, fed by telemetry over Zenoh,
//! history in SQLite, answers over REST.
//!
//! ```text
//! Zenoh --> ingest (decode, validate, count) --try_send--> twin actor per switch
//!   events (decode, validate) --send--------------------/
//!   (model step per sample, residuals, throws) --> store writer (batched SQLite)
//!                                              \-> status snapshot (watch) <-- REST
//! ```
//!
//! Overload: each twin has a bounded queue; when it is full, ingest drops the new
//! batch and counts it (`repoint_ingest_dropped_total{cause="overload"}`); twins
//! wait for the store writer's bounded queue, so a slow disk backs up into twin
//! queues and shows as drops, never as memory growth.

pub mod blocks;
pub mod config;
pub mod curves;
pub mod fleet;
pub mod metrics;
pub mod recordings;
pub mod rest;
pub mod service;
pub mod store;
pub mod writer;

pub use repoint_twin_core::view;

use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;

pub use config::ServiceConfig;
pub use service::Service;

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("{0}")]
    Config(String),
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error(transparent)]
    Bus(#[from] repoint_bus::BusError),
    #[error("invalid registration {0}")]
    Registration(service::RegistrationError),
    #[error("cannot listen for HTTP on {addr}: {detail}")]
    Http { addr: String, detail: String },
}

/// Run the service until `shutdown` resolves; then stop ingest, checkpoint every
/// twin and flush the store. `on_ready` receives the bound HTTP address.
pub async fn serve(
    config: ServiceConfig,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    on_ready: impl FnOnce(std::net::SocketAddr),
) -> Result<(), ServeError> {
    serve_with(config, None, shutdown, on_ready).await
}

/// `serve`, with twins shown on `view` (and alarm changes logged there).
pub async fn serve_with(
    config: ServiceConfig,
    view: Option<Arc<dyn view::ViewSink>>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    on_ready: impl FnOnce(std::net::SocketAddr),
) -> Result<(), ServeError> {
    config.validate().map_err(|e| ServeError::Config(e.to_string()))?;
    let listener = tokio::net::TcpListener::bind(&config.http_listen)
        .await
        .map_err(|e| ServeError::Http {
            addr: config.http_listen.clone(),
            detail: e.to_string(),
        })?;
    let addr = listener.local_addr().map_err(|e| ServeError::Http {
        addr: config.http_listen.clone(),
        detail: e.to_string(),
    })?;
    let (service, writer) = Service::start(config.clone(), view.clone()).await?;
    let alarm_log = {
        let mut rx = service.alarm_events.subscribe();
        tokio::spawn(async move {
            while let Ok(m) = rx.recv().await {
                let a = &m.alarm;
                match a.state {
                    repoint_api::AlarmState::Raised => {
                        tracing::warn!("{}/{}: alarm {} raised: {}", m.site, m.switch, a.id, a.message)
                    }
                    state => tracing::info!(
                        "{}/{}: alarm {} {}: {}",
                        m.site,
                        m.switch,
                        a.id,
                        format!("{state:?}").to_lowercase(),
                        a.message
                    ),
                }
                let Some(sink) = &view else { continue };
                sink.event(view::ViewEvent::Log {
                    site: m.site.clone(),
                    switch: m.switch.clone(),
                    t_ns: m.t_ns,
                    level: if m.alarm.severity == repoint_api::AlarmSeverity::Fault {
                        "ERROR"
                    } else {
                        "WARN"
                    },
                    text: format!("alarm {} {:?}: {}", m.alarm.id, m.alarm.state, m.alarm.message).to_lowercase(),
                });
            }
        })
    };
    let session = repoint_bus::open(&config.bus).await?;
    service.attach_bus(session.clone()).await?;
    let state = Arc::new(rest::AppState {
        service: service.clone(),
        ready: Default::default(),
        fleet: Default::default(),
    });
    // Alone, one subscription for every switch; in a fleet, one per owned site.
    let (ingest, fleet) = if config.fleet.instance.is_some() {
        let fleet = fleet::Fleet::join(service.clone(), session.clone(), rest::router(state.clone(), None)).await?;
        let _ = state.fleet.set(fleet.clone());
        (None, Some(fleet))
    } else {
        (
            Some(
                service
                    .ingest(&session, &config.telemetry_key, &config.events_key)
                    .await?,
            ),
            None,
        )
    };
    let alarms = {
        let mut rx = service.alarm_events.subscribe();
        let session = session.clone();
        tokio::spawn(async move {
            loop {
                match rx.recv().await {
                    Ok(m) => {
                        let payload = match serde_json::to_vec(&m) {
                            Ok(p) => p,
                            Err(e) => {
                                tracing::error!("alarm message not encoded: {e}");
                                continue;
                            }
                        };
                        if let Err(e) = session
                            .put(repoint_api::keys::alarms(&m.site, &m.switch), payload)
                            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                            .await
                        {
                            tracing::warn!("alarm not published: {e}");
                        }
                    }
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                        tracing::warn!("{n} alarm changes not published (publisher behind)");
                    }
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                }
            }
        })
    };
    let maintenance = tokio::spawn(service.clone().maintenance());
    state.ready.store(true, Relaxed);
    on_ready(addr);
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let app = rest::router(state.clone(), fleet.clone());
    let http = tokio::spawn(async move {
        axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                let _ = stop_rx.await;
            })
            .await
    });
    shutdown.await;
    tracing::info!("shutting down: stopping ingest, checkpointing twins, flushing the store");
    // Each step is bounded (`STOP_STEP`, the store's `STOP_STORE`): a store, a
    // Zenoh link or a client that is slow or gone never holds the process up
    // past the sum. What a step did not finish stands as SQLite left it (the
    // last committed checkpoint and rows; the WAL is recovered at the next open).
    state.ready.store(false, Relaxed);
    drop(ingest);
    if let Some(f) = &fleet {
        within("stopping the fleet's ingest", STOP_STEP, f.stop_ingest()).await;
    }
    maintenance.abort();
    within("checkpointing the twins", STOP_STORE, service.flush()).await;
    // The standbys get every twin's last state before the owner tokens go.
    if let Some(f) = fleet {
        within("handing the fleet's sites over", STOP_STEP, f.leave()).await;
    }
    within("closing the Zenoh session", STOP_STEP, session.close()).await;
    alarms.abort();
    alarm_log.abort();
    let _ = stop_tx.send(());
    let http_abort = http.abort_handle();
    if within("finishing the HTTP requests under way", STOP_STEP, http)
        .await
        .is_none()
    {
        http_abort.abort();
    }
    drop(state);
    let store = service.store.clone();
    match Arc::try_unwrap(service) {
        Ok(svc) => {
            drop(svc); // closes the store queue; the writer drains and exits
            within("draining the store writer", STOP_STORE, writer).await;
        }
        Err(_) => tracing::warn!("shutting down with the service still in use: the store writer is not drained"),
    }
    // Closed, the last connection folds the WAL into the database file.
    within("closing the database", STOP_STEP, store.close()).await;
    Ok(())
}

/// The longest a step of a shutdown may take (Zenoh, HTTP, the fleet).
pub const STOP_STEP: std::time::Duration = std::time::Duration::from_secs(3);
/// The longest the store's steps may take (checkpoints; the writer's backlog).
pub const STOP_STORE: std::time::Duration = std::time::Duration::from_secs(15);

/// `f`, or `None` (said in the log) if it takes longer than `limit`.
async fn within<T>(what: &str, limit: std::time::Duration, f: impl std::future::IntoFuture<Output = T>) -> Option<T> {
    match tokio::time::timeout(limit, f.into_future()).await {
        Ok(v) => Some(v),
        Err(_) => {
            tracing::warn!("shutdown: {what} took over {limit:?}; going on without it");
            None
        }
    }
}
