//! Helpers for the end-to-end tests: free ports, a running service, HTTP.

use std::net::SocketAddr;
use std::time::Duration;

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or(0)
}

pub const TOKEN: &str = "e2e-token-0123456789abcdef";

/// A service configuration on fresh loopback ports and a database in `dir`,
/// hosting `switches` of the case-study preset.
pub fn config(dir: &std::path::Path, switches: usize) -> repoint_twin::ServiceConfig {
    repoint_twin::ServiceConfig {
        http_listen: format!("127.0.0.1:{}", free_port()),
        database: dir.join("twin.sqlite"),
        auth_tokens: vec![TOKEN.into()],
        bus: repoint_bus::BusConfig::listen_on(free_port()),
        checkpoint_interval_s: 1.0,
        switches: (0..switches)
            .map(|i| repoint_twin::config::SwitchRegistration {
                site: "site-1".into(),
                switch: format!("sw-{:03}", i + 1),
                preset: Some("case-study-mainline".into()),
                params: None,
                layout: None,
            })
            .collect(),
        ..repoint_twin::ServiceConfig::default()
    }
}

/// The Zenoh port the service listens on.
pub fn zenoh_port(c: &repoint_twin::ServiceConfig) -> u16 {
    c.bus.listen[0]
        .rsplit(':')
        .next()
        .and_then(|p| p.parse().ok())
        .unwrap_or(0)
}

pub async fn get_json(addr: &str, path: &str) -> serde_json::Value {
    let url = format!("http://{addr}{path}");
    reqwest::get(&url)
        .await
        .unwrap_or_else(|e| panic!("GET {url}: {e}"))
        .json()
        .await
        .unwrap_or_else(|e| panic!("GET {url}: {e}"))
}

/// Poll `f` every 200 ms until it is true or `limit` passes.
pub async fn eventually<F, Fut>(limit: Duration, mut f: F) -> bool
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = bool>,
{
    let deadline = tokio::time::Instant::now() + limit;
    while tokio::time::Instant::now() < deadline {
        if f().await {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    false
}

pub fn addr_of(c: &repoint_twin::ServiceConfig) -> String {
    c.http_listen
        .parse::<SocketAddr>()
        .map(|a| a.to_string())
        .unwrap_or_default()
}
