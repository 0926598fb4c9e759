//! Restarts of the real `repoint serve` process: after SIGTERM (graceful) and after
//! SIGKILL, the stored history stays and the twins resume from their checkpoints.

use std::time::Duration;

use repoint_bus::BusConfig;
use repoint_e2e::*;
use repoint_emulator::Scenario;
use repoint_emulator::fleet::FleetConfig;

async fn throws(addr: &str) -> usize {
    match reqwest::get(format!("http://{addr}/api/v1/switches/site-1/sw-001/throws")).await {
        Ok(r) => r
            .json::<serde_json::Value>()
            .await
            .ok()
            .and_then(|v| v.as_array().map(Vec::len))
            .unwrap_or(0),
        Err(_) => 0,
    }
}

async fn rows(addr: &str) -> i64 {
    let url = format!(
        "http://{addr}/api/v1/switches/site-1/sw-001/history?quantity=current_a&bearer=1&from_ns=0&to_ns=4000000000000000000&points=1"
    );
    match reqwest::get(url).await {
        Ok(r) => r
            .json::<serde_json::Value>()
            .await
            .ok()
            .and_then(|v| v[0]["samples"].as_i64())
            .unwrap_or(0),
        Err(_) => 0,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn history_and_twins_survive_sigterm_and_sigkill() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = config(dir.path(), 1);
    let addr = addr_of(&cfg);
    let zport = zenoh_port(&cfg);
    let path = dir.path().join("repoint.toml");
    std::fs::write(&path, toml_of(&cfg)).expect("config written");

    let child = ServeProcess::start(&path);
    assert!(
        ready(&addr, Duration::from_secs(20)).await,
        "service did not become ready"
    );
    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: 3.0,
        ..FleetConfig::default()
    };
    let run = |secs: u64| {
        let fleet = fleet.clone();
        tokio::spawn(async move {
            repoint_emulator::run_online(
                &fleet,
                &Scenario::default(),
                &BusConfig::connect_to(zport),
                Some(Duration::from_secs(secs)),
                std::future::pending(),
            )
            .await
        })
    };
    let emu = run(4);
    assert!(
        eventually(Duration::from_secs(15), || async { throws(&addr).await >= 1 }).await,
        "first throw not summarised"
    );
    let _ = emu.await;
    tokio::time::sleep(Duration::from_millis(1500)).await; // a checkpoint (every 1 s)
    let rows_before = rows(&addr).await;
    assert!(rows_before > 2000, "{rows_before} rows");

    // SIGKILL: no chance to flush. What was committed stays; the twin resumes.
    child.kill();
    let child = ServeProcess::start(&path);
    assert!(
        eventually(Duration::from_secs(20), || async { twin_throws(&addr).await.is_some() }).await,
        "did not come back"
    );
    assert_eq!(throws(&addr).await, 1, "throw history lost");
    let rows_after = rows(&addr).await;
    assert!(rows_after >= rows_before - 300, "rows {rows_before} -> {rows_after}");
    assert_eq!(
        twin_throws(&addr).await,
        Some(1),
        "twin did not resume from its checkpoint"
    );

    // More telemetry, then SIGTERM: graceful, everything flushed.
    let emu = run(4);
    assert!(
        eventually(Duration::from_secs(15), || async { throws(&addr).await >= 2 }).await,
        "second throw not summarised"
    );
    let _ = emu.await;
    tokio::time::sleep(Duration::from_millis(3000)).await; // let a last throw finish and be summarised
    let rows_mid = rows(&addr).await;
    let throws_mid = throws(&addr).await;
    assert!(child.terminate(), "graceful shutdown exits 0");
    // Closed cleanly, the store's last connection folded its WAL into the database.
    let wal = cfg.database.with_extension("sqlite-wal");
    assert!(!wal.exists(), "{} left after a graceful stop", wal.display());
    let child = ServeProcess::start(&path);
    assert!(eventually(Duration::from_secs(20), || async { twin_throws(&addr).await.is_some() }).await);
    assert_eq!(throws(&addr).await, throws_mid, "throws lost over a graceful restart");
    assert!(rows(&addr).await >= rows_mid);
    let resumed = twin_throws(&addr).await;
    child.kill();
    assert_eq!(resumed, Some(throws_mid as u64), "twin did not resume its throw count");
}
