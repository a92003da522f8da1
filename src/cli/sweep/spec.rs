//! The sweep file and its expansion into a numbered task list.
//!
//! A sweep file is TOML:
//!
//! ```toml
//! base = "configs/acceptance-mlp.toml"   # optional: the config every run starts from
//! device = "cpu"                         # optional (default auto): --device of every run
//! row = 0                                # optional: the scenario row of each map's <map>.scen
//! compare = false                        # optional: collect also writes compare's planner rows
//! [config]                               # optional: fields set for every run (over base)
//! iterations = 5000
//! [axes]                                 # every combination is one run
//! maps = ["maps/paper-10x10-*.map"]      # map files or globs (default: train's default map)
//! model = ["mlp", "gru"]
//! lr = [1e-3, 3e-3]                      # any config field, as a list
//! seeds = 5                              # seeds 0..5 (or `seed = [0, 7]`)
//! ```
//!
//! Paths are relative to the sweep file's folder. The expansion is deterministic: maps outermost,
//! then `model`, then the other config axes by name, then `seed` innermost.

use super::super::input::{bad, glob_maps};
use anyhow::{bail, Result};
use gridnav::agent::TrainConfig;
use gridnav::gpu::DeviceKind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The sweep file as written.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    base: Option<PathBuf>,
    #[serde(default)]
    compare: bool,
    device: Option<String>,
    #[serde(default)]
    row: usize,
    #[serde(default)]
    config: toml::Table,
    #[serde(default)]
    axes: toml::Table,
}

/// One axis: a config field (or `map`) and its values, in the order given.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    pub name: String,
    pub values: Vec<serde_json::Value>,
}

/// A parsed, checked sweep.
#[derive(Debug)]
pub struct Sweep {
    /// Where it came from (for messages and sweep.json).
    pub source: String,
    pub compare: bool,
    /// `--device` of every run: one device or a comma-separated list.
    pub device: String,
    pub row: usize,
    /// The config before the axes are applied (defaults < base < [config]).
    pub base: TrainConfig,
    /// The map files (absolute); empty: train's default map.
    pub maps: Vec<PathBuf>,
    /// The config axes in expansion order (`model` first, then by name, `seed` last).
    pub axes: Vec<(String, Vec<toml::Value>)>,
}

/// One run of a sweep: a line of tasks.jsonl.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Task {
    pub index: usize,
    /// The run's name: its folder under `DIR/runs/`.
    pub name: String,
    /// The map file (absolute), or `None` for train's default map.
    pub map: Option<String>,
    /// The map's name in tables (its file stem).
    pub map_name: String,
    /// `<map>.scen` when it exists: the run trains on its row `row`; without one, on random pairs.
    pub scen: Option<String>,
    pub row: usize,
    pub device: String,
    /// The run's value on every axis (`map`, the config axes, `seed`), in axis order.
    pub setting: serde_json::Map<String, serde_json::Value>,
    /// The resolved config of the run.
    pub config: TrainConfig,
}

impl Task {
    /// The run folder, relative to the sweep folder.
    pub fn run_dir(&self, sweep_dir: &Path) -> PathBuf {
        sweep_dir.join("runs").join(&self.name)
    }

    /// The setting without the seed: the runs averaged into one row share it.
    pub fn group_key(&self) -> Vec<(String, String)> {
        self.setting.iter().filter(|(k, _)| k.as_str() != "seed").map(|(k, v)| (k.clone(), value_text(v))).collect()
    }
}

/// A JSON value as it reads in names and tables: strings without quotes.
pub fn value_text(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn toml_to_json(v: &toml::Value) -> serde_json::Value {
    serde_json::to_value(v).expect("a TOML value converts to JSON")
}

/// The config fields (the keys a config TOML may hold).
fn config_fields() -> Vec<String> {
    match toml::Value::try_from(TrainConfig::default()).expect("the config serialises") {
        toml::Value::Table(t) => t.keys().cloned().collect(),
        _ => unreachable!("a struct serialises to a table"),
    }
}

/// `cfg` with `key = value` set, checked.
fn with_field(cfg: &TrainConfig, key: &str, value: &toml::Value) -> std::result::Result<TrainConfig, String> {
    let mut table = toml::Value::try_from(cfg).expect("the config serialises");
    table.as_table_mut().expect("a table").insert(key.to_string(), value.clone());
    let cfg: TrainConfig = table.try_into().map_err(|e: toml::de::Error| e.message().trim().to_string())?;
    cfg.validate().map_err(|e| e.to_string())?;
    Ok(cfg)
}

impl Sweep {
    /// Read and check a sweep file: every axis a list of distinct values that each make a valid
    /// config, every map readable by name, the device a known one.
    pub fn from_file(path: &Path) -> Result<Sweep> {
        let src = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| bad(format!("{src}: {e}")))?;
        let file: SweepFile = toml::from_str(&text).map_err(|e| bad(format!("{src}: {}", e.message().trim())))?;
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        Sweep::from_parts(src, dir, file)
    }

    /// Parse a sweep from TOML text whose relative paths are relative to `dir`.
    #[cfg(test)]
    pub fn parse_text(text: &str, dir: &Path) -> Result<Sweep> {
        let file: SweepFile = toml::from_str(text).map_err(|e| bad(format!("sweep: {}", e.message().trim())))?;
        Sweep::from_parts("sweep".into(), dir, file)
    }

    fn from_parts(src: String, dir: &Path, file: SweepFile) -> Result<Sweep> {
        let err = |m: String| bad(format!("{src}: {m}"));
        let resolve = |p: &Path| if p.is_absolute() { p.to_path_buf() } else { dir.join(p) };
        // defaults < base < [config]
        let mut base = match &file.base {
            Some(b) => TrainConfig::from_toml(&resolve(b)).map_err(|e| err(format!("base: {e}")))?,
            None => TrainConfig::default(),
        };
        let fields = config_fields();
        for (key, value) in &file.config {
            if !fields.contains(key) {
                return Err(err(format!("[config]: unknown config field `{key}` (the fields are those of `gridnav train --help`)")));
            }
            base = with_field(&base, key, value).map_err(|m| err(format!("[config] {key}: {m}")))?;
        }
        let device = file.device.unwrap_or_else(|| "auto".into());
        for d in device.split(',') {
            <DeviceKind as clap::ValueEnum>::from_str(d.trim(), true)
                .map_err(|_| err(format!("device `{d}` is not one of auto, gpu, software, cpu")))?;
        }

        let mut maps = Vec::new();
        let mut axes: Vec<(String, Vec<toml::Value>)> = Vec::new();
        for (key, value) in &file.axes {
            match key.as_str() {
                "maps" => {
                    let patterns: Vec<String> = match value {
                        toml::Value::String(s) => vec![s.clone()],
                        toml::Value::Array(a) => a
                            .iter()
                            .map(|v| {
                                v.as_str()
                                    .map(String::from)
                                    .ok_or_else(|| err("axes.maps: every entry must be a path or glob string".into()))
                            })
                            .collect::<Result<_>>()?,
                        _ => return Err(err("axes.maps must be a glob or a list of map files and globs".into())),
                    };
                    for p in patterns {
                        let pattern = resolve(Path::new(&p)).display().to_string();
                        for m in glob_maps(&pattern).map_err(|e| err(format!("axes.maps: {e}")))? {
                            let abs = std::path::absolute(&m).map_err(|e| err(format!("{}: {e}", m.display())))?;
                            if !maps.contains(&abs) {
                                maps.push(abs);
                            }
                        }
                    }
                }
                "seeds" => {
                    let n = value
                        .as_integer()
                        .filter(|n| *n >= 1)
                        .ok_or_else(|| err("axes.seeds must be a positive count (seeds 0..N); use `seed = [..]` for a list".into()))?;
                    if file.axes.contains_key("seed") {
                        return Err(err("axes: give `seeds = N` or `seed = [..]`, not both".into()));
                    }
                    axes.push(("seed".into(), (0..n).map(toml::Value::Integer).collect()));
                }
                _ if fields.contains(key) => {
                    let toml::Value::Array(values) = value else {
                        return Err(err(format!("axes.{key} must be a list of values (a value for every run goes under [config])")));
                    };
                    if values.is_empty() {
                        return Err(err(format!("axes.{key} is empty")));
                    }
                    let mut seen = BTreeSet::new();
                    for v in values {
                        if !seen.insert(v.to_string()) {
                            return Err(err(format!("axes.{key}: the value {v} is listed twice")));
                        }
                        with_field(&base, key, v).map_err(|m| err(format!("axes.{key} = {v}: {m}")))?;
                    }
                    axes.push((key.clone(), values.clone()));
                }
                _ => return Err(err(format!("axes: unknown axis `{key}` (an axis is maps, seeds or a config field)"))),
            }
        }
        // model first, then the others by name, seed last
        let rank = |n: &str| match n {
            "model" => 0,
            "seed" => 2,
            _ => 1,
        };
        axes.sort_by(|a, b| (rank(&a.0), &a.0).cmp(&(rank(&b.0), &b.0)));
        let mut stems = BTreeSet::new();
        for m in &maps {
            if !stems.insert(stem(m)) {
                return Err(err(format!("axes.maps: two maps are named `{}` (runs are named by the map's file name)", stem(m))));
            }
        }
        if file.compare {
            if maps.is_empty() {
                return Err(err("compare = true needs axes.maps".into()));
            }
            if let Some((other, _)) = axes.iter().find(|(n, _)| n != "model" && n != "seed") {
                return Err(err(format!("compare = true: axis `{other}`: a comparison's axes are maps, model and seeds only")));
            }
            for m in &maps {
                compare_query(m, file.row)?;
            }
        }
        Ok(Sweep { source: src, compare: file.compare, device, row: file.row, base, maps, axes })
    }

    /// The tasks, numbered from 0 in expansion order.
    pub fn expand(&self) -> Result<Vec<Task>> {
        let maps: Vec<Option<&PathBuf>> = if self.maps.is_empty() { vec![None] } else { self.maps.iter().map(Some).collect() };
        let combos = product(&self.axes);
        let mut tasks = Vec::with_capacity(maps.len() * combos.len());
        let mut names = BTreeSet::new();
        for map in maps {
            let map_name = map.map_or_else(|| stem(Path::new(super::super::input::DEFAULT_MAP_NAME)), |m| stem(m));
            let scen = map.map(|m| scen_of(m)).filter(|s| s.exists());
            for combo in &combos {
                let mut cfg = self.base.clone();
                let mut setting = serde_json::Map::new();
                if !self.maps.is_empty() {
                    setting.insert("map".into(), serde_json::Value::String(map_name.clone()));
                }
                for ((key, _), value) in self.axes.iter().zip(combo) {
                    cfg = with_field(&cfg, key, value).map_err(|m| bad(format!("{}: axes.{key} = {value}: {m}", self.source)))?;
                    setting.insert(key.clone(), toml_to_json(value));
                }
                let name = run_name(&map_name, &cfg, &self.axes, combo);
                if !names.insert(name.clone()) {
                    bail!(bad(format!("{}: two runs would both be named `{name}`", self.source)));
                }
                tasks.push(Task {
                    index: tasks.len(),
                    name,
                    map: map.map(|m| m.display().to_string()),
                    map_name: map_name.clone(),
                    scen: scen.as_ref().map(|s| s.display().to_string()),
                    row: self.row,
                    device: self.device.clone(),
                    setting,
                    config: cfg,
                });
            }
        }
        Ok(tasks)
    }

    /// The axes as sweep.json records them: `map` (if given) first, then the config axes.
    pub fn axis_list(&self) -> Vec<Axis> {
        let mut out = Vec::new();
        if !self.maps.is_empty() {
            out.push(Axis { name: "map".into(), values: self.maps.iter().map(|m| serde_json::Value::String(stem(m))).collect() });
        }
        out.extend(self.axes.iter().map(|(n, v)| Axis { name: n.clone(), values: v.iter().map(toml_to_json).collect() }));
        out
    }
}

/// The query `compare` scores on a map: row `row` of its `<map>.scen`, checked.
pub fn compare_query(map: &Path, row: usize) -> Result<(gridnav::map::Grid, gridnav::map::Pos, gridnav::map::Pos)> {
    let grid = gridnav::map::read_map(map)?;
    let scen = scen_of(map);
    if !scen.exists() {
        bail!(bad(format!("{}: needs {} for its start and goal", map.display(), scen.display())));
    }
    let rows = gridnav::map::read_scen(&scen)?;
    let n = rows.len();
    let r = rows.into_iter().nth(row).ok_or_else(|| bad(format!("{}: no row {row} (the file has {n} rows, 0-based)", scen.display())))?;
    gridnav::plan::check_query(&grid, r.start, r.goal)?;
    Ok((grid, r.start, r.goal))
}

/// Every combination of the axes' values, the last axis fastest (one empty combination for no axes).
fn product(axes: &[(String, Vec<toml::Value>)]) -> Vec<Vec<toml::Value>> {
    let mut out = vec![Vec::new()];
    for (_, values) in axes {
        out = out.into_iter().flat_map(|c| values.iter().map(move |v| [c.clone(), vec![v.clone()]].concat())).collect();
    }
    out
}

/// `<map>-<model>[-<field>=<value>...]-seed<S>`, with characters outside `[A-Za-z0-9._=-]` as `_`.
fn run_name(map: &str, cfg: &TrainConfig, axes: &[(String, Vec<toml::Value>)], combo: &[toml::Value]) -> String {
    let mut parts = vec![map.to_string(), super::super::input::model_name(cfg.model).to_string()];
    for ((key, _), value) in axes.iter().zip(combo) {
        if key != "model" && key != "seed" {
            parts.push(format!("{key}={}", value_text(&toml_to_json(value))));
        }
    }
    parts.push(format!("seed{}", cfg.seed));
    parts.join("-").chars().map(|c| if c.is_ascii_alphanumeric() || "._=-".contains(c) { c } else { '_' }).collect()
}

pub fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default()
}

/// A map's scenario file: `<map>.scen`.
pub fn scen_of(map: &Path) -> PathBuf {
    PathBuf::from(format!("{}.scen", map.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use gridnav::nn::Model;

    fn root() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
    }

    #[test]
    fn expands_the_product_in_a_fixed_order() {
        let s = Sweep::parse_text(
            "device = \"cpu\"\n[config]\niterations = 300\n[axes]\nseeds = 2\nlr = [0.001, 0.003]\nmodel = [\"mlp\", \"gru\"]\nmaps = [\"maps/paper-10x10-1*.map\"]\n",
            &root(),
        )
        .unwrap();
        let tasks = s.expand().unwrap();
        // 1 map (paper-10x10-10) x 2 models x 2 lr x 2 seeds
        assert_eq!(tasks.len(), 8);
        let names: Vec<&str> = tasks.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "paper-10x10-10-mlp-lr=0.001-seed0",
                "paper-10x10-10-mlp-lr=0.001-seed1",
                "paper-10x10-10-mlp-lr=0.003-seed0",
                "paper-10x10-10-mlp-lr=0.003-seed1",
                "paper-10x10-10-gru-lr=0.001-seed0",
                "paper-10x10-10-gru-lr=0.001-seed1",
                "paper-10x10-10-gru-lr=0.003-seed0",
                "paper-10x10-10-gru-lr=0.003-seed1",
            ]
        );
        for (i, t) in tasks.iter().enumerate() {
            assert_eq!(t.index, i);
            assert_eq!(t.config.iterations, 300);
            assert_eq!(t.device, "cpu");
            assert!(t.scen.as_deref().unwrap().ends_with("paper-10x10-10.map.scen"));
        }
        assert_eq!(tasks[5].config.model, Model::Gru);
        assert_eq!(tasks[5].config.lr, 0.001);
        assert_eq!(tasks[5].config.seed, 1);
        let keys: Vec<&str> = tasks[5].setting.keys().map(|k| k.as_str()).collect();
        assert_eq!(keys, ["map", "model", "lr", "seed"]);
        // the rows average over seeds only
        assert_eq!(tasks[4].group_key(), tasks[5].group_key());
        assert_ne!(tasks[5].group_key(), tasks[6].group_key());
        // deterministic: the same file expands to the same list
        assert_eq!(s.expand().unwrap(), tasks);
    }

    #[test]
    fn no_axes_is_one_run_of_the_base_config() {
        let s = Sweep::parse_text("[config]\nseed = 7\nmodel = \"mlp\"\n", &root()).unwrap();
        let tasks = s.expand().unwrap();
        assert_eq!(tasks.len(), 1);
        assert_eq!(tasks[0].name, "paper-20x20-20-mlp-seed7");
        assert_eq!(tasks[0].map, None);
        assert!(tasks[0].setting.is_empty());
        assert_eq!(tasks[0].device, "auto");
    }

    #[test]
    fn a_base_config_file_is_the_starting_point() {
        let dir = std::env::temp_dir().join(format!("gridnav-sweep-base-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("base.toml"), "hidden = 16\nlr = 0.002\n").unwrap();
        let s = Sweep::parse_text("base = \"base.toml\"\n[config]\nlr = 0.005\n[axes]\nseed = [3, 9]\n", &dir).unwrap();
        let tasks = s.expand().unwrap();
        assert_eq!(
            tasks.iter().map(|t| (t.config.hidden, t.config.lr, t.config.seed)).collect::<Vec<_>>(),
            [(16, 0.005, 3), (16, 0.005, 9)]
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bad_sweeps_are_named() {
        let e = |text: &str| Sweep::parse_text(text, &root()).unwrap_err().to_string();
        assert!(e("[axes]\nlrr = [1]\n").contains("unknown axis `lrr`"));
        assert!(e("[axes]\nlr = 0.001\n").contains("axes.lr must be a list"));
        assert!(e("[axes]\nlr = []\n").contains("axes.lr is empty"));
        assert!(e("[axes]\nlr = [0.001, 0.001]\n").contains("listed twice"));
        assert!(
            e("[axes]\nlr = [-1.0]\n").contains("axes.lr = -1.0: config: lr = -1 must be a positive number"),
            "{}",
            e("[axes]\nlr = [-1.0]\n")
        );
        assert!(
            e("[axes]\nmodel = [\"lstm\"]\n").contains("axes.model = \"lstm\": unknown variant `lstm`, expected `gru` or `mlp`"),
            "{}",
            e("[axes]\nmodel = [\"lstm\"]\n")
        );
        assert!(e("[axes]\nseeds = 0\n").contains("axes.seeds must be a positive count"));
        assert!(e("[axes]\nseeds = 2\nseed = [1]\n").contains("not both"));
        assert!(e("[axes]\nmaps = [\"maps/nothing-*.map\"]\n").contains("matches no file"));
        assert!(e("[config]\nbatchsize = 3\n").contains("unknown config field `batchsize`"));
        assert!(e("device = \"tpu\"\n").contains("device `tpu`"));
        assert!(e("compare = true\n").contains("compare = true needs axes.maps"));
        assert!(e("compare = true\n[axes]\nmaps = \"maps/paper-10x10-10.map\"\nlr = [0.001, 0.002]\n")
            .contains("axis `lr`: a comparison's axes are"));
        assert!(e("frobnicate = 1\n").contains("unknown field `frobnicate`"));
    }
}
