//! What `compare` measures: the algorithms ([`Algo`], with their names and drawing styles in
//! one place), the samples of one algorithm on one map ([`Samples`]), all of one map's
//! ([`MapResults`]) and the one row type written to results.md, results.csv and the --json
//! lines ([`ResultRow`]).

use gridnav::agent::eval::Reference;
use gridnav::map::{Grid, Movers, Pos};
use gridnav::nn::Model;
use gridnav::render::{self, Color, Style};
use serde::{Serialize, Serializer};

/// The algorithms of the comparison, in table order: [`Algo::ALL`] on a map without movers,
/// [`Algo::DYNAMIC`] on a map with a `<map>.movers` sidecar.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algo {
    /// The reward optimum (the reference row).
    ValueIteration,
    Astar,
    Aco,
    /// DDQN with the MLP net.
    Ddqn,
    GruDdqn,
    /// Among movers: the reward optimum of the value iteration over (cell, t mod P) (the
    /// reference of `return_regret`).
    SpaceTimeValueIteration,
    /// Among movers: space-time A*, the shortest collision-free path (the reference of
    /// `length_ratio`).
    SpaceTimeAstar,
    /// Among movers: A* replanned every step on what the scan sees (`plan::replan`).
    ReplanAstar,
    /// Among movers: ACO replanned every step on what the scan sees, one run per seed.
    ReplanAco,
    /// Among movers: the static A* path executed blindly, ignoring the movers.
    BlindAstar,
}

/// Number of [`Algo`] variants.
const ALGOS: usize = 10;

impl Algo {
    /// The rows of a map without movers (the static comparison).
    pub const ALL: [Algo; 5] = [Algo::ValueIteration, Algo::Astar, Algo::Aco, Algo::Ddqn, Algo::GruDdqn];

    /// The rows of a map with movers.
    pub const DYNAMIC: [Algo; 7] = [
        Algo::SpaceTimeValueIteration,
        Algo::SpaceTimeAstar,
        Algo::ReplanAstar,
        Algo::ReplanAco,
        Algo::BlindAstar,
        Algo::Ddqn,
        Algo::GruDdqn,
    ];

    /// The name in tables, CSV and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Algo::ValueIteration => "value-iteration",
            Algo::Astar => "astar",
            Algo::Aco => "aco",
            Algo::Ddqn => "ddqn",
            Algo::GruDdqn => "gru-ddqn",
            Algo::SpaceTimeValueIteration => "spacetime-value-iteration",
            Algo::SpaceTimeAstar => "spacetime-astar",
            Algo::ReplanAstar => "replan-astar",
            Algo::ReplanAco => "replan-aco",
            Algo::BlindAstar => "blind-astar",
        }
    }

    /// The label in figure legends.
    pub fn label(self) -> &'static str {
        match self {
            Algo::ValueIteration => "reward optimum (VI)",
            Algo::Astar => "A*",
            Algo::Aco => "ACO",
            Algo::Ddqn => "DDQN",
            Algo::GruDdqn => "GRU-DDQN",
            Algo::SpaceTimeValueIteration => "reward optimum (space-time VI)",
            Algo::SpaceTimeAstar => "space-time A*",
            Algo::ReplanAstar => "replanning A*",
            Algo::ReplanAco => "replanning ACO",
            Algo::BlindAstar => "A* ignoring the movers",
        }
    }

    /// Colour and line style in the figures.
    pub fn style(self) -> (Color, Style) {
        match self {
            Algo::ValueIteration | Algo::SpaceTimeValueIteration => (render::TEAL, Style::Dashed),
            Algo::Astar | Algo::SpaceTimeAstar => (render::ORANGE, Style::Solid),
            Algo::Aco => (render::PURPLE, Style::Solid),
            Algo::Ddqn => (render::YELLOW, Style::Dashed),
            Algo::GruDdqn => (render::BLUE, Style::Solid),
            Algo::ReplanAstar => (render::MAGENTA, Style::Solid),
            Algo::ReplanAco => (render::PURPLE, Style::Dashed),
            Algo::BlindAstar => (DARK_RED, Style::Dashed),
        }
    }

    /// The learner that trains `model`.
    pub fn of_model(model: Model) -> Algo {
        match model {
            Model::Mlp => Algo::Ddqn,
            Model::Gru => Algo::GruDdqn,
        }
    }
}

/// The colour of the blind A* path (apart from the movers' colours and the other paths).
const DARK_RED: Color = [170, 30, 30];

impl Serialize for Algo {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// One algorithm's runs on one map: one entry per run in every measure it has (NaN where a run
/// has no value, e.g. the length of a run that missed the goal); a measure that does not apply
/// to the algorithm (return regret of A* and ACO, time to optimal of the planners) stays empty.
#[derive(Default, Clone)]
pub struct Samples {
    pub length: Vec<f64>,
    pub ratio: Vec<f64>,
    pub regret: Vec<f64>,
    /// Every run records its time, so its length is the number of runs.
    pub time_s: Vec<f64>,
    /// Learners: seconds and episodes until the greedy path was first reward-optimal.
    pub to_optimal_s: Vec<f64>,
    pub episodes_to_optimal: Vec<f64>,
    pub success: Vec<f64>,
    /// Among movers: 1 for a run whose path collided with a mover or an obstacle, else 0 (empty
    /// on a map without movers).
    pub collision: Vec<f64>,
    /// Learners, per seed: (env steps, greedy path length or NaN) at every log.
    pub curves: Vec<Vec<(f64, f64)>>,
    /// Learners among movers, per seed: the training curves of metrics.csv at every log (the
    /// paper's Figs. 11-13).
    pub logs: Vec<Vec<LogPoint>>,
    /// The path of the first run (seed 0), if it has one.
    pub path: Option<Vec<Pos>>,
}

/// One metrics.csv row of a learner run, as the training figures draw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogPoint {
    pub iteration: f64,
    /// Mean Q of the batch (metrics.csv `mean_q`).
    pub mean_q: f64,
    /// Mean discounted return of the training episodes finished in the interval (`mean_return`;
    /// NaN when none finished).
    pub mean_return: f64,
    pub loss: f64,
}

/// One map's query, its movers (if it has a sidecar), reference and the samples of every
/// algorithm.
pub struct MapResults {
    pub name: String,
    pub grid: Grid,
    pub movers: Option<Movers>,
    pub start: Pos,
    pub goal: Pos,
    pub reference: Reference,
    samples: [Samples; ALGOS],
}

impl MapResults {
    /// `movers`: the map's movers, `None` (or an empty set) for a map without.
    pub fn new(name: String, grid: Grid, movers: Option<Movers>, start: Pos, goal: Pos, reference: Reference) -> Self {
        let movers = movers.filter(|m| !m.is_empty());
        MapResults { name, grid, movers, start, goal, reference, samples: Default::default() }
    }

    /// The map's rows: [`Algo::DYNAMIC`] with movers, else [`Algo::ALL`].
    pub fn algos(&self) -> &'static [Algo] {
        if self.movers.is_some() {
            &Algo::DYNAMIC
        } else {
            &Algo::ALL
        }
    }

    pub fn get(&self, algo: Algo) -> &Samples {
        &self.samples[algo as usize]
    }

    pub fn get_mut(&mut self, algo: Algo) -> &mut Samples {
        &mut self.samples[algo as usize]
    }

    /// The table rows, in [`MapResults::algos`] order.
    pub fn rows(&self, preset: &'static str) -> Vec<ResultRow> {
        self.algos().iter().map(|&a| ResultRow::new(&self.name, a, preset, self.get(a))).collect()
    }
}

/// Mean over the finite values; `None` when there are none.
pub fn mean(v: &[f64]) -> Option<f64> {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    (!f.is_empty()).then(|| f.iter().sum::<f64>() / f.len() as f64)
}

/// Sample standard deviation over the finite values: 0 for one value, `None` for none.
pub fn std(v: &[f64]) -> Option<f64> {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    let m = mean(&f)?;
    if f.len() < 2 {
        return Some(0.0);
    }
    Some((f.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (f.len() - 1) as f64).sqrt())
}

/// One (map, algorithm) row: mean and standard deviation over the runs of each measure
/// (`None`, written as null in JSON and empty in CSV, where no run has a value).
#[derive(Clone, Debug, Serialize)]
pub struct ResultRow {
    pub map: String,
    pub algo: Algo,
    pub preset: &'static str,
    /// Number of runs (1 for the deterministic planners A* and value iteration).
    pub seeds: usize,
    pub length_mean: Option<f64>,
    pub length_std: Option<f64>,
    pub length_ratio_mean: Option<f64>,
    pub length_ratio_std: Option<f64>,
    pub return_regret_mean: Option<f64>,
    pub return_regret_std: Option<f64>,
    pub time_s_mean: Option<f64>,
    pub time_s_std: Option<f64>,
    pub time_to_optimal_s_mean: Option<f64>,
    pub time_to_optimal_s_std: Option<f64>,
    pub episodes_to_optimal_mean: Option<f64>,
    pub episodes_to_optimal_std: Option<f64>,
    /// Share of runs that reached the goal.
    pub success_rate: Option<f64>,
    /// Among movers only (absent from CSV and JSON on a map without): share of runs whose path
    /// collided.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collision_rate: Option<f64>,
}

impl ResultRow {
    pub fn new(map: &str, algo: Algo, preset: &'static str, s: &Samples) -> Self {
        ResultRow {
            map: map.to_string(),
            algo,
            preset,
            seeds: s.time_s.len(),
            length_mean: mean(&s.length),
            length_std: std(&s.length),
            length_ratio_mean: mean(&s.ratio),
            length_ratio_std: std(&s.ratio),
            return_regret_mean: mean(&s.regret),
            return_regret_std: std(&s.regret),
            time_s_mean: mean(&s.time_s),
            time_s_std: std(&s.time_s),
            time_to_optimal_s_mean: mean(&s.to_optimal_s),
            time_to_optimal_s_std: std(&s.to_optimal_s),
            episodes_to_optimal_mean: mean(&s.episodes_to_optimal),
            episodes_to_optimal_std: std(&s.episodes_to_optimal),
            success_rate: mean(&s.success),
            collision_rate: mean(&s.collision),
        }
    }

    /// The row as an ordered JSON object (the field order above): the source of the CSV
    /// columns and of the --json lines.
    fn fields(&self) -> serde_json::Map<String, serde_json::Value> {
        match serde_json::to_value(self).expect("a ResultRow serialises") {
            serde_json::Value::Object(m) => m,
            _ => unreachable!("a struct serialises to an object"),
        }
    }

    /// One --json line.
    pub fn json(&self) -> String {
        serde_json::to_string(self).expect("a ResultRow serialises")
    }

    /// One --json line with `extra` keys after the row's (a sweep's axis values).
    pub fn json_with(&self, extra: &[(String, serde_json::Value)]) -> String {
        let mut m = self.fields();
        m.extend(extra.iter().cloned());
        serde_json::to_string(&m).expect("a map serialises")
    }
}

/// results.csv: a header of the [`ResultRow`] field names, one line per row, an empty field
/// where a value is missing.
pub fn csv(rows: &[ResultRow]) -> String {
    csv_with(rows, &[])
}

/// Extra columns of a table: a header and one cell per row (a sweep's axis values).
pub type Extra = (String, Vec<String>);

/// [`csv`] with `extra` columns after the [`ResultRow`] ones. The columns are every field any
/// row has, in field order (`collision_rate` only when some row is among movers; empty for the
/// others).
pub fn csv_with(rows: &[ResultRow], extra: &[Extra]) -> String {
    let fields: Vec<_> = rows.iter().map(|r| r.fields()).collect();
    let mut keys: Vec<&str> = Vec::new();
    for f in &fields {
        for k in f.keys() {
            if !keys.contains(&k.as_str()) {
                keys.push(k);
            }
        }
    }
    let mut out = String::new();
    for (i, f) in fields.iter().enumerate() {
        if i == 0 {
            let mut header = keys.clone();
            header.extend(extra.iter().map(|e| e.0.as_str()));
            out.push_str(&header.join(","));
            out.push('\n');
        }
        let mut values: Vec<String> = keys.iter().map(|k| f.get(*k).map(csv_field).unwrap_or_default()).collect();
        values.extend(extra.iter().map(|e| csv_field(&serde_json::Value::String(e.1[i].clone()))));
        out.push_str(&values.join(","));
        out.push('\n');
    }
    out
}

fn csv_field(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => String::new(),
        // plain decimal notation (Rust's f64 Display), not serde_json's exponent form
        serde_json::Value::Number(n) => match n.as_u64() {
            Some(u) => u.to_string(),
            None => n.as_f64().map(|x| x.to_string()).unwrap_or_default(),
        },
        serde_json::Value::String(s) if s.contains([',', '"', '\n']) => format!("\"{}\"", s.replace('"', "\"\"")),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// `x` with `digits` decimals, "-" when missing. A value that rounds to zero prints as
/// 0.000..., never with a minus sign (a regret of -1e-9 is rounding noise, not a finding).
pub fn num(x: Option<f64>, digits: usize) -> String {
    match x {
        Some(x) if x.is_finite() => {
            let s = format!("{x:.digits$}");
            match s.strip_prefix('-') {
                Some(rest) if rest.bytes().all(|b| b == b'0' || b == b'.') => rest.to_string(),
                _ => s,
            }
        }
        _ => "-".into(),
    }
}

/// "mean ± std", or the mean alone for one run or no spread, "-" when missing.
fn cell(mean: Option<f64>, std: Option<f64>, digits: usize) -> String {
    match (mean, std) {
        (None, _) => "-".into(),
        (Some(_), Some(s)) if s > 0.0 => format!("{} ± {}", num(mean, digits), num(std, digits)),
        (Some(_), _) => num(mean, digits),
    }
}

/// A markdown table column: its header and how a row's cell reads.
type Column = (&'static str, fn(&ResultRow) -> String);

/// The columns of the results.md tables.
const COLUMNS: [Column; 9] = [
    ("algorithm", |r| r.algo.name().to_string()),
    ("runs", |r| r.seeds.to_string()),
    ("path length", |r| cell(r.length_mean, r.length_std, 3)),
    ("length ratio", |r| cell(r.length_ratio_mean, r.length_ratio_std, 3)),
    ("return regret", |r| cell(r.return_regret_mean, r.return_regret_std, 4)),
    ("time (s)", |r| cell(r.time_s_mean, r.time_s_std, 4)),
    ("time to optimal (s)", |r| cell(r.time_to_optimal_s_mean, r.time_to_optimal_s_std, 2)),
    ("episodes to optimal", |r| cell(r.episodes_to_optimal_mean, r.episodes_to_optimal_std, 0)),
    ("success", |r| num(r.success_rate, 2)),
];

/// One map's results.md table.
pub fn markdown_table(rows: &[ResultRow]) -> String {
    markdown_table_with(rows, &[])
}

/// The column after `success` in the tables of a map with movers.
const COLLISIONS: Column = ("collisions", |r| num(r.collision_rate, 2));

/// [`markdown_table`] with `extra` columns after the algorithm (a sweep's axis values). A
/// `collisions` column ends the table when some row has a collision rate (a map with movers).
pub fn markdown_table_with(rows: &[ResultRow], extra: &[Extra]) -> String {
    let mut columns = COLUMNS.to_vec();
    if rows.iter().any(|r| r.collision_rate.is_some()) {
        columns.push(COLLISIONS);
    }
    let line = |cells: Vec<String>| format!("| {} |\n", cells.join(" | "));
    let mut header: Vec<String> = vec![columns[0].0.to_string()];
    header.extend(extra.iter().map(|e| e.0.clone()));
    header.extend(columns[1..].iter().map(|c| c.0.to_string()));
    let mut out = line(header);
    out.push_str(&format!("|{}\n", "---|".repeat(columns.len() + extra.len())));
    for (i, r) in rows.iter().enumerate() {
        let mut cells = vec![(columns[0].1)(r)];
        cells.extend(extra.iter().map(|e| e.1[i].clone()));
        cells.extend(columns[1..].iter().map(|c| (c.1)(r)));
        out.push_str(&line(cells));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn num_never_prints_negative_zero_or_nan() {
        assert_eq!(num(Some(-0.0), 4), "0.0000");
        assert_eq!(num(Some(-0.00004), 4), "0.0000");
        assert_eq!(num(Some(-0.00005001), 4), "-0.0001");
        assert_eq!(num(Some(-12.5), 1), "-12.5");
        assert_eq!(num(Some(f64::NAN), 2), "-");
        assert_eq!(num(None, 2), "-");
    }

    #[test]
    fn cell_shows_the_spread_only_when_there_is_one() {
        assert_eq!(cell(Some(1.5), Some(0.25), 2), "1.50 ± 0.25");
        assert_eq!(cell(Some(1.5), Some(0.0), 2), "1.50");
        assert_eq!(cell(None, None, 2), "-");
    }

    #[test]
    fn stats_skip_missing_values() {
        assert_eq!(mean(&[1.0, f64::NAN, 3.0]), Some(2.0));
        assert_eq!(std(&[1.0, f64::NAN, 3.0]), Some(2f64.sqrt()));
        assert_eq!(std(&[4.0]), Some(0.0));
        assert_eq!(mean(&[f64::NAN]), None);
        assert_eq!(std(&[]), None);
    }

    #[test]
    fn one_row_type_feeds_csv_json_and_markdown() {
        let s = Samples { length: vec![10.0, f64::NAN], time_s: vec![0.5, 1.5], success: vec![1.0, 0.0], ..Default::default() };
        let row = ResultRow::new("m,1", Algo::Aco, "clearance", &s);
        let csv = csv(std::slice::from_ref(&row));
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(&header[..5], &["map", "algo", "preset", "seeds", "length_mean"]);
        assert_eq!(header.len(), 17);
        assert_eq!(lines.next().unwrap(), "\"m,1\",aco,clearance,2,10,0,,,,,1,0.7071067811865476,,,,,0.5");
        let json: serde_json::Value = serde_json::from_str(&row.json()).unwrap();
        assert_eq!(json["algo"], "aco");
        assert_eq!(json["seeds"], 2);
        assert!(json["return_regret_mean"].is_null());
        let md = markdown_table(&[row]);
        assert_eq!(md.lines().nth(2).unwrap(), "| aco | 2 | 10.000 | - | - | 1.0000 ± 0.7071 | - | - | 0.50 |");
    }

    #[test]
    fn collisions_column_only_among_movers() {
        let s = Samples { length: vec![10.0], time_s: vec![0.5], success: vec![1.0], ..Default::default() };
        let hit = Samples { collision: vec![1.0, 0.0], time_s: vec![0.1, 0.2], success: vec![0.0, 1.0], ..Default::default() };
        let rows = [ResultRow::new("a", Algo::Astar, "dynamic", &s), ResultRow::new("b", Algo::BlindAstar, "dynamic", &hit)];
        // one table per map: the static one has no collisions column
        let plain = markdown_table(&rows[..1]);
        assert!(plain.lines().next().unwrap().ends_with("| success |"), "{plain}");
        let md = markdown_table(&rows[1..]);
        let lines: Vec<&str> = md.lines().collect();
        assert!(lines[0].ends_with("| success | collisions |"), "{md}");
        assert_eq!(lines[1], format!("|{}", "---|".repeat(10)));
        assert!(lines[2].starts_with("| blind-astar | 2 |") && lines[2].ends_with("| 0.50 | 0.50 |"), "{md}");
        // the CSV of both: one more column, empty for the row without movers
        let csv = csv(&rows);
        let lines: Vec<&str> = csv.lines().collect();
        assert!(lines[0].ends_with(",success_rate,collision_rate"), "{csv}");
        assert!(lines[1].starts_with("a,astar,dynamic,1,") && lines[1].ends_with(",1,"), "{csv}");
        assert!(lines[2].starts_with("b,blind-astar,dynamic,2,") && lines[2].ends_with(",0.5,0.5"), "{csv}");
        let json: serde_json::Value = serde_json::from_str(&rows[0].json()).unwrap();
        assert!(json.get("collision_rate").is_none(), "{json}");
    }

    #[test]
    fn extra_columns_follow_the_algorithm_in_markdown_and_end_the_csv() {
        let s = Samples { length: vec![10.0], time_s: vec![0.5], success: vec![1.0], ..Default::default() };
        let rows = [ResultRow::new("m", Algo::Ddqn, "clearance", &s), ResultRow::new("m", Algo::GruDdqn, "clearance", &s)];
        let extra = [("lr".to_string(), vec!["0.001".to_string(), "0.003".to_string()])];
        let md = markdown_table_with(&rows, &extra);
        let lines: Vec<&str> = md.lines().collect();
        assert!(lines[0].starts_with("| algorithm | lr | runs | path length |"), "{md}");
        assert_eq!(lines[1], format!("|{}", "---|".repeat(10)));
        assert!(lines[3].starts_with("| gru-ddqn | 0.003 | 1 | 10.000 |"), "{md}");
        let csv = csv_with(&rows, &extra);
        let lines: Vec<&str> = csv.lines().collect();
        assert!(lines[0].ends_with(",success_rate,lr"), "{csv}");
        assert!(lines[1].starts_with("m,ddqn,clearance,1,10,") && lines[1].ends_with(",1,0.001"), "{csv}");
    }
}
