//! `gridnav maps generate` and `gridnav maps check`.

use anyhow::Result;
use clap::Subcommand;
use gridnav::map::{self, ScenRow};
use std::path::{Path, PathBuf};

#[derive(Subcommand)]
pub enum MapsCommand {
    /// Random obstacles at a coverage, with a connected far-apart start and goal.
    Generate {
        /// Side length N of the N x N map.
        #[arg(long)]
        size: usize,
        /// Fraction of cells that are obstacles (0 to 0.6).
        #[arg(long)]
        coverage: f64,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output .map file.
        #[arg(long)]
        out: PathBuf,
        /// Also write a .scen with the start, goal and optimal length.
        #[arg(long)]
        scen: Option<PathBuf>,
        /// Also place K moving obstacles (from the seed) and write them to FILE.map.movers.
        #[arg(long, default_value_t = 0)]
        movers: usize,
    },
    /// Validate a .map file (and its .movers sidecar, if any) and print its size, coverage, free
    /// cells, connected components and movers.
    Check {
        file: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(what: MapsCommand) -> Result<()> {
    match what {
        MapsCommand::Generate { size, coverage, seed, out, scen, movers } => generate(size, coverage, seed, &out, scen.as_deref(), movers),
        MapsCommand::Check { file, json } => check(&file, json),
    }
}

fn generate(size: usize, coverage: f64, seed: u64, out: &Path, scen: Option<&Path>, movers: usize) -> Result<()> {
    let g = map::generate::generate(size, coverage, seed)?;
    // draw the movers before writing anything, so a failure leaves no map without its sidecar
    let set = if movers > 0 { Some(map::generate::generate_movers(&g, movers, seed)?) } else { None };
    map::write_map(out, &g.grid)?;
    println!(
        "wrote {} ({size}x{size}, {} obstacles, coverage {:.3}); start {} goal {} optimal {:.4}",
        out.display(),
        g.grid.len() - g.grid.free_cells(),
        g.grid.coverage(),
        g.start,
        g.goal,
        g.optimal
    );
    if let Some(set) = &set {
        let side = map::movers::sidecar_path(out);
        map::write_movers(&side, set)?;
        let horizon = 4 * 2 * size as u32;
        let st = gridnav::plan::spacetime::search(&g.grid, set, g.start, g.goal, &gridnav::plan::spacetime::SpaceTimeConfig::new(horizon))?;
        println!(
            "wrote {} ({} movers, joint period {}); space-time A* (no wait): length {:.4}, arrival at step {}",
            side.display(),
            set.len(),
            set.period(),
            st.length,
            st.arrival()
        );
    }
    if let Some(scen_path) = scen {
        let name = out.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        let row = ScenRow {
            bucket: (g.optimal / 4.0) as u32,
            map: name,
            width: size,
            height: size,
            start: g.start,
            goal: g.goal,
            optimal: g.optimal,
        };
        map::movingai::write_atomic(scen_path, map::movingai::scen_to_string(&[row]).as_bytes())?;
        println!("wrote {}", scen_path.display());
    }
    Ok(())
}

fn check(file: &Path, json: bool) -> Result<()> {
    let (grid, movers) = map::movers_for(file)?;
    let (_, components) = grid.components(false);
    if json {
        println!(
            "{}",
            serde_json::json!({
                "file": file.display().to_string(),
                "width": grid.width(),
                "height": grid.height(),
                "cells": grid.len(),
                "free_cells": grid.free_cells(),
                "coverage": grid.coverage(),
                "components": components,
                "movers": movers.as_ref().map_or(0, |m| m.len()),
                "movers_period": movers.as_ref().map(|m| m.period()),
            })
        );
    } else {
        println!(
            "{}: ok, {}x{} (width x height), {} free of {} cells, coverage {:.3}, {} connected component{} (8-connected, no corner cutting)",
            file.display(),
            grid.width(),
            grid.height(),
            grid.free_cells(),
            grid.len(),
            grid.coverage(),
            components,
            if components == 1 { "" } else { "s" }
        );
        if let Some(m) = &movers {
            println!("{}: ok, {} movers, joint period {}", map::movers::sidecar_path(file).display(), m.len(), m.period());
        }
    }
    Ok(())
}
