//! The resume rules of a sweep: what a task's run folder holds decides what the task does. A
//! finished run (its summary.json exists) of the task's own config and map is skipped; one of
//! another config is an error (the sweep changed under it); a half-written run (run files but
//! no summary.json: the run was killed) is run again from scratch; a folder another process
//! holds the lock of is running elsewhere.

use super::super::input::{bad, DEFAULT_MAP_NAME};
use super::spec::Task;
use anyhow::Result;
use gridnav::agent::train::RUN_FILES;
use gridnav::agent::{TaskRecord, TrainConfig};
use std::path::Path;

/// What a run folder holds.
#[derive(Debug, PartialEq, Eq)]
pub enum RunState {
    /// No run files (or no folder).
    Empty,
    /// Run files but no summary.json; the first run file found.
    HalfWritten(&'static str),
    Finished,
    /// Another process holds the folder's lock.
    Running,
}

/// The state of the run folder `dir`.
pub fn run_state(dir: &Path) -> Result<RunState> {
    let lock = dir.join(".lock");
    if lock.exists() {
        let f = std::fs::File::open(&lock).map_err(|e| anyhow::anyhow!("{}: {e}", lock.display()))?;
        match f.try_lock_shared() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => return Ok(RunState::Running),
            Err(std::fs::TryLockError::Error(e)) => return Err(anyhow::anyhow!("{}: {e}", lock.display())),
        }
    }
    if dir.join("summary.json").exists() {
        return Ok(RunState::Finished);
    }
    Ok(match RUN_FILES.into_iter().find(|f| dir.join(f).exists()) {
        Some(f) => RunState::HalfWritten(f),
        None => RunState::Empty,
    })
}

/// What a task does.
#[derive(Debug, PartialEq, Eq)]
pub enum Action {
    /// Its run is finished.
    Skip,
    /// Train; `overwrite` replaces a half-written run.
    Train { overwrite: bool },
}

/// The task's action from its run folder; a finished run of another config or map, and a run
/// in progress in another process, are errors naming the folder.
pub fn decide(task: &Task, sweep_dir: &Path) -> Result<Action> {
    let dir = task.run_dir(sweep_dir);
    match run_state(&dir)? {
        RunState::Empty => Ok(Action::Train { overwrite: false }),
        RunState::HalfWritten(_) => Ok(Action::Train { overwrite: true }),
        RunState::Running => Err(bad(format!(
            "{} is in use by another gridnav process (task {} is running elsewhere): wait for it to finish",
            dir.display(),
            task.index
        ))),
        RunState::Finished => {
            check_finished(task, &dir)?;
            Ok(Action::Skip)
        }
    }
}

/// A finished run in `dir` must be the task's: the same config and the same map.
fn check_finished(task: &Task, dir: &Path) -> Result<()> {
    let refuse = |why: String| {
        bad(format!(
            "{} holds a finished run that is not task {}'s ({why}): remove the folder to run the task again, or plan the sweep into another folder",
            dir.display(),
            task.index
        ))
    };
    let cfg = TrainConfig::from_toml(&dir.join("config.toml")).map_err(|e| refuse(format!("its config: {e}")))?;
    if cfg != task.config {
        return Err(refuse(format!("its config differs in {}", differing_fields(&cfg, &task.config).join(", "))));
    }
    let (_, maps) = TaskRecord::read(dir).map_err(|e| refuse(format!("its task: {e}")))?;
    let want = task.map.as_deref().unwrap_or(DEFAULT_MAP_NAME);
    match maps.first() {
        Some((name, _, _)) if name == want => Ok(()),
        Some((name, _, _)) => Err(refuse(format!("it trained on {name}, the task is on {want}"))),
        None => Err(refuse("its task has no map".into())),
    }
}

/// The config fields whose values differ, as `field (a vs b)`.
fn differing_fields(a: &TrainConfig, b: &TrainConfig) -> Vec<String> {
    let (ta, tb) = (toml::Value::try_from(a).expect("serialises"), toml::Value::try_from(b).expect("serialises"));
    let (ta, tb) = (ta.as_table().expect("a table"), tb.as_table().expect("a table"));
    ta.iter().filter(|(k, v)| tb.get(*k) != Some(*v)).map(|(k, v)| format!("{k} ({v} vs {})", tb[k])).collect()
}

#[cfg(test)]
mod tests {
    use super::super::spec::Sweep;
    use super::*;
    use gridnav::map;
    use gridnav::map::pairs::PairTable;

    fn sweep_dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("gridnav-sweep-state-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn tasks() -> Vec<Task> {
        let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        Sweep::parse_text("[config]\niterations = 300\n[axes]\nmaps = [\"maps/paper-10x10-20.map\"]\nseeds = 2\n", &root)
            .unwrap()
            .expand()
            .unwrap()
    }

    /// A run folder as `gridnav train` leaves it: config.toml, task.json, metrics.csv, and
    /// summary.json when `finished`.
    fn write_run(dir: &Path, cfg: &TrainConfig, map_name: &str, finished: bool) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join("config.toml"), cfg.to_toml()).unwrap();
        let grid = map::read_map(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/maps/paper-10x10-20.map"))).unwrap();
        let table = PairTable::random(&grid, 4, 2, 0).unwrap();
        TaskRecord::write(dir, "test", &[(map_name.to_string(), grid, table)]).unwrap();
        std::fs::write(dir.join("metrics.csv"), "iteration\n").unwrap();
        if finished {
            std::fs::write(dir.join("summary.json"), "{}").unwrap();
        }
    }

    #[test]
    fn empty_half_written_and_finished_folders() {
        let d = sweep_dir("rules");
        let t = &tasks()[1];
        let run = t.run_dir(&d);
        // no folder at all, then an empty one
        assert_eq!(decide(t, &d).unwrap(), Action::Train { overwrite: false });
        std::fs::create_dir_all(&run).unwrap();
        assert_eq!(run_state(&run).unwrap(), RunState::Empty);
        assert_eq!(decide(t, &d).unwrap(), Action::Train { overwrite: false });
        // killed mid-run: run files without summary.json are rerun
        write_run(&run, &t.config, t.map.as_deref().unwrap(), false);
        assert_eq!(run_state(&run).unwrap(), RunState::HalfWritten("config.toml"));
        assert_eq!(decide(t, &d).unwrap(), Action::Train { overwrite: true });
        // finished with the task's config and map: skipped
        std::fs::write(run.join("summary.json"), "{}").unwrap();
        assert_eq!(decide(t, &d).unwrap(), Action::Skip);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_finished_run_of_another_config_or_map_is_refused() {
        let d = sweep_dir("refuse");
        let t = &tasks()[0];
        let run = t.run_dir(&d);
        let other = TrainConfig { iterations: 400, ..t.config.clone() };
        write_run(&run, &other, t.map.as_deref().unwrap(), true);
        let e = decide(t, &d).unwrap_err().to_string();
        assert!(e.contains("holds a finished run that is not task 0's") && e.contains("iterations (400 vs 300)"), "{e}");
        write_run(&run, &t.config, "maps/elsewhere.map", true);
        let e = decide(t, &d).unwrap_err().to_string();
        assert!(e.contains("it trained on maps/elsewhere.map"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_locked_folder_is_running() {
        let d = sweep_dir("locked");
        let t = &tasks()[0];
        let run = t.run_dir(&d);
        std::fs::create_dir_all(&run).unwrap();
        let lock = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(run.join(".lock")).unwrap();
        lock.try_lock().unwrap();
        assert_eq!(run_state(&run).unwrap(), RunState::Running);
        assert!(decide(t, &d).unwrap_err().to_string().contains("task 0 is running elsewhere"));
        drop(lock);
        assert_eq!(run_state(&run).unwrap(), RunState::Empty);
        let _ = std::fs::remove_dir_all(&d);
    }
}
