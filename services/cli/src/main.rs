//! `repoint`: the command line. It parses arguments and calls the libraries.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use repoint_plant::quasi_static::{Direction, profile, stroke_angles};
use repoint_plant::{Layout, LockState, Switch, SwitchSim, presets};
use repoint_report::{CaseStudy, Trace};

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
        Command::Presets => {
            for (name, _) in presets::PRESETS {
                println!("{name}");
            }
        }
    }
    Ok(())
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
