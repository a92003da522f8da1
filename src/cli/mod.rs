//! The `gridnav` command line: one file per command, `input` for what they share. Every
//! command calls into the library; errors end in `main` as one line on stderr and an exit code
//! from [`exit_code`] (2 for bad input, 1 otherwise).

mod bench;
mod compare;
mod eval;
mod info;
mod input;
mod maps;
mod plan;
mod render;
mod sweep;
mod train;

use anyhow::Result;
use clap::{Parser, Subcommand};
use gridnav::agent::AgentError;
use gridnav::map;

#[derive(Parser)]
#[command(name = "gridnav", version, about = "GRU-DDQN path planners on 2-D grid maps, trained with WGSL compute shaders")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// List the wgpu adapters, the device `auto` would choose, and its limits and features.
    Info(info::InfoArgs),
    /// Plan paths on a map (exact A*), from a scenario file or a given start and goal.
    Plan(plan::PlanArgs),
    /// Generate and check maps.
    Maps {
        #[command(subcommand)]
        what: maps::MapsCommand,
    },
    /// Draw a map with paths to a PNG.
    Render(render::RenderArgs),
    /// Train a GRU-DDQN (or DDQN) planner; writes a run folder (the main job).
    #[command(allow_negative_numbers = true)]
    Train(Box<train::TrainArgs>),
    /// Greedy rollouts of a trained planner, scored against A* and the reward optimum.
    Eval(eval::EvalArgs),
    /// A*, ACO, DDQN and GRU-DDQN on every map with K seeds: tables and figures.
    Compare(compare::CompareArgs),
    /// Sweeps: many training runs from one sweep file (seeds x config values x maps x models),
    /// on this machine's cores or as a Slurm job array, merged into one table.
    Sweep {
        #[command(subcommand)]
        what: sweep::SweepCommand,
    },
    /// Benchmarks (speed is measured here, never in tests; each prints a table, or one JSON object per measurement with --json).
    Bench {
        #[command(subcommand)]
        what: bench::BenchWhat,
    },
}

/// Run the parsed command (`matches` tells which config flags were given on the command line).
pub fn run(cli: Cli, matches: &clap::ArgMatches) -> Result<()> {
    match cli.command {
        Command::Train(args) => train::run(*args, matches.subcommand_matches("train").expect("train matches")),
        Command::Eval(args) => eval::run(args),
        Command::Compare(args) => compare::run(args),
        Command::Info(args) => info::run(args),
        Command::Plan(args) => plan::run(args),
        Command::Maps { what } => maps::run(what),
        Command::Render(args) => render::run(args),
        Command::Sweep { what } => sweep::run(what),
        Command::Bench { what } => bench::run(what),
    }
}

/// 2 for bad input (maps, scenarios, queries, arguments, configs, checkpoints), 1 for everything else.
pub fn exit_code(e: &anyhow::Error) -> i32 {
    let input = e.chain().any(|c| {
        c.downcast_ref::<map::MapError>().is_some()
            || c.downcast_ref::<gridnav::plan::PlanError>().is_some()
            || c.downcast_ref::<input::BadInput>().is_some()
            || c.downcast_ref::<gridnav::agent::ConfigError>().is_some()
            || c.downcast_ref::<gridnav::agent::checkpoint::CheckpointError>().is_some_and(|e| e.is_bad_input())
            || match c.downcast_ref::<AgentError>() {
                Some(AgentError::BadInput(_) | AgentError::Config(_) | AgentError::Map(_)) => true,
                Some(AgentError::Checkpoint(e)) => e.is_bad_input(),
                _ => false,
            }
    });
    if input {
        2
    } else {
        1
    }
}

/// The error as one line: the chain joined by ": ", skipping a cause whose text the line
/// already holds (an error that prints its source in its own message).
pub fn one_line(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Seconds as `m:ss` (or `h:mm:ss`).
pub fn clock(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
    } else {
        format!("{}:{:02}", s / 60, s % 60)
    }
}
