//! `repoint demo`: the service and an emulated fleet in one process, one switch
//! developing a fault, telling the same story every run.

use std::net::ToSocketAddrs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use repoint_emulator::Scenario;
use repoint_emulator::fleet::FleetConfig;

use crate::{block_on, shutdown_signal, size_of, start_view};

#[derive(clap::Args)]
pub struct Args {
    /// Number of emulated switches, 1 to 100; sw-002 develops the fault.
    #[arg(long, default_value_t = 3)]
    pub switches: usize,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// REST address to listen on, host:port.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: String,
    /// The SQLite database (removed and made anew at start unless --resume).
    #[arg(long, default_value = "repoint-demo.sqlite")]
    pub database: PathBuf,
    /// Continue from the database of an earlier run (its twins' learnt
    /// baselines and alarms) instead of starting fresh.
    #[arg(long)]
    pub resume: bool,
    /// Zenoh port on 127.0.0.1 the service listens on and the fleet connects to.
    #[arg(long, default_value_t = 7447)]
    pub zenoh_port: u16,
    /// The Rerun recording of every twin (made anew each run).
    #[arg(long, default_value = "repoint-demo.rrd")]
    pub rerun_save: PathBuf,
    /// Also stream to this Rerun viewer (default: the local viewer's address,
    /// if one is listening there).
    #[arg(long)]
    pub rerun_connect: Option<String>,
    /// The switch the viewer shows first, site/switch, or site/switch/bearer for
    /// that bearer's tab too (default: the fleet).
    #[arg(long)]
    pub rerun_focus: Option<String>,
}

/// The demo's fault: sw-002 bearer 2 loses its lubrication once its twin has
/// learnt its baseline (throw 1 skipped, 2-7 learnt).
const SCENARIO: &str = r#"
[[fault]]
switch = "sw-002"
bearer = 2
kind = "friction_rise"
start_throw = 8
ramp_throws = 4
magnitude = 2.5
"#;

const TOKEN: &str = "demo-token-0123456789abcdef";

/// How often the demo says how large its files have grown.
const SIZES_EVERY: Duration = Duration::from_secs(60);

pub fn run(a: Args) -> Result<()> {
    // Everything a user typed is checked before anything is opened or written.
    if !(1..=100).contains(&a.switches) {
        bail!("--switches: 1 to 100, got {}", a.switches);
    }
    if let Some(d) = a.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration: seconds, > 0; got {d}");
    }
    let http = a
        .http
        .to_socket_addrs()
        .ok()
        .and_then(|mut addrs| addrs.next())
        .with_context(|| format!("--http `{}`: not a host:port, e.g. 127.0.0.1:8080", a.http))?;
    if let Some(f) = &a.rerun_focus
        && f.split_once('/').is_none()
    {
        bail!("--rerun-focus `{f}`: give it as site/switch or site/switch/bearer, e.g. site-1/sw-002/2");
    }
    std::net::TcpListener::bind(http).with_context(|| format!("--http {http}: cannot listen there"))?;
    std::net::TcpListener::bind(("127.0.0.1", a.zenoh_port))
        .with_context(|| format!("--zenoh-port {}: cannot listen on 127.0.0.1 there", a.zenoh_port))?;
    let state = prepare_state(&a)?;
    let _ = std::fs::remove_file(&a.rerun_save);

    crate::init_logging();
    let rerun = repoint_twin::view::ViewConfig {
        save: Some(a.rerun_save.clone()),
        connect: a.rerun_connect.clone().or_else(|| {
            std::net::TcpStream::connect_timeout(&([127, 0, 0, 1], 9876).into(), Duration::from_millis(200))
                .is_ok()
                .then(|| "rerun+http://127.0.0.1:9876/proxy".to_string())
        }),
        focus: a.rerun_focus.clone(),
        ..Default::default()
    };
    let fleet = FleetConfig {
        switches: a.switches,
        throw_interval_s: 5.0,
        ..FleetConfig::default()
    };
    let scenario = Scenario::from_toml(SCENARIO)?;
    let cfg = repoint_twin::ServiceConfig {
        http_listen: http.to_string(),
        database: a.database.clone(),
        auth_tokens: vec![repoint_twin::config::TokenEntry::Admin(TOKEN.to_string())],
        bus: repoint_bus::BusConfig::listen_on(a.zenoh_port),
        rerun: rerun.clone(),
        switches: (0..a.switches)
            .map(|i| repoint_twin::config::SwitchRegistration {
                site: fleet.site_id(i),
                switch: FleetConfig::switch_id(i),
                preset: Some(fleet.preset.clone()),
                params: None,
                layout: None,
                replace: false,
            })
            .collect(),
        ..repoint_twin::ServiceConfig::default()
    };
    let view = start_view(&rerun)?;
    let sink = view.clone().map(|v| v as Arc<dyn repoint_twin::view::ViewSink>);
    let (switches, zenoh_port, duration) = (a.switches, a.zenoh_port, a.duration);
    let files = (a.database.clone(), a.rerun_save.clone());
    let watched = files.clone();
    let ran = block_on(async move {
        // Stop the fleet first, then the service, so nothing publishes into a
        // closing session.
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let (fleet_stop_tx, fleet_stop_rx) = tokio::sync::watch::channel(false);
        let (fleet_done_tx, mut fleet_done_rx) = tokio::sync::watch::channel(false);
        let stopper = async move {
            match duration {
                Some(d) => {
                    tokio::select! { _ = tokio::time::sleep(Duration::from_secs_f64(d)) => {}, _ = shutdown_signal() => {} }
                }
                None => shutdown_signal().await,
            }
            let _ = fleet_stop_tx.send(true);
            let _ = tokio::time::timeout(Duration::from_secs(5), fleet_done_rx.wait_for(|d| *d)).await;
            let _ = stop_tx.send(true);
        };
        let wait = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
            let _ = rx.wait_for(|s| *s).await;
        };
        let sizes = {
            let (db, rrd) = watched;
            let mut stopped = stop_rx.clone();
            async move {
                let began = std::time::Instant::now();
                loop {
                    tokio::select! {
                        _ = tokio::time::sleep(SIZES_EVERY) => {}
                        _ = stopped.wait_for(|s| *s) => return,
                    }
                    tracing::info!(
                        "demo after {:.0} s: {} {}, {} {}",
                        began.elapsed().as_secs_f64(),
                        db.display(),
                        size_of(&db),
                        rrd.display(),
                        size_of(&rrd)
                    );
                }
            }
        };
        let service = repoint_twin::serve_with(cfg, sink, wait(stop_rx.clone()), move |addr| {
            eprintln!(
                "repoint demo: service on http://{addr}, fleet of {switches} switches on Zenoh tcp/127.0.0.1:{zenoh_port}"
            );
            eprintln!("  {state}");
            eprintln!(
                "  sw-002 bearer 2 loses lubrication from its 9th throw (friction x2.5 over 4 throws); named in about a minute"
            );
            eprintln!("  try: curl -s http://{addr}/api/v1/switches");
            eprintln!("  changes need: -H 'Authorization: Bearer {TOKEN}'");
        });
        let emulator = async {
            tokio::time::sleep(Duration::from_millis(500)).await;
            let r = repoint_emulator::run_online(
                &fleet,
                &scenario,
                &repoint_bus::BusConfig::connect_to(zenoh_port),
                None,
                wait(fleet_stop_rx),
            )
            .await;
            let _ = fleet_done_tx.send(true);
            r
        };
        let (s, e, (), ()) = tokio::join!(service, emulator, stopper, sizes);
        s?;
        e?;
        anyhow::Ok(())
    })
    .and_then(|r| r);
    if let Some(v) = view {
        v.close();
    }
    let (db, rrd) = files;
    if let Err(e) = ran {
        // A failed start leaves nothing behind that looks like a run.
        let _ = std::fs::remove_file(&rrd);
        if !a.resume {
            remove_database(&db);
        }
        return Err(e);
    }
    eprintln!(
        "wrote {} ({}) and {} ({}; open it with `rerun {}`)",
        db.display(),
        size_of(&db),
        rrd.display(),
        size_of(&rrd),
        rrd.display()
    );
    Ok(())
}

/// A fresh database unless `--resume`: the story (baseline, then the fault)
/// happens again. Only a database this service made is removed.
fn prepare_state(a: &Args) -> Result<String> {
    let db = &a.database;
    if !db.exists() {
        return Ok(format!("fresh state in {}", db.display()));
    }
    if a.resume {
        return Ok(format!(
            "resuming from {} ({}): learnt baselines and alarms carry on, the story may not repeat",
            db.display(),
            size_of(db)
        ));
    }
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let ours = rt.block_on(repoint_twin::store::Store::is_ours(db)).unwrap_or(false);
    if !ours {
        bail!(
            "--database {}: exists and is not a repoint database; not removing it (name another file)",
            db.display()
        );
    }
    remove_database(db);
    Ok(format!(
        "fresh state: the previous {} removed (--resume keeps it)",
        db.display()
    ))
}

/// The database and its write-ahead log.
fn remove_database(db: &Path) {
    for suffix in ["", "-wal", "-shm"] {
        let mut p = db.as_os_str().to_owned();
        p.push(suffix);
        let _ = std::fs::remove_file(PathBuf::from(p));
    }
}
