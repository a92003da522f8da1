//! `gridnav info`: the adapters, the device `auto` picks, its limits, and a kernel check.

use anyhow::{bail, Result};
use clap::Args;
use gridnav::gpu::{self, DeviceKind};

#[derive(Args)]
pub struct InfoArgs {
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Also open this device and run a trivial kernel on it (auto: a hardware GPU if
    /// there is one, else the native CPU backend).
    /// A comma-separated list (gpu,cpu) checks the first that opens.
    #[arg(long, value_enum, value_delimiter = ',', env = "GRIDNAV_DEVICE", default_value = "auto")]
    device: Vec<DeviceKind>,
}

pub fn run(args: InfoArgs) -> Result<()> {
    // the first device of the list that opens (every one failing: the last error)
    let mut last = None;
    for kind in &args.device {
        match gpu::resolve(*kind) {
            Ok(_) => return info(args.json, *kind),
            Err(e) => last = Some(e),
        }
    }
    Err(last.map(anyhow::Error::from).unwrap_or_else(|| anyhow::anyhow!("--device: no device given")))
}

/// Resolve `device` and prove it runs: the smoke kernel on a wgpu device, nothing for `cpu`.
fn check_device(device: DeviceKind) -> Result<(String, String)> {
    match gpu::resolve(device)? {
        gpu::Selected::Cpu => Ok(("cpu".into(), "native".into())),
        gpu::Selected::Wgpu(ctx) => {
            let y = gpu::smoke::Smoke::new(&ctx)?.run(&ctx, &[1.0, 2.0, 3.0])?;
            if y != [3.0, 5.0, 7.0] {
                bail!("smoke kernel on {} returned {y:?}, expected [3, 5, 7]", ctx.describe());
            }
            let kind = if ctx.summary().hardware { "gpu" } else { "software" };
            Ok((kind.into(), ctx.info.name.clone()))
        }
    }
}

fn info(json: bool, device: DeviceKind) -> Result<()> {
    let (resolved, resolved_adapter) = check_device(device)?;
    let adapters = gpu::device::enumerate_adapters();
    let summaries: Vec<_> = adapters.iter().map(|a| gpu::AdapterSummary::from_info(&a.get_info())).collect();
    let auto = gpu::device::auto_choice(&adapters);
    // the adapter whose limits we report: the hardware GPU `auto` would use, else the
    // software adapter `--device software` would open
    let chosen = adapters.iter().find(|a| gpu::AdapterSummary::from_info(&a.get_info()).hardware).or_else(|| adapters.first());
    let limits = chosen.map(|a| a.limits());
    let features = chosen.map(|a| a.features());
    if json {
        let obj = serde_json::json!({
            "adapters": summaries,
            "auto": auto.name(),
            "chosen_adapter": chosen.map(|a| a.get_info().name),
            "limits": limits.as_ref().map(|l| serde_json::json!({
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
            "device": device.name(),
            "device_resolved": resolved,
            "device_adapter": resolved_adapter,
        });
        println!("{obj}");
        return Ok(());
    }
    println!("adapters:");
    if summaries.is_empty() {
        println!("  (none: run scripts/setup.sh for Mesa's Vulkan software driver; --device cpu works without one)");
    }
    for s in &summaries {
        println!("  {} | backend {} | type {} | driver {} {}", s.name, s.backend, s.device_type, s.driver, s.driver_info);
    }
    println!(
        "auto would choose: {}",
        match auto {
            DeviceKind::Gpu => "gpu (the hardware adapter above)",
            _ => "cpu (the native backend; no hardware GPU found)",
        }
    );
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
    println!("device {}: {resolved} ({resolved_adapter}), kernel check ok", device.name());
    Ok(())
}
