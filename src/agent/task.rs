//! What a run trains on ([`TrainTask`]) and how the run folder records it: `task.json` (where
//! the task came from, every map's start/goal pairs with their optimal lengths, the evaluation
//! query) and `task/map-<i>.map` (a copy of each map), so that `train --resume` continues on
//! exactly the task the run started with, whatever the flags or the files on disk say later.

use super::config::TrainConfig;
use super::AgentError;
use crate::map::pairs::{Pair, PairTable};
use crate::map::{self, Grid, Pos};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What to train on: one or more maps with their start/goal tables, and the query the greedy
/// evaluation scores (map index, start, goal).
pub struct TrainTask {
    pub maps: TaskMaps,
    pub eval_map: usize,
    pub eval_start: Pos,
    pub eval_goal: Pos,
}

impl TrainTask {
    /// The task over `maps` (each with the pairs it was given: scenario rows or random pairs),
    /// evaluated on the first pair of the first map; with exploring starts, a map whose table has
    /// one goal trains from every cell that reaches it (weighted toward the goal, see
    /// [`PairTable::all_starts`]).
    pub fn new(mut maps: TaskMaps, cfg: &TrainConfig) -> Result<TrainTask, AgentError> {
        let first = maps
            .first()
            .and_then(|m| m.2.pairs.first().copied())
            .ok_or_else(|| AgentError::BadInput("the task has no map with a start/goal pair".into()))?;
        if cfg.exploring_starts {
            for (_, grid, table) in maps.iter_mut() {
                let goals: std::collections::BTreeSet<Pos> = table.pairs.iter().map(|p| p.goal).collect();
                if let (1, Some(goal)) = (goals.len(), goals.first()) {
                    *table = PairTable::all_starts(grid, *goal)?;
                }
            }
        }
        Ok(TrainTask { maps, eval_map: 0, eval_start: first.start, eval_goal: first.goal })
    }
}

/// task.json: the task as given, before exploring starts expand it (that expansion is a pure
/// function of the pairs and the config, so it is redone on resume).
#[derive(Debug, Serialize, Deserialize)]
pub struct TaskRecord {
    /// How the task was given, in the command line's words (e.g. `--map m.map --scen m.map.scen
    /// --row 0`, or `the default map`), for messages.
    pub source: String,
    pub maps: Vec<MapRecord>,
}

/// One map of the task: its name as given, the copy in the run folder and its pairs.
#[derive(Debug, Serialize, Deserialize)]
pub struct MapRecord {
    pub name: String,
    /// The copy of the map, relative to the run folder.
    pub file: String,
    pub width: usize,
    pub height: usize,
    pub pairs: Vec<PairRecord>,
}

/// A start/goal pair and its exact optimal length.
#[derive(Debug, Serialize, Deserialize)]
pub struct PairRecord {
    pub start: [u32; 2],
    pub goal: [u32; 2],
    pub optimal: f32,
}

/// The maps of a task, each with its name and its start/goal pairs.
pub type TaskMaps = Vec<(String, Grid, PairTable)>;

/// The file name of the task record in a run folder.
pub const TASK_FILE: &str = "task.json";

impl TaskRecord {
    /// Write task.json and the map copies into `dir` (each file atomically; task.json last).
    pub fn write(dir: &Path, source: &str, maps: &[(String, Grid, PairTable)]) -> Result<(), AgentError> {
        std::fs::create_dir_all(dir.join("task")).map_err(|e| AgentError::Io { file: dir.join("task").display().to_string(), error: e })?;
        let mut records = Vec::new();
        for (i, (name, grid, table)) in maps.iter().enumerate() {
            let file = format!("task/map-{i}.map");
            map::write_map(&dir.join(&file), grid)?;
            let pairs = table
                .pairs
                .iter()
                .map(|p| PairRecord { start: [p.start.x, p.start.y], goal: [p.goal.x, p.goal.y], optimal: p.optimal })
                .collect();
            records.push(MapRecord { name: name.clone(), file, width: grid.width(), height: grid.height(), pairs });
        }
        let record = TaskRecord { source: source.to_string(), maps: records };
        let text = serde_json::to_string_pretty(&record).expect("task record serialises");
        map::movingai::write_atomic(&dir.join(TASK_FILE), text.as_bytes())?;
        Ok(())
    }

    /// Read the task of the run in `dir`: its source and maps with their pairs, checked
    /// (a map copy that is missing, changed size, or blocks a recorded pair is an error).
    pub fn read(dir: &Path) -> Result<(String, TaskMaps), AgentError> {
        let path = dir.join(TASK_FILE);
        let file = path.display().to_string();
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(AgentError::BadInput(format!(
                    "{}: the run folder has no {TASK_FILE} (it was made by an older gridnav or is not a run folder), so its task is unknown: start a new run",
                    dir.display()
                )))
            }
            Err(e) => return Err(AgentError::Io { file, error: e }),
        };
        let record: TaskRecord =
            serde_json::from_str(&text).map_err(|e| AgentError::BadInput(format!("{file}: not a task record: {e}")))?;
        let mut maps = Vec::new();
        for m in &record.maps {
            let grid = map::read_map(&dir.join(&m.file))?;
            if (grid.width(), grid.height()) != (m.width, m.height) {
                return Err(AgentError::BadInput(format!(
                    "{file}: {} is {}x{} but the record says {}x{}",
                    m.file,
                    grid.width(),
                    grid.height(),
                    m.width,
                    m.height
                )));
            }
            let mut pairs = Vec::with_capacity(m.pairs.len());
            for p in &m.pairs {
                let (start, goal) = (Pos::new(p.start[0], p.start[1]), Pos::new(p.goal[0], p.goal[1]));
                crate::plan::check_query(&grid, start, goal).map_err(|e| AgentError::BadInput(format!("{file}: map {}: {e}", m.name)))?;
                pairs.push(Pair { start, goal, optimal: p.optimal });
            }
            if pairs.is_empty() {
                return Err(AgentError::BadInput(format!("{file}: map {} has no start/goal pair", m.name)));
            }
            maps.push((m.name.clone(), grid, PairTable { pairs }));
        }
        if maps.is_empty() {
            return Err(AgentError::BadInput(format!("{file}: the task has no map")));
        }
        Ok((record.source, maps))
    }
}
