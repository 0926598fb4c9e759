//! `repoint`: the command line. It parses arguments and calls the libraries.

use repoint_evaluate as evaluate;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use repoint_emulator::fleet::{EncodingName, FleetConfig};
use repoint_emulator::{Scenario, record};
use repoint_plant::quasi_static::{Direction, profile, stroke_angles};
use repoint_plant::{Layout, LockState, Switch, SwitchSim, presets};
use repoint_report::{CaseStudy, Trace};

// The service allocates and frees a batch's buffers thousands of times a second
// from several threads; mimalloc's per-thread free lists cost less there than
// glibc's arenas (measured: README "Ingest, end to end").
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "repoint", version, about = "Digital twin of a Repoint track switch")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Quasi-static loads and torques over the stroke, for sizing an actuator.
    Profile {
        /// Switch file (TOML) or preset name (see `repoint presets`).
        switch: String,
        /// Working bearers, numbered from 1 (default: all).
        #[arg(long, value_delimiter = ',')]
        working: Option<Vec<usize>>,
        /// Override the file's layout.
        #[arg(long)]
        layout: Option<LayoutArg>,
        #[arg(long, value_enum, default_value = "csv")]
        format: Format,
        /// Number of cam angles over the stroke.
        #[arg(long, default_value_t = 181)]
        points: usize,
        /// Throw direction (sets which way the gearhead loses).
        #[arg(long, value_enum, default_value = "normal-to-reverse")]
        direction: DirectionArg,
    },
    /// Simulate one throw and print its summary (and optionally every step as CSV).
    Throw {
        switch: String,
        #[arg(long, value_delimiter = ',')]
        working: Option<Vec<usize>>,
        #[arg(long, value_enum, default_value = "reverse")]
        to: Target,
        /// Time step, s.
        #[arg(long, default_value_t = 1e-3)]
        dt: f64,
        /// Write every step to this CSV file.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
    /// Reproduce the paper's case study: plots, CSV and REPORT.md.
    CaseStudy {
        #[arg(long, default_value = "case-study")]
        out: PathBuf,
    },
    /// List the shipped switch presets.
    Presets,
    /// Emulate a fleet of switches publishing telemetry over Zenoh in real time
    /// (or, with --offline, as fast as possible without a network).
    Emulate {
        #[arg(long, default_value_t = 3)]
        switches: usize,
        #[arg(long, default_value_t = 1)]
        sites: usize,
        /// Sample rate, Hz.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        /// Samples per batch.
        #[arg(long, default_value_t = 10)]
        batch: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, default_value = "case-study-mainline")]
        preset: String,
        /// Fault scenario (TOML).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Seconds between scheduled throws of each switch.
        #[arg(long, default_value_t = 10.0)]
        throw_interval: f64,
        #[arg(long, value_enum, default_value = "binary")]
        encoding: EncodingArg,
        /// Stop after this many seconds (default: run until Ctrl-C; offline: 60).
        #[arg(long)]
        duration: Option<f64>,
        /// Run in-process, faster than real time, and print a summary.
        #[arg(long)]
        offline: bool,
        #[command(flatten)]
        bus: BusArgs,
    },
    /// Record telemetry from Zenoh into an MCAP file.
    Record {
        #[arg(long, default_value = repoint_api::keys::ALL_TELEMETRY)]
        key: String,
        #[arg(long)]
        out: PathBuf,
        /// Stop after this many seconds (default: until Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        #[command(flatten)]
        bus: BusArgs,
    },
    /// Run emulated switches offline through fault cases and healthy throws, each
    /// feeding a twin, and print how fast and how rightly faults are named.
    Evaluate {
        /// The plan (see services/emulator/scenarios/evaluation.toml).
        plan: PathBuf,
        /// `markdown` (a table) or `json`.
        #[arg(long, default_value = "markdown", value_parser = ["markdown", "json"])]
        format: String,
    },
    /// Run the twin service (REST, Zenoh ingest, SQLite) until SIGINT or SIGTERM.
    Serve {
        /// TOML configuration; every key has a default (see deploy/repoint.toml).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The main job on embedded defaults: the service and an emulated fleet in one
    /// process, one switch developing a fault.
    Demo {
        #[arg(long, default_value_t = 3)]
        switches: usize,
        /// Stop after this many seconds (default: until Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        #[arg(long, default_value = "127.0.0.1:8080")]
        http: String,
        #[arg(long, default_value = "repoint-demo.sqlite")]
        database: PathBuf,
        /// Zenoh port on 127.0.0.1 the service listens on and the fleet connects to.
        #[arg(long, default_value_t = 7447)]
        zenoh_port: u16,
        /// The Rerun recording of every twin.
        #[arg(long, default_value = "repoint-demo.rrd")]
        rerun_save: PathBuf,
        /// Also stream to this Rerun viewer (default: the local viewer's address,
        /// if one is listening there).
        #[arg(long)]
        rerun_connect: Option<String>,
    },
    /// Show a stored throw against its reference (and, with --compare, another
    /// throw) in the Rerun viewer: every bearer's current, speed and cam torque
    /// against cam angle and time, as the REST `.../throws/{id}/curves` draws them.
    Curves {
        /// The service's database (read while it runs, or a copy).
        #[arg(long)]
        database: PathBuf,
        /// The switch, as `site/switch`.
        switch: String,
        /// The throw's id (from `.../throws`).
        throw: i64,
        /// Another throw's id to overlay.
        #[arg(long)]
        compare: Option<i64>,
        /// Write the recording to this `.rrd` file.
        #[arg(long, required_unless_present = "rerun_connect")]
        rerun_save: Option<PathBuf>,
        /// Stream to this viewer, e.g. rerun+http://127.0.0.1:9876/proxy.
        #[arg(long)]
        rerun_connect: Option<String>,
    },
    /// Publish a recording again with its original timing; or, with
    /// `--rerun-save`, run it through twins offline into a Rerun recording.
    Replay {
        file: PathBuf,
        /// Run the telemetry through twins offline, as fast as possible, and write
        /// their Rerun recording here (nothing is published).
        #[arg(long)]
        rerun_save: Option<PathBuf>,
        /// The switch definition the twins use with `--rerun-save` (preset or file).
        #[arg(long, default_value = "case-study-mainline")]
        switch: String,
        /// Replay speed factor (2 = twice as fast).
        #[arg(long, default_value_t = 1.0, conflicts_with = "fast")]
        speed: f64,
        /// As fast as possible.
        #[arg(long)]
        fast: bool,
        #[command(flatten)]
        bus: BusArgs,
    },
}

/// Where to meet the Zenoh network (defaults: loopback only, no multicast).
#[derive(clap::Args)]
struct BusArgs {
    /// Endpoints to listen on (default for emulate: tcp/127.0.0.1:7447; for record and replay: none).
    #[arg(long)]
    listen: Vec<String>,
    /// Endpoints to connect to (default for record and replay: tcp/127.0.0.1:7447).
    #[arg(long)]
    connect: Vec<String>,
}

impl BusArgs {
    /// The bus config, with `listen_by_default` saying which side of the default
    /// loopback link this command takes.
    fn config(&self, listen_by_default: bool) -> repoint_bus::BusConfig {
        let default = "tcp/127.0.0.1:7447".to_string();
        let (mut listen, mut connect) = (self.listen.clone(), self.connect.clone());
        if listen.is_empty() && connect.is_empty() {
            if listen_by_default {
                listen.push(default)
            } else {
                connect.push(default)
            }
        }
        repoint_bus::BusConfig {
            mode: "peer".into(),
            listen,
            connect,
            ..Default::default()
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum EncodingArg {
    Json,
    Binary,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Csv,
    Json,
}

#[derive(Clone, Copy, ValueEnum)]
enum LayoutArg {
    Offset,
    Y,
}

#[derive(Clone, Copy, ValueEnum)]
enum DirectionArg {
    NormalToReverse,
    ReverseToNormal,
}

#[derive(Clone, Copy, ValueEnum)]
enum Target {
    Normal,
    Reverse,
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Profile {
            switch,
            working,
            layout,
            format,
            points,
            direction,
        } => {
            let mut sw = load_switch(&switch)?;
            if let Some(l) = layout {
                let mut p = sw.params.clone();
                p.layout = match l {
                    LayoutArg::Offset => Layout::Offset,
                    LayoutArg::Y => Layout::Y,
                };
                sw = Switch::new(p)?;
            }
            let working = working_set(&sw, working)?;
            let dir = match direction {
                DirectionArg::NormalToReverse => Direction::NormalToReverse,
                DirectionArg::ReverseToNormal => Direction::ReverseToNormal,
            };
            if !(2..=100_000).contains(&points) {
                bail!("--points must be 2 to 100000, got {points}");
            }
            let prof = profile(&sw, &working, &stroke_angles(points), dir)?;
            match format {
                Format::Csv => print!("{}", prof.to_csv()),
                Format::Json => println!("{}", serde_json::to_string_pretty(&prof)?),
            }
        }
        Command::Throw {
            switch,
            working,
            to,
            dt,
            csv,
        } => {
            let sw = load_switch(&switch)?;
            let working = working_set(&sw, working)?;
            let mut sim = SwitchSim::new(sw, &working, dt)?;
            let to = match to {
                Target::Normal => LockState::Normal,
                Target::Reverse => LockState::Reverse,
            };
            if to == LockState::Normal {
                sim.rest_at(repoint_plant::cam::REVERSE_RAD);
            }
            let trace = Trace::record(&mut sim, to, 10.0);
            if let Some(path) = csv {
                repoint_report::write_text(&path, &trace.to_csv())?;
            }
            println!("{}", serde_json::to_string_pretty(&trace.summary)?);
        }
        Command::CaseStudy { out } => {
            let cs = CaseStudy::run(&presets::case_study())?;
            for f in cs.write(&out)? {
                println!("wrote {}", f.display());
            }
        }
        Command::Curves {
            database,
            switch,
            throw,
            compare,
            rerun_save,
            rerun_connect,
        } => {
            let Some((site, switch)) = switch.split_once('/') else {
                bail!("SWITCH `{switch}`: give it as site/switch, e.g. site-1/sw-002");
            };
            if !database.is_file() {
                bail!("--database `{}`: no such file", database.display());
            }
            let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
            let curves = rt.block_on(async {
                let store = repoint_twin::store::Store::open_read_only(&database).await?;
                if store.key_of(site, switch).await?.is_none() {
                    bail!(
                        "SWITCH `{site}/{switch}`: nothing of it stored in {}",
                        database.display()
                    );
                }
                match repoint_twin::curves::load(&store, site, switch, throw, compare).await {
                    Err(repoint_twin::curves::CurvesError::NotRecorded { field, id, .. }) => {
                        let arg = if field == "compare" { "--compare" } else { "THROW" };
                        bail!("{arg} {id}: {site}/{switch} has no throw {id} with its samples kept")
                    }
                    r => Ok(r?),
                }
            })?;
            // Said first: a viewer that does not take the recording must not lose it.
            print!("{}", repoint_view::curves::summary(&curves));
            let view = repoint_twin::view::ViewConfig {
                save: rerun_save.clone(),
                connect: rerun_connect,
                ..Default::default()
            };
            repoint_view::curves::show(&view, &curves)?;
            if let Some(path) = rerun_save {
                println!("wrote {}", path.display());
            }
        }
        Command::Presets => {
            for (name, _) in presets::PRESETS {
                println!("{name}");
            }
        }
        Command::Emulate {
            switches,
            sites,
            rate,
            batch,
            seed,
            preset,
            scenario,
            throw_interval,
            encoding,
            duration,
            offline,
            bus,
        } => {
            let cfg = FleetConfig {
                switches,
                sites,
                preset,
                rate_hz: rate,
                batch_samples: batch,
                seed,
                throw_interval_s: throw_interval,
                encoding: match encoding {
                    EncodingArg::Json => EncodingName::Json,
                    EncodingArg::Binary => EncodingName::Binary,
                },
                ..FleetConfig::default()
            };
            let scenario = match scenario {
                Some(path) => {
                    let text =
                        std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
                    Scenario::from_toml(&text).with_context(|| format!("{} refused", path.display()))?
                }
                None => Scenario::default(),
            };
            if offline {
                let seconds = duration.unwrap_or(60.0);
                let mut fleet = cfg.build(&scenario, repoint_emulator::fleet::OFFLINE_EPOCH_NS)?;
                let (mut batches, mut samples, mut events) = (0u64, 0u64, 0u64);
                let began = std::time::Instant::now();
                repoint_emulator::run_offline(
                    &mut fleet,
                    seconds,
                    cfg.rate_hz,
                    |b| {
                        batches += 1;
                        samples += b.samples.len() as u64;
                    },
                    |_| events += 1,
                )?;
                let wall = began.elapsed().as_secs_f64();
                println!(
                    "{switches} switches, {seconds} s emulated in {wall:.2} s ({:.0}x real time): {batches} batches, {samples} samples, {events} events",
                    seconds / wall
                );
                for sw in &fleet {
                    println!(
                        "{}/{}: {} throws, {:?}",
                        sw.site,
                        sw.id,
                        sw.throws(),
                        sw.sim().lock_state()
                    );
                }
            } else {
                let bus = bus.config(true);
                eprintln!("emulating {switches} switches on {:?}; Ctrl-C to stop", bus.listen);
                let stats = block_on(repoint_emulator::run_online(
                    &cfg,
                    &scenario,
                    &bus,
                    duration.map(Duration::from_secs_f64),
                    ctrl_c(),
                ))??;
                println!("{}", serde_json::to_string(&stats)?);
            }
        }
        Command::Record {
            key,
            out,
            duration,
            bus,
        } => {
            let bus = bus.config(false);
            eprintln!("recording `{key}` to {}; Ctrl-C to stop", out.display());
            let stats = block_on(record::record(
                &bus,
                &key,
                &out,
                duration.map(Duration::from_secs_f64),
                None,
                true,
                ctrl_c(),
            ))??;
            println!("{}", serde_json::to_string(&stats)?);
        }
        Command::Serve { config } => {
            init_logging();
            let cfg = match config {
                Some(path) => {
                    let text =
                        std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
                    repoint_twin::ServiceConfig::from_toml(&text)
                        .with_context(|| format!("{} refused", path.display()))?
                }
                None => repoint_twin::ServiceConfig::default(),
            };
            let view = start_view(&cfg.rerun)?;
            let sink = view.clone().map(|v| v as Arc<dyn repoint_twin::view::ViewSink>);
            let served = block_on(repoint_twin::serve_with(cfg, sink, shutdown_signal(), |addr| {
                eprintln!("repoint-twin serving http://{addr}/api/v1/switches");
            }));
            if let Some(v) = view {
                v.close();
            }
            served??;
        }
        Command::Demo {
            switches,
            duration,
            http,
            database,
            zenoh_port,
            rerun_save,
            rerun_connect,
        } => {
            init_logging();
            let rerun = repoint_twin::view::ViewConfig {
                save: Some(rerun_save.clone()),
                connect: rerun_connect.or_else(|| {
                    std::net::TcpStream::connect_timeout(&([127, 0, 0, 1], 9876).into(), Duration::from_millis(200))
                        .is_ok()
                        .then(|| "rerun+http://127.0.0.1:9876/proxy".to_string())
                }),
                ..Default::default()
            };
            let token = "demo-token-0123456789abcdef".to_string();
            let fleet = FleetConfig {
                switches,
                throw_interval_s: 5.0,
                ..FleetConfig::default()
            };
            let scenario = Scenario::from_toml(DEMO_SCENARIO)?;
            let cfg = repoint_twin::ServiceConfig {
                http_listen: http,
                database,
                auth_tokens: vec![repoint_twin::config::TokenEntry::Admin(token.clone())],
                bus: repoint_bus::BusConfig::listen_on(zenoh_port),
                rerun: rerun.clone(),
                switches: (0..switches)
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
            let demo_sink = view.clone().map(|v| v as Arc<dyn repoint_twin::view::ViewSink>);
            block_on(async move {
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
                let service = repoint_twin::serve_with(cfg, demo_sink, wait(stop_rx.clone()), |addr| {
                    eprintln!(
                        "repoint demo: service on http://{addr}, fleet of {switches} switches on Zenoh tcp/127.0.0.1:{zenoh_port}"
                    );
                    eprintln!(
                        "  sw-002 bearer 2 loses lubrication from its 9th throw (friction x2.5 over 4 throws); named in about a minute"
                    );
                    eprintln!("  try: curl -s http://{addr}/api/v1/switches");
                    eprintln!("  changes need: -H 'Authorization: Bearer {token}'");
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
                let (s, e, ()) = tokio::join!(service, emulator, stopper);
                s?;
                e?;
                anyhow::Ok(())
            })??;
            if let Some(v) = view {
                v.close();
                eprintln!(
                    "wrote {} (open it with `rerun {}`)",
                    rerun_save.display(),
                    rerun_save.display()
                );
            }
        }
        Command::Evaluate { plan, format } => {
            let plan = evaluate::load(&plan)?;
            let report = evaluate::evaluate(&plan)?;
            if format == "json" {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.table());
            }
            // On standard error: standard output is the report (JSON parses as is).
            if report.meets_targets() {
                eprintln!(
                    "targets met: every fault kind named rightly within 5 throws at its largest magnitude; no false alarm"
                );
            } else {
                bail!("targets NOT met (see the table)");
            }
        }
        Command::Replay {
            file,
            rerun_save: Some(out),
            switch,
            ..
        } => {
            let recorded = record::read(&file)?;
            let sw = load_switch(&switch)?;
            let cfg = repoint_twin::view::ViewConfig {
                save: Some(out.clone()),
                ..Default::default()
            };
            let stats = repoint_view::replay::replay(
                recorded
                    .iter()
                    .map(|r| (r.key.as_str(), r.encoding.as_str(), r.payload.as_slice())),
                &sw,
                &cfg,
            )?;
            eprintln!("wrote {}", out.display());
            println!("{}", serde_json::to_string(&stats)?);
        }
        Command::Replay {
            file, speed, fast, bus, ..
        } => {
            let bus = bus.config(false);
            let speed = if fast { None } else { Some(speed) };
            let stats = block_on(record::replay(&bus, &file, speed, true, Duration::from_millis(500)))??;
            println!("{}", serde_json::to_string(&stats)?);
        }
    }
    Ok(())
}

/// The Rerun sink a configuration asks for, if any.
fn start_view(cfg: &repoint_twin::view::ViewConfig) -> Result<Option<Arc<repoint_view::RerunSink>>> {
    if !cfg.enabled() {
        return Ok(None);
    }
    Ok(Some(repoint_view::RerunSink::start(cfg)?))
}

/// Zenoh needs a multi-threaded runtime.
fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread().enable_all().build()?)
}

/// Run `f` to completion on a fresh runtime, then shut the runtime down without
/// waiting on Zenoh's background threads (dropping it would wait for them forever).
fn block_on<T>(f: impl std::future::Future<Output = T>) -> Result<T> {
    let rt = runtime()?;
    let out = rt.block_on(f);
    rt.shutdown_timeout(Duration::from_secs(2));
    Ok(out)
}

async fn ctrl_c() {
    let _ = tokio::signal::ctrl_c().await;
}

/// SIGINT or SIGTERM.
async fn shutdown_signal() {
    #[cfg(unix)]
    {
        let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(s) => s,
            Err(_) => return ctrl_c().await,
        };
        tokio::select! { _ = ctrl_c() => {}, _ = term.recv() => {} }
    }
    #[cfg(not(unix))]
    ctrl_c().await;
}

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn,zenoh_ext=warn,sqlx=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// The demo's fault: sw-002 bearer 2 loses its lubrication once its twin has
/// learnt its baseline (throw 1 skipped, 2-7 learnt).
const DEMO_SCENARIO: &str = r#"
[[fault]]
switch = "sw-002"
bearer = 2
kind = "friction_rise"
start_throw = 8
ramp_throws = 4
magnitude = 2.5
"#;

/// A switch from a file path, or from a preset name if no such file exists.
fn load_switch(arg: &str) -> Result<Switch> {
    let path = Path::new(arg);
    if path.exists() {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        return Switch::from_toml(&text).with_context(|| format!("{} refused", path.display()));
    }
    if let Some(text) = presets::preset_text(arg) {
        return Ok(Switch::from_toml(text)?);
    }
    bail!("no switch file or preset named `{arg}` (presets: {})", preset_names())
}

fn preset_names() -> String {
    presets::PRESETS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// Bearer numbers from 1 on the command line, 0-based inside.
fn working_set(sw: &Switch, working: Option<Vec<usize>>) -> Result<Vec<usize>> {
    let Some(w) = working else { return Ok(sw.all_bearers()) };
    let n = sw.bearers.len();
    let mut out = Vec::with_capacity(w.len());
    for b in w {
        if b == 0 || b > n {
            bail!("--working: bearer {b} does not exist (bearers are numbered 1 to {n})");
        }
        if !out.contains(&(b - 1)) {
            out.push(b - 1);
        }
    }
    Ok(out)
}
