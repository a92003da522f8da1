//! The `gridnav` command line. Every subcommand calls into the library; errors end here as
//! one clear line on stderr and a non-zero exit (2 for bad input).

use anyhow::Result;
use clap::{Parser, Subcommand};
use gridnav::gpu::{self, DeviceKind};

#[derive(Parser)]
#[command(name = "gridnav", version, about = "GRU-DDQN path planners on 2-D grid maps, trained with WGSL compute shaders")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the wgpu adapters, the device `auto` would choose, and its limits and features.
    Info {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Benchmarks (each prints a table, or one JSON object per measurement with --json).
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
    /// One double-DQN update (paper net and H = 64; B = 256, 4096, 16384) on every device.
    Nn {
        /// Print one JSON object per measurement.
        #[arg(long)]
        json: bool,
        /// Devices to run on (repeat or comma-separate); `auto` = every device present.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "auto")]
        device: Vec<DeviceKind>,
        /// Fewer cases, shorter timing.
        #[arg(long)]
        quick: bool,
    },
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(exit_code(&e));
    }
}

/// 2 for bad input (maps, scenarios, arguments, configs), 1 for everything else.
fn exit_code(e: &anyhow::Error) -> i32 {
    if e.downcast_ref::<gridnav::map::MapError>().is_some() {
        2
    } else {
        1
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Info { json } => info(json),
        Command::Bench { what } => match what {
            BenchWhat::Nn { json, device, quick } => bench_nn(json, &device, quick),
        },
    }
}

fn bench_nn(json: bool, devices: &[DeviceKind], quick: bool) -> Result<()> {
    if !json {
        println!(
            "{:<6} {:<9} {:<34} {:>5} {:>3} {:>3} {:>6} {:>10} {:>12} {:>10}",
            "net", "device", "adapter", "H", "L", "n", "B", "updates/s", "samples/s", "dispatches"
        );
    }
    gridnav::nn::bench::run(devices, quick, |v| {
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
    })?;
    Ok(())
}

fn info(json: bool) -> Result<()> {
    let adapters = gpu::device::enumerate_adapters();
    let summaries: Vec<_> = adapters.iter().map(|a| gpu::AdapterSummary::from_info(&a.get_info())).collect();
    let auto = gpu::device::auto_choice(&adapters);
    // the adapter whose limits we report: the one `gpu`/`software` would open
    let chosen = adapters
        .iter()
        .find(|a| gpu::AdapterSummary::from_info(&a.get_info()).hardware)
        .or_else(|| adapters.first());
    let limits = chosen.map(|a| a.limits());
    let features = chosen.map(|a| a.features());
    if json {
        let l = limits.as_ref();
        let obj = serde_json::json!({
            "adapters": summaries,
            "auto": auto.name(),
            "chosen_adapter": chosen.map(|a| a.get_info().name),
            "limits": l.map(|l| serde_json::json!({
                "max_buffer_size": l.max_buffer_size,
                "max_storage_buffer_binding_size": l.max_storage_buffer_binding_size,
                "max_uniform_buffer_binding_size": l.max_uniform_buffer_binding_size,
                "max_storage_buffers_per_shader_stage": l.max_storage_buffers_per_shader_stage,
                "max_compute_workgroup_size_x": l.max_compute_workgroup_size_x,
                "max_compute_invocations_per_workgroup": l.max_compute_invocations_per_workgroup,
                "max_compute_workgroup_storage_size": l.max_compute_workgroup_storage_size,
                "max_compute_workgroups_per_dimension": l.max_compute_workgroups_per_dimension,
                "max_bind_groups": l.max_bind_groups,
            })),
            "features": features.map(|f| format!("{f:?}")),
        });
        println!("{obj}");
        return Ok(());
    }
    println!("adapters:");
    if summaries.is_empty() {
        println!("  (none: run scripts/setup.sh for Mesa's Vulkan software driver; --device cpu works without one)");
    }
    for s in &summaries {
        println!(
            "  {} | backend {} | type {} | driver {} {}",
            s.name, s.backend, s.device_type, s.driver, s.driver_info
        );
    }
    println!("auto would choose: {}", match auto {
        DeviceKind::Gpu => "gpu (the hardware adapter above)".to_string(),
        _ => "cpu (native backend; no hardware GPU found)".to_string(),
    });
    if let (Some(a), Some(l), Some(f)) = (chosen, limits, features) {
        println!("limits of {}:", a.get_info().name);
        println!("  max_buffer_size {}", l.max_buffer_size);
        println!("  max_storage_buffer_binding_size {}", l.max_storage_buffer_binding_size);
        println!("  max_uniform_buffer_binding_size {}", l.max_uniform_buffer_binding_size);
        println!("  max_storage_buffers_per_shader_stage {}", l.max_storage_buffers_per_shader_stage);
        println!("  max_compute_invocations_per_workgroup {}", l.max_compute_invocations_per_workgroup);
        println!("  max_compute_workgroup_storage_size {}", l.max_compute_workgroup_storage_size);
        println!("  max_compute_workgroups_per_dimension {}", l.max_compute_workgroups_per_dimension);
        println!("features: {f:?}");
    }
    Ok(())
}
