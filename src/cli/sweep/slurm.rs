//! `gridnav sweep slurm DIR`: DIR/sweep.sbatch, a Slurm job array with one array task per sweep
//! task (`#SBATCH --array=0-(N-1)`); array task i runs `gridnav sweep task DIR i`, which skips a
//! finished run, so resubmitting any index is safe. Prints the `sbatch` command, or runs it with
//! `--submit`; `--tasks LIST` or `--unfinished` submits only those indices (`sbatch --array=LIST`
//! overrides the script's array).

use super::{format_indices, load, parse_indices, unfinished};
use anyhow::{anyhow, bail, Result};
use clap::Args;
use gridnav::map::movingai::write_atomic;
use std::path::Path;

#[derive(Args, Clone, Debug, PartialEq)]
pub struct SlurmArgs {
    /// Slurm partition (`#SBATCH --partition`).
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit per array task (`#SBATCH --time`, e.g. 30 or 1:00:00).
    #[arg(long)]
    pub time: Option<String>,
    /// CPUs per array task (`#SBATCH --cpus-per-task`; the task's RAYON_NUM_THREADS).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub cpus_per_task: u32,
    /// Memory per array task (`#SBATCH --mem`, e.g. 2G).
    #[arg(long)]
    pub mem: Option<String>,
    /// Account to charge (`#SBATCH --account`).
    #[arg(long)]
    pub account: Option<String>,
    /// Most array tasks running at once (`--array=0-N%K`).
    #[arg(long)]
    pub max_parallel: Option<u32>,
    /// Any further `#SBATCH` line, e.g. --sbatch-option=--gres=gpu:1 (repeatable).
    #[arg(long = "sbatch-option", allow_hyphen_values = true)]
    pub sbatch_options: Vec<String>,
    /// Submit only these tasks (`3,7,10-12`), e.g. failed ones.
    #[arg(long, conflicts_with = "unfinished")]
    pub tasks: Option<String>,
    /// Submit only the tasks whose runs are not finished.
    #[arg(long)]
    pub unfinished: bool,
    /// Run the sbatch command (default: print it).
    #[arg(long)]
    pub submit: bool,
}

impl Default for SlurmArgs {
    /// The flags' defaults (one CPU per task, nothing else set).
    fn default() -> Self {
        SlurmArgs {
            partition: None,
            time: None,
            cpus_per_task: 1,
            mem: None,
            account: None,
            max_parallel: None,
            sbatch_options: Vec::new(),
            tasks: None,
            unfinished: false,
            submit: false,
        }
    }
}

/// The job script for `n` tasks of the sweep in `dir` (absolute), run by `exe`.
pub fn script(dir: &Path, exe: &Path, n: usize, a: &SlurmArgs) -> String {
    let quote = |p: &Path| format!("'{}'", p.display().to_string().replace('\'', "'\\''"));
    let mut array = format!("0-{}", n - 1);
    if let Some(k) = a.max_parallel {
        array.push_str(&format!("%{k}"));
    }
    let mut s = String::from("#!/bin/bash\n# written by `gridnav sweep slurm`: array task i runs task i of tasks.jsonl\n");
    s.push_str("#SBATCH --job-name=gridnav-sweep\n");
    s.push_str(&format!("#SBATCH --array={array}\n"));
    s.push_str(&format!("#SBATCH --output={}/logs/slurm-%A_%a.log\n", dir.display()));
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", a.cpus_per_task));
    for (flag, v) in [("partition", &a.partition), ("time", &a.time), ("mem", &a.mem), ("account", &a.account)] {
        if let Some(v) = v {
            s.push_str(&format!("#SBATCH --{flag}={v}\n"));
        }
    }
    for o in &a.sbatch_options {
        s.push_str(&format!("#SBATCH {o}\n"));
    }
    s.push_str(&format!("export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-{}}}\"\n", a.cpus_per_task));
    s.push_str(&format!("exec {} sweep task {} \"$SLURM_ARRAY_TASK_ID\"\n", quote(exe), quote(dir)));
    s
}

pub fn run(dir: &Path, a: &SlurmArgs) -> Result<()> {
    let (_, tasks) = load(dir)?;
    let dir = std::path::absolute(dir).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    let exe = std::env::current_exe().map_err(|e| anyhow!("the gridnav executable: {e}"))?;
    std::fs::create_dir_all(dir.join("logs")).map_err(|e| anyhow!("{}: {e}", dir.join("logs").display()))?;
    let path = dir.join("sweep.sbatch");
    write_atomic(&path, script(&dir, &exe, tasks.len(), a).as_bytes())?;
    let subset = match (&a.tasks, a.unfinished) {
        (Some(list), _) => Some(parse_indices(list, tasks.len())?),
        (None, true) => Some(unfinished(&dir, &tasks)?),
        (None, false) => None,
    };
    let mut cmd = vec!["sbatch".to_string()];
    match &subset {
        Some(v) if v.is_empty() => {
            println!("wrote {}; every task is finished, nothing to submit", path.display());
            return Ok(());
        }
        Some(v) => {
            let mut arr = format_indices(v);
            if let Some(k) = a.max_parallel {
                arr.push_str(&format!("%{k}"));
            }
            cmd.push(format!("--array={arr}"));
        }
        None => {}
    }
    cmd.push(path.display().to_string());
    let shown = cmd.join(" ");
    if !a.submit {
        println!("wrote {} ({} array tasks); submit it with:\n{shown}", path.display(), subset.as_ref().map_or(tasks.len(), Vec::len));
        println!("then, when the jobs are done: gridnav sweep collect {}", dir.display());
        return Ok(());
    }
    let out = std::process::Command::new(&cmd[0])
        .args(&cmd[1..])
        .output()
        .map_err(|e| anyhow!("running `{shown}`: {e} (is Slurm installed here? without --submit the command is printed)"))?;
    if !out.status.success() {
        bail!("`{shown}` failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim());
    }
    // "Submitted batch job 123"
    print!("{}", String::from_utf8_lossy(&out.stdout));
    println!("submitted `{shown}`; when the jobs are done: gridnav sweep collect {}", dir.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_script_is_an_array_of_sweep_tasks() {
        let a = SlurmArgs {
            partition: Some("short".into()),
            time: Some("30".into()),
            cpus_per_task: 2,
            max_parallel: Some(8),
            ..Default::default()
        };
        let s = script(Path::new("/data/sw"), Path::new("/opt/bin/gridnav"), 24, &a);
        assert!(s.starts_with("#!/bin/bash\n"));
        for line in [
            "#SBATCH --array=0-23%8",
            "#SBATCH --output=/data/sw/logs/slurm-%A_%a.log",
            "#SBATCH --cpus-per-task=2",
            "#SBATCH --partition=short",
            "#SBATCH --time=30",
            "export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-2}\"",
            "exec '/opt/bin/gridnav' sweep task '/data/sw' \"$SLURM_ARRAY_TASK_ID\"",
        ] {
            assert!(s.lines().any(|l| l == line), "missing `{line}` in:\n{s}");
        }
        assert!(!s.contains("--mem") && !s.contains("--account"));
    }
}
