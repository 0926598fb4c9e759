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
use repoint_plant::cam::{CamHopperParams, END_STOP_GIVE_LIMIT_RAD};
use repoint_plant::quasi_static::{Direction, profile, stroke_angles};
use repoint_plant::{Layout, LockState, Switch, SwitchSim, presets};
use repoint_report::{CaseStudy, Trace};

mod demo;
mod quiet;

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
        /// Working bearers, numbered from 1, comma-separated, e.g. 1,3 (default: all).
        #[arg(long, value_delimiter = ',', value_parser = bearer_number)]
        working: Option<Vec<usize>>,
        /// Override the file's layout.
        #[arg(long)]
        layout: Option<LayoutArg>,
        /// Output format.
        #[arg(long, value_enum, default_value = "csv")]
        format: Format,
        /// Number of cam angles over the stroke, 2 to 100000.
        #[arg(long, default_value_t = 181)]
        points: usize,
        /// Throw direction (sets which way the gearhead loses).
        #[arg(long, value_enum, default_value = "normal-to-reverse")]
        direction: DirectionArg,
    },
    /// Simulate one throw and print its summary (and optionally every step as CSV).
    Throw {
        /// Switch file (TOML) or preset name (see `repoint presets`).
        switch: String,
        /// Working bearers, numbered from 1, comma-separated, e.g. 1,3 (default: all).
        #[arg(long, value_delimiter = ',', value_parser = bearer_number)]
        working: Option<Vec<usize>>,
        /// The position to throw to (it starts from the other).
        #[arg(long, value_enum, default_value = "reverse")]
        to: Target,
        /// Output time step, s, up to 0.1: a step longer than the model's stable
        /// step (the drive's 1 ms control period) is cut into sub-steps.
        #[arg(long, default_value_t = 1e-3)]
        dt: f64,
        /// Write every step to this CSV file.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
    /// Reproduce the paper's case study: plots, CSV and REPORT.md.
    CaseStudy {
        /// Directory to write into (created if missing).
        #[arg(long, default_value = "case-study")]
        out: PathBuf,
    },
    /// List the shipped switch presets, a line each.
    Presets,
    /// Emulate a fleet of switches publishing telemetry over Zenoh in real time
    /// (or, with --offline, as fast as possible without a network).
    Emulate {
        /// Number of switches, 1 to 10000 (ids sw-001, sw-002, ...).
        #[arg(long, default_value_t = 3)]
        switches: usize,
        /// Number of sites the switches are spread over (site-1, site-2, ...).
        #[arg(long, default_value_t = 1)]
        sites: usize,
        /// Sample rate, Hz.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        /// Samples per published batch.
        #[arg(long, default_value_t = 10)]
        batch: usize,
        /// Seed of the sensor noise and the switches' spread.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Switch preset every emulated switch uses (see `repoint presets`).
        #[arg(long, default_value = "case-study-mainline")]
        preset: String,
        /// Fault scenario (TOML), e.g. services/emulator/scenarios/every-fault.toml.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Seconds between scheduled throws of each switch.
        #[arg(long, default_value_t = 10.0)]
        throw_interval: f64,
        /// Telemetry encoding on the wire.
        #[arg(long, value_enum, default_value = "binary")]
        encoding: EncodingArg,
        /// Stop after this many seconds (default: run until Ctrl-C; offline: 60).
        #[arg(long)]
        duration: Option<f64>,
        /// Run in-process, faster than real time, and print a summary.
        #[arg(long)]
        offline: bool,
        /// Seconds between progress lines on standard error (0: none).
        #[arg(long, default_value_t = 10.0)]
        progress: f64,
        #[command(flatten)]
        bus: BusArgs,
    },
    /// Record telemetry and events from Zenoh into an MCAP file.
    Record {
        /// Key expressions to record (repeatable; default: every switch's
        /// telemetry and events).
        #[arg(long = "key", default_values_t = [repoint_api::keys::ALL_TELEMETRY.to_string(), repoint_api::keys::ALL_EVENTS.to_string()])]
        keys: Vec<String>,
        /// The MCAP file to write.
        #[arg(long)]
        out: PathBuf,
        /// Stop after this many seconds (default: until Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        /// Fail (exit 1, no file) if nothing is heard within this many seconds.
        #[arg(long, default_value_t = 10.0)]
        heard_within: f64,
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
    /// process, one switch developing a fault. Starts fresh each time unless
    /// --resume is given.
    Demo(demo::Args),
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
        /// The MCAP recording (from `repoint record`).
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

/// The link as a person reads it: `listening on tcp/...`, `connecting to tcp/...`.
trait Describe {
    fn describe(&self) -> String;
}

impl Describe for repoint_bus::BusConfig {
    fn describe(&self) -> String {
        let mut parts = Vec::new();
        if !self.listen.is_empty() {
            parts.push(format!("listening on {}", self.listen.join(", ")));
        }
        if !self.connect.is_empty() {
            parts.push(format!("connecting to {}", self.connect.join(", ")));
        }
        if parts.is_empty() {
            parts.push("on no link".into());
        }
        parts.join(", ")
    }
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

/// A line on standard output. A reader that went away (`| head`) ends the
/// command quietly (see `main`), rather than a panic on the broken pipe.
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($t)*)?
    }};
}

/// Text on standard output, as it is (no newline added).
macro_rules! out_raw {
    ($text:expr) => {{
        use std::io::Write as _;
        std::io::stdout().lock().write_all($text.as_bytes())?
    }};
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Whether `e` is standard output closed by its reader.
fn broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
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
                Format::Csv => out_raw!(prof.to_csv()),
                Format::Json => out!("{}", serde_json::to_string_pretty(&prof)?),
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
            let bearers = sw.bearers.len();
            let working = working_set(&sw, working)?;
            let mut sim = SwitchSim::new(sw, &working, dt).map_err(|e| match e.field.as_str() {
                "dt_s" => anyhow::anyhow!("--dt: {}", e.reason),
                _ => e.into(),
            })?;
            // Opened once the inputs are good (a refused run leaves a file as it
            // was) and before the run, so that a path it cannot write fails at once.
            let csv = csv
                .map(|path| {
                    std::fs::File::create(&path)
                        .map(|file| (path.clone(), file))
                        .with_context(|| format!("--csv: cannot write {}", path.display()))
                })
                .transpose()?;
            let to = match to {
                Target::Normal => LockState::Normal,
                Target::Reverse => LockState::Reverse,
            };
            if to == LockState::Normal {
                sim.rest_at(repoint_plant::cam::REVERSE_RAD);
            }
            let timeout_s = sim.throw_timeout_s();
            let chosen_substep_s = sim.substep_s();
            let mut start = sim.clone();
            let start_s = start.time_s();
            // Every step is kept only for the CSV.
            let (summary, trace, refined) = sim.run_resolving_ledger(|sim| {
                if csv.is_some() {
                    let trace = Trace::record(sim, to, timeout_s);
                    (trace.summary.clone(), Some(trace))
                } else {
                    (sim.run_throw(to, timeout_s, |_| {}), None)
                }
            });
            if let (Some((path, mut file)), Some(trace)) = (csv, trace) {
                use std::io::Write;
                file.write_all(trace.to_csv().as_bytes())
                    .with_context(|| format!("--csv: cannot write {}", path.display()))?;
            }
            start.refine_substeps(refined);
            if refined > 1 && summary.failure.is_none() {
                eprintln!(
                    "note: at {} ms sub-steps the energy ledger did not close (impacts the step does not resolve, as where cams crash into their grooves): the throw was taken at {} ms (substep_ms)",
                    ms(chosen_substep_s),
                    ms(sim.substep_s())
                );
            }
            if let Some(f) = &summary.failure {
                // A cam that crashed into its groove is the likelier cause than the step.
                let overrun = summary.overrun_bearers();
                let ran_in = if overrun.is_empty() {
                    String::new()
                } else {
                    let x = |(_, got, planned): &(usize, f64, f64)| got / planned;
                    let (lo, hi) =
                        (overrun.iter().map(x)).fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
                    let which: Vec<String> = overrun.iter().map(|(b, ..)| b.to_string()).collect();
                    let who = match which.as_slice() {
                        [one] => format!("bearer {one}'s cam"),
                        many => format!("the cams of bearers {}", many.join(", ")),
                    };
                    let how_fast = if format!("{lo:.1}") == format!("{hi:.1}") {
                        format!("{hi:.1}x")
                    } else {
                        format!("{lo:.1} to {hi:.1}x")
                    };
                    if refined > 1 {
                        // At a step that does not close the books the run-in may be the
                        // step's as much as the drive's.
                        format!(
                            "; and {who} came into the lock zone at {how_fast} the trajectory's speed there at that sub-step: the throw may be too fast for the drive (control.throw_time_s), or the step too long for it (a --dt below that sub-step tells them apart)"
                        )
                    } else {
                        format!(
                            "; and {who} came into the lock zone at {how_fast} the trajectory's speed there: the throw is too fast for the drive (control.throw_time_s)"
                        )
                    }
                };
                // A drive held at its limits for much of the run had stalled, fought
                // the rail or fallen behind before the failure: likelier the cause.
                let limits = drive_limits(&sim, &summary, sim.time_s() - start_s);
                let refined = if refined > 1 {
                    format!(
                        " (taken again at sub-steps down to {} ms, {refined}x shorter than chosen)",
                        ms(sim.substep_s())
                    )
                } else {
                    String::new()
                };
                bail!("the simulation failed, so this is not a throw: {f}{refined}{ran_in}{limits}");
            }
            // Peaks of a throw that did not lock are not a throw's to check.
            let locked = summary.duration_s.is_some();
            let check = if locked {
                // The finer runs are the more accurate: where they fail, this
                // step's numbers have no support.
                let c = start.check_peaks(&summary, timeout_s).map_err(|e| {
                    anyhow::anyhow!(
                        "the simulation failed, so this is not a throw: {e}; its numbers do not hold at this step either (take a --dt below the failed check's sub-step)"
                    )
                })?;
                // A lock the finer steps do not reach is not a throw's result at all.
                if !c.lock_resolved() {
                    bail!(
                        "the throw locked at this step but not at one or both of {}x and {}x shorter sub-steps (down to {} ms), so its lock is not a result: the step does not resolve the throw (take a --dt at or below {} ms to see what it does, and check the drive's gains: control.speed_kp_a_s_per_rad, speed_ki_a_per_rad, position_gain_per_s)",
                        repoint_plant::sim::STEP_CHECK_FACTOR,
                        repoint_plant::sim::STEP_CHECK_FACTOR * repoint_plant::sim::STEP_CHECK_FACTOR,
                        ms(c.check_step_s),
                        ms(c.check_step_s)
                    );
                }
                Some(c)
            } else {
                None
            };
            let report = ThrowReport::new(&summary, bearers, &working, check.as_ref(), sim.substep_s());
            out!("{}", serde_json::to_string_pretty(&report)?);
            match &check {
                Some(c) if !c.converged => eprintln!(
                    "warning: the peaks are not resolved by this step: bearer {}'s (torque or current) is off by about {:.0} % (estimated from the same throw at 4x and 16x shorter sub-steps, down to {:.4} ms), as at an impact where the backlash flanks meet; take a smaller --dt (peaks_converged is false)",
                    c.worst_bearer,
                    100.0 * c.worst_relative_error,
                    c.check_step_s * 1e3
                ),
                _ => {}
            }
            if let Some(c) = check
                .as_ref()
                .filter(|c| !c.energy_converged() || !c.duration_converged())
            {
                let off = |what: &str, e: f64, unknown: &str| {
                    if e.is_finite() {
                        format!("{what} is off by about {:.0} %", 100.0 * e)
                    } else {
                        format!("{what} is not resolved ({unknown})")
                    }
                };
                let (mut parts, mut flags) = (Vec::new(), Vec::new());
                if !c.energy_converged() {
                    parts.push(off(
                        "the electrical energy",
                        c.energy_relative_error,
                        "not a number at a finer step",
                    ));
                    flags.push("energy_converged");
                }
                if !c.duration_converged() {
                    // Finite: a finer run that did not lock failed the throw above.
                    parts.push(off("the lock time", c.duration_relative_error, ""));
                    flags.push("duration_converged");
                }
                eprintln!(
                    "warning: this step does not resolve the throw: {} (estimated from the same throw at {}x and {}x shorter sub-steps), as where drives fight or cams crash into their grooves; take a smaller --dt ({} false)",
                    parts.join(" and "),
                    repoint_plant::sim::STEP_CHECK_FACTOR,
                    repoint_plant::sim::STEP_CHECK_FACTOR * repoint_plant::sim::STEP_CHECK_FACTOR,
                    flags.join(" and ")
                );
            }
            if let Some((fine, finest)) = check.as_ref().and_then(|c| c.overrun_at_finer.as_ref()) {
                let list = |b: &[usize]| match b {
                    [] => "none".to_string(),
                    b => b.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(", "),
                };
                let here: Vec<usize> = summary.overrun_bearers().iter().map(|o| o.0).collect();
                eprintln!(
                    "warning: whether the drive held the cams to their trajectory is not resolved by this step: cams came in at over twice the planned speed on bearers {} here, on {} at a 4x and on {} at a 16x shorter step; take a smaller --dt (held_to_trajectory is null)",
                    list(&here),
                    list(fine),
                    list(finest)
                );
            }
            // Only where the report gives a verdict: locked, and the finer steps agree.
            let verdict = report.held_to_trajectory.is_some();
            for (bearer, got, planned) in summary.overrun_bearers().into_iter().filter(|_| verdict) {
                eprintln!(
                    "warning: bearer {bearer}'s cam came into its lock zone at {got:.2} rad/s against the planned {planned:.2} (the trajectory's, at least {:.0} % of its peak): the drive did not hold it to its trajectory (the rail, or its momentum after the drive went idle, ran it in)",
                    100.0 * repoint_plant::sim::PLANNED_LOCK_SPEED_FLOOR
                );
            }
            if let Some(d) = summary.duration_s {
                let limit_a = sim.switch().params.drive.current_limit_a;
                for (bearer, t_s) in summary.current_limited_bearers(d) {
                    eprintln!(
                        "warning: bearer {bearer}'s drive stood at its {limit_a} A current limit for {t_s:.2} s of the {d:.2} s throw: it was short of torque for much of it (a load at the edge of the drive, or drives fighting through the rail: see `repoint profile`)"
                    );
                }
                let supply_v = sim.supply_voltage_v();
                for (bearer, t_s) in summary.voltage_limited_bearers(d) {
                    eprintln!(
                        "warning: bearer {bearer}'s drive stood at its {supply_v} V supply for {t_s:.2} s of the {d:.2} s throw: the motor was short of speed for the trajectory (control.throw_time_s against drive.supply_voltage_v and the gear ratio)"
                    );
                }
            }
            // Locked cams with the toe open are a failed throw: the route is not set,
            // so a script reading only the exit code must not see success.
            if let (false, Some(gap)) = (summary.sets_route(), summary.toe_gap_m) {
                bail!(
                    "the cams locked, but the rail's toe stands {:.1} mm from its route, beyond the {:.1} mm at which the route counts as set (sets_route is false), so the throw did not set the route: beyond the last hopper seated under it the rail runs straight, short of its route (bearer positions against rail.length_m)",
                    1e3 * gap,
                    1e3 * repoint_plant::switch::TOE_GAP_TOLERANCE_M
                );
            }
            if !locked {
                // Which cams are short of the target and where, and the drives' limits:
                // a stall reads differently from a bounce.
                let short: Vec<String> = (sim.supports().working.iter())
                    .filter(|&&w| !sim.switch().bearers[w].cam.seated(sim.bearers()[w].cam_angle_rad, to))
                    .map(|&w| {
                        let cam = &sim.switch().bearers[w].cam;
                        let theta = sim.bearers()[w].cam_angle_rad;
                        // `+ 0.0` after rounding: a cam a hair below 0 reads 0.00, not -0.00.
                        let angle_rad = (theta * 100.0).round() / 100.0 + 0.0;
                        if cam.lock_state(theta) == to {
                            format!(
                                "bearer {}'s cam ended at {angle_rad:.2} rad, {:.3} rad past its groove, further than an end stop gives ({} rad at most): its end stop gave that far under the load (cam.end_stop_stiffness_nm_per_rad)",
                                w + 1,
                                CamHopperParams::past_groove_rad(theta, to),
                                cam.lock_tolerance_rad.max(END_STOP_GIVE_LIMIT_RAD)
                            )
                        } else {
                            format!(
                                "bearer {}'s cam ended at {angle_rad:.2} rad, {:.3} rad short of its groove (its lock zone is {} rad)",
                                w + 1,
                                -CamHopperParams::past_groove_rad(theta, to),
                                cam.lock_tolerance_rad
                            )
                        }
                    })
                    .collect();
                let short = if short.is_empty() {
                    "every cam ended in the lock zone but still moving".to_string()
                } else {
                    short.join("; ")
                };
                let limits = drive_limits(&sim, &summary, sim.time_s() - start_s);
                bail!(
                    "did not lock and come to rest within {timeout_s:.2} s (1.5 x control.throw_time_s, its settling time and 1 s): {short}{limits}"
                );
            }
        }
        Command::CaseStudy { out } => {
            let cs = CaseStudy::run(&presets::case_study())?;
            for f in cs.write(&out)? {
                out!("wrote {}", f.display());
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
            let sw: repoint_api::SwitchRef = switch
                .parse()
                .map_err(|e: repoint_api::ApiError| anyhow::anyhow!("SWITCH `{switch}`: {}", e.detail))?;
            let (site, switch) = (sw.site.as_str(), sw.switch.as_str());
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
                match repoint_twin::curves::load(&store, &sw, throw, compare).await {
                    Err(repoint_twin::curves::CurvesError::NotRecorded { field, id, .. }) => {
                        let arg = if field == "compare" { "--compare" } else { "THROW" };
                        bail!("{arg} {id}: {site}/{switch} has no throw {id} with its samples kept")
                    }
                    r => Ok(r?),
                }
            })?;
            // Said first: a viewer that does not take the recording must not lose it.
            out_raw!(repoint_view::curves::summary(&curves));
            let view = repoint_twin::view::ViewConfig {
                save: rerun_save.clone(),
                connect: rerun_connect,
                ..Default::default()
            };
            repoint_view::curves::show(&view, &curves)?;
            if let Some(path) = rerun_save {
                out!("wrote {}", path.display());
            }
        }
        Command::Presets => {
            for p in presets::PRESETS {
                let sw = Switch::from_toml(p.text)?;
                out!(
                    "{:<22} {}: {} bearer{}, {:.1} m of movable rail, {} layout, {:.1} s throw",
                    p.name,
                    p.about,
                    sw.bearers.len(),
                    if sw.bearers.len() == 1 { "" } else { "s" },
                    sw.params.rail.movable_length_m,
                    format!("{:?}", sw.params.layout).to_lowercase(),
                    sw.params.control.throw_time_s
                );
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
            progress,
            bus,
        } => {
            if !(progress.is_finite() && progress >= 0.0) {
                bail!("--progress: seconds between lines, 0 for none; got {progress}");
            }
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
                progress_s: (progress > 0.0).then_some(progress),
                ..FleetConfig::default()
            };
            cfg.validate().map_err(|e| flag_error(e, EMULATE_FLAGS))?;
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
                out!(
                    "{switches} switches, {seconds} s emulated in {wall:.2} s ({:.0}x real time): {batches} batches, {samples} samples, {events} events",
                    seconds / wall
                );
                for sw in &fleet {
                    out!(
                        "{}/{}: {} throws, {}",
                        sw.site,
                        sw.id,
                        sw.throws(),
                        format!("{:?}", sw.sim().lock_state()).to_lowercase()
                    );
                }
            } else {
                init_logging();
                let bus = bus.config(true);
                eprintln!("emulating {switches} switches, {}; Ctrl-C to stop", bus.describe());
                let stats = block_on(repoint_emulator::run_online(
                    &cfg,
                    &scenario,
                    &bus,
                    duration.map(Duration::from_secs_f64),
                    ctrl_c(),
                ))??;
                out!("{}", serde_json::to_string(&stats)?);
            }
        }
        Command::Record {
            keys,
            out,
            duration,
            heard_within,
            bus,
        } => {
            if !(heard_within.is_finite() && heard_within > 0.0) {
                bail!("--heard-within: seconds, > 0; got {heard_within}");
            }
            let bus = bus.config(false);
            eprintln!(
                "recording {} to {} ({}); Ctrl-C to stop",
                keys.join(", "),
                out.display(),
                bus.describe()
            );
            let opts = record::RecordOptions {
                keys,
                duration: duration.map(Duration::from_secs_f64),
                max_messages: None,
                heard_within: Some(Duration::from_secs_f64(heard_within)),
                progress: true,
            };
            let stats = block_on(record::record(&bus, &out, &opts, ctrl_c()))?
                .map_err(|e| flag_error(e, &[("keys", "--key")]))?;
            eprintln!("wrote {} ({})", out.display(), size_of(&out));
            out!("{}", serde_json::to_string(&stats)?);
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
        Command::Demo(args) => demo::run(args)?,
        Command::Evaluate { plan, format } => {
            let plan = evaluate::load(&plan)?;
            let report = evaluate::evaluate(&plan)?;
            if format == "json" {
                out!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                out_raw!(report.table());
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
            eprintln!("wrote {} ({})", out.display(), size_of(&out));
            out!("{}", serde_json::to_string(&stats)?);
        }
        Command::Replay {
            file, speed, fast, bus, ..
        } => {
            let bus = bus.config(false);
            let speed = if fast { None } else { Some(speed) };
            let stats = block_on(record::replay(&bus, &file, speed, true, Duration::from_millis(500)))??;
            out!("{}", serde_json::to_string(&stats)?);
        }
    }
    Ok(())
}

/// `repoint throw`'s summary, rounded to what the model resolves: ms of time,
/// 0.1 J, 0.1 N·m, 0.01 A, speeds to three figures; a bearer that is not working, or whose cam never
/// left its starting groove, has no torque peaks (null), not zeros.
#[derive(serde::Serialize)]
struct ThrowReport {
    to: LockState,
    /// From command to every working bearer locked, s; null if it did not lock
    /// and come to rest there.
    duration_s: Option<f64>,
    electrical_energy_j: f64,
    /// Whether every peak torque and current agrees within 2 % (estimated error) with the
    /// limit of the same throw at 4x and 16x shorter steps (where either of those
    /// fails, so does this throw); null if the throw did not lock.
    peaks_converged: Option<bool>,
    /// The same for the electrical energy and for the lock time.
    energy_converged: Option<bool>,
    duration_converged: Option<bool>,
    /// Whether every cam came into its lock zone within twice the trajectory's
    /// speed there (`lock_speed_rad_s` against `planned_lock_speed_rad_s`); null
    /// if it did not lock.
    held_to_trajectory: Option<bool>,
    /// Once locked, how far the rail's toe stands from its route, mm, and whether
    /// that is within the 3.5 mm of `TOE_GAP_TOLERANCE_M` (bearers that stop
    /// short of the toe leave it open); null if it did not lock.
    toe_gap_mm: Option<f64>,
    sets_route: Option<bool>,
    /// The model's sub-step the throw was taken at, ms: `--dt`'s, cut where the
    /// stiff modes need it or where the energy ledger did not close at that.
    substep_ms: f64,
    bearers: Vec<BearerReport>,
}

#[derive(serde::Serialize)]
struct BearerReport {
    bearer: usize,
    working: bool,
    /// In the direction of travel: what the drive delivered.
    peak_cam_torque_nm: Option<f64>,
    /// Against it: where the rail drove the cam and the drive held it back.
    peak_braking_torque_nm: Option<f64>,
    peak_current_a: Option<f64>,
    /// How long its drive's current stood at its limit, s: over a tenth of the
    /// throw, a warning says the drive was short of torque.
    at_current_limit_s: Option<f64>,
    /// How long its drive's voltage stood at the supply while throwing, s: over a
    /// tenth of the throw, a warning says the motor was short of speed.
    at_supply_voltage_s: Option<f64>,
    /// The cam's speed coming into its lock zone, and the trajectory's there: far
    /// above it, the drive did not hold the cam back.
    lock_speed_rad_s: Option<f64>,
    planned_lock_speed_rad_s: Option<f64>,
}

impl ThrowReport {
    fn new(
        s: &repoint_plant::sim::ThrowSummary,
        bearers: usize,
        working: &[usize],
        check: Option<&repoint_plant::PeakCheck>,
        substep_s: f64,
    ) -> Self {
        let round = |v: f64, decimals: i32| {
            let k = 10f64.powi(decimals);
            // `+ 0.0` turns a rounded -0 into 0.
            (v * k).round() / k + 0.0
        };
        Self {
            to: s.to,
            duration_s: s.duration_s.map(|d| round(d, 3)),
            electrical_energy_j: round(s.electrical_energy_j, 1),
            peaks_converged: check.map(|c| c.converged),
            energy_converged: check.map(|c| c.energy_converged()),
            duration_converged: check.map(|c| c.duration_converged()),
            // No verdict where the finer steps reach another.
            held_to_trajectory: s
                .duration_s
                .filter(|_| check.is_none_or(|c| c.overrun_at_finer.is_none()))
                .map(|_| s.overrun_bearers().is_empty()),
            toe_gap_mm: s.toe_gap_m.map(|g| round(1e3 * g, 1)),
            sets_route: s.toe_gap_m.map(|_| s.sets_route()),
            substep_ms: ms(substep_s),
            bearers: (0..bearers)
                .map(|b| {
                    let w = working.contains(&b);
                    // A cam never off its starting groove has no peaks on the stroke.
                    let on_stroke = w && s.on_stroke.get(b).copied().unwrap_or(true);
                    BearerReport {
                        bearer: b + 1,
                        working: w,
                        peak_cam_torque_nm: on_stroke
                            .then(|| s.peak_cam_torque_nm.get(b).map(|v| round(*v, 1)))
                            .flatten(),
                        peak_braking_torque_nm: on_stroke
                            .then(|| s.peak_braking_torque_nm.get(b).map(|v| round(*v, 1)))
                            .flatten(),
                        peak_current_a: w.then(|| s.peak_current_a.get(b).map(|v| round(*v, 2))).flatten(),
                        at_current_limit_s: w.then(|| s.at_current_limit_s.get(b).map(|v| round(*v, 3))).flatten(),
                        at_supply_voltage_s: w.then(|| s.at_supply_voltage_s.get(b).map(|v| round(*v, 3))).flatten(),
                        lock_speed_rad_s: s.lock_speed_rad_s.get(b).copied().flatten().map(significant),
                        planned_lock_speed_rad_s: w
                            .then(|| s.planned_lock_speed_rad_s.get(b).copied().map(significant))
                            .flatten(),
                    }
                })
                .collect(),
        }
    }
}

/// Three significant figures: a lock speed of a slow throw (0.0049 rad/s at 60 s)
/// reads as a number, not as 0.005 or 0.
fn significant(v: f64) -> f64 {
    repoint_plant::error::round_to_figures(v, 3)
}

/// The flags of `emulate` by the configuration field they set, so an error
/// names what the user typed.
const EMULATE_FLAGS: &[(&str, &str)] = &[
    ("switches", "--switches"),
    ("sites", "--sites"),
    ("rate_hz", "--rate"),
    ("batch_samples", "--batch"),
    ("throw_interval_s", "--throw-interval"),
    ("preset", "--preset"),
];

/// An emulator configuration error, named by the flag that set the field.
fn flag_error(e: repoint_emulator::EmulatorError, flags: &[(&str, &str)]) -> anyhow::Error {
    if let repoint_emulator::EmulatorError::Config { field, reason } = &e
        && let Some((_, flag)) = flags.iter().find(|(f, _)| f == field)
    {
        return anyhow::anyhow!("{flag}: {reason}");
    }
    e.into()
}

/// A file's size for a person: `12.3 MB`, or why there is none.
fn size_of(path: &Path) -> String {
    match std::fs::metadata(path) {
        Ok(m) => format!("{:.1} MB", m.len() as f64 / 1e6),
        Err(e) => format!("no file: {e}"),
    }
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
    use tracing_subscriber::Layer as _;
    use tracing_subscriber::layer::SubscriberExt as _;
    use tracing_subscriber::util::SubscriberInitExt as _;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn,zenoh_ext=warn,sqlx=warn"));
    let _ = tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                .event_format(quiet::Quiet(tracing_subscriber::fmt::format()))
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
                .with_writer(std::io::stderr)
                .with_filter(filter),
        )
        .try_init();
}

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
    bail!("no switch file or preset named `{arg}` (presets: {})", presets::names())
}

/// A sub-step in ms to the nanosecond, as the report and its messages give it.
fn ms(t_s: f64) -> f64 {
    (t_s * 1e9).round() / 1e6 + 0.0
}

/// The drives held at their current limit or their supply voltage for more than
/// `AT_LIMIT_SHARE` of a run that did not make a throw (`ran_s` long), as a
/// clause of its error: which, how long, and what it says of the cause.
fn drive_limits(sim: &SwitchSim, summary: &repoint_plant::ThrowSummary, ran_s: f64) -> String {
    let clause = |limited: Vec<(usize, f64)>, what: String, meaning: &str| {
        if limited.is_empty() {
            return String::new();
        }
        let who: Vec<String> = (limited.iter())
            .map(|(b, t)| format!("bearer {b}'s for {t:.2} s"))
            .collect();
        format!(
            "; of the {ran_s:.2} s it ran, drives stood at their {what} ({}): {meaning}",
            who.join(", ")
        )
    };
    let drive = &sim.switch().params.drive;
    clause(
        summary.current_limited_bearers(ran_s),
        format!("{} A current limit", drive.current_limit_a),
        "the load is at or beyond the drive's torque (see `repoint profile`)",
    ) + &clause(
        summary.voltage_limited_bearers(ran_s),
        format!("{} V supply", sim.supply_voltage_v()),
        "the motor was short of speed for the trajectory (control.throw_time_s against drive.supply_voltage_v and the gear ratio)",
    )
}

/// One bearer number of `--working`, spaces around it allowed (`1, 3`).
fn bearer_number(s: &str) -> Result<usize, String> {
    if s.trim().is_empty() {
        // `1,,3`: clap hands over the empty piece between the commas.
        return Err(
            "an empty bearer number (two commas, or one at an end?): bearers are numbered from 1, e.g. 1,3".into(),
        );
    }
    s.trim().parse().map_err(|_| {
        format!(
            "`{}` is not a bearer number (bearers are numbered from 1, e.g. 1,3)",
            s.trim()
        )
    })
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
        // A bearer given twice is most likely a typo for another one.
        if out.contains(&(b - 1)) {
            bail!("--working: bearer {b} is given twice (each working bearer once, e.g. 1,3)");
        }
        out.push(b - 1);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory as _;

    /// Every argument of every command says what it is (its unit where it has one;
    /// clap adds the default).
    #[test]
    fn every_argument_has_help() {
        let cli = super::Cli::command();
        let mut missing = Vec::new();
        for cmd in cli.get_subcommands() {
            for arg in cmd.get_arguments() {
                if arg.get_help().is_none() && !matches!(arg.get_id().as_str(), "help" | "version") {
                    missing.push(format!("{} {}", cmd.get_name(), arg.get_id()));
                }
            }
        }
        assert!(missing.is_empty(), "no help text: {missing:?}");
    }

    /// Lock speeds keep three figures at any size.
    #[test]
    fn speeds_keep_three_significant_figures() {
        assert_eq!(super::significant(0.004_936), 0.004_94);
        assert_eq!(super::significant(0.583_49), 0.583);
        assert_eq!(super::significant(12.345), 12.3);
        assert_eq!(super::significant(0.0), 0.0);
    }

    /// `--working` takes each bearer once and only bearers that exist.
    #[test]
    fn working_set_refuses_a_bearer_given_twice_or_missing() {
        let sw = repoint_plant::presets::case_study();
        assert_eq!(super::working_set(&sw, Some(vec![3, 1])).expect("valid"), vec![2, 0]);
        let twice = super::working_set(&sw, Some(vec![1, 1])).expect_err("duplicate");
        assert!(twice.to_string().contains("bearer 1 is given twice"), "{twice}");
        let missing = super::working_set(&sw, Some(vec![4])).expect_err("no bearer 4");
        assert!(missing.to_string().contains("bearers are numbered 1 to 3"), "{missing}");
        let empty = super::bearer_number(" ").expect_err("`1,,3`");
        assert!(empty.contains("empty bearer number"), "{empty}");
        assert_eq!(super::bearer_number(" 2 "), Ok(2));
    }
}
