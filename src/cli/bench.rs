//! `gridnav bench nn|astar|env`: speed is measured here, never in tests.

use anyhow::Result;
use clap::Subcommand;
use gridnav::gpu::DeviceKind;
use gridnav::nn::bench::Sweep;
use gridnav::plan;
use std::io::Write;

#[derive(Subcommand)]
pub enum BenchWhat {
    /// One double-DQN update (paper net and H = 64; B = 256 and 4096, with --full also 16384) on
    /// every device; each case prints as it finishes.
    Nn {
        /// Print one JSON object per measurement.
        #[arg(long)]
        json: bool,
        /// Devices to run on (repeat or comma-separate); `auto` = every device present.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "auto")]
        device: Vec<DeviceKind>,
        /// Fewer cases (H = 64 at B = 256 only).
        #[arg(long, conflicts_with = "full")]
        quick: bool,
        /// Every case (B = 16384 too) with longer timing: can take a long time on the software adapter.
        #[arg(long)]
        full: bool,
    },
    /// A* searches/s on 20x20 and 100x100 random maps with 20% obstacles (single thread).
    Astar {
        /// Print one JSON object per measurement.
        #[arg(long)]
        json: bool,
        /// Fewer, shorter repeats.
        #[arg(long)]
        quick: bool,
    },
    /// Env-steps/s (epsilon-greedy + step + observation + replay write) on a 20x20 map for
    /// N = 1024, 4096, 16384, 65536 environments, then with an 11x11 patch and the window route
    /// at N = 4096 (and 65536 without --quick); `auto`: every device available.
    Env {
        /// Print one JSON object per measurement.
        #[arg(long)]
        json: bool,
        /// Devices to measure (repeat or comma-separate); `auto` = every device present.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "auto")]
        device: Vec<DeviceKind>,
        /// Fewer, shorter repeats.
        #[arg(long)]
        quick: bool,
    },
}

pub fn run(what: BenchWhat) -> Result<()> {
    match what {
        BenchWhat::Astar { json, quick } => print_records(&plan::bench::run(quick), json),
        BenchWhat::Env { json, device, quick } => bench_env(&device, quick, json),
        BenchWhat::Nn { json, device, quick, full } => {
            let sweep = match (quick, full) {
                (true, _) => Sweep::Quick,
                (_, true) => Sweep::Full,
                _ => Sweep::Default,
            };
            bench_nn(json, &device, sweep)
        }
    }
}

/// `gridnav bench env`: see [`gridnav::env::bench`].
fn bench_env(devices: &[DeviceKind], quick: bool, json: bool) -> Result<()> {
    let records = gridnav::env::bench::run(devices, quick)?;
    print_records(&records, json)
}

/// Print benchmark records as JSON Lines or as an aligned table.
fn print_records(records: &[serde_json::Value], json: bool) -> Result<()> {
    if json {
        for r in records {
            println!("{r}");
        }
        return Ok(());
    }
    let Some(first) = records.first().and_then(|r| r.as_object()) else { return Ok(()) };
    let keys: Vec<&String> = first.keys().collect();
    let cell = |v: &serde_json::Value| match v {
        serde_json::Value::Number(n) if n.is_f64() => {
            let f = n.as_f64().unwrap();
            if f.abs() >= 100.0 {
                format!("{f:.0}")
            } else {
                format!("{f:.3}")
            }
        }
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    let rows: Vec<Vec<String>> = records.iter().map(|r| keys.iter().map(|k| cell(&r[k.as_str()])).collect()).collect();
    let widths: Vec<usize> =
        keys.iter().enumerate().map(|(i, k)| rows.iter().map(|r| r[i].len()).max().unwrap_or(0).max(k.len())).collect();
    let line = |cells: Vec<String>| cells.iter().zip(&widths).map(|(c, w)| format!("{c:>w$}")).collect::<Vec<_>>().join("  ");
    println!("{}", line(keys.iter().map(|k| k.to_string()).collect()));
    for r in rows {
        println!("{}", line(r));
    }
    Ok(())
}

fn bench_nn(json: bool, devices: &[DeviceKind], sweep: Sweep) -> Result<()> {
    if !json {
        println!(
            "{:<6} {:<9} {:<34} {:>5} {:>3} {:>3} {:>6} {:>10} {:>12} {:>10}",
            "net", "device", "adapter", "H", "L", "n", "B", "updates/s", "samples/s", "dispatches"
        );
    }
    gridnav::nn::bench::run(devices, sweep, |v| {
        if json {
            println!("{v}");
        } else {
            let s = |k: &str| v[k].as_str().unwrap_or("").to_string();
            let u = |k: &str| v[k].as_u64().map(|x| x.to_string()).unwrap_or_else(|| "-".into());
            println!(
                "{:<6} {:<9} {:<34} {:>5} {:>3} {:>3} {:>6} {:>10.1} {:>12.0} {:>10}",
                s("net"),
                s("device"),
                s("adapter"),
                u("H"),
                u("L"),
                u("n"),
                u("B"),
                v["updates_per_s"].as_f64().unwrap_or(0.0),
                v["samples_per_s"].as_f64().unwrap_or(0.0),
                u("dispatches_per_update")
            );
        }
        // each case as it finishes, even when stdout is a pipe
        let _ = std::io::stdout().flush();
    })?;
    Ok(())
}
