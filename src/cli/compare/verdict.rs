//! The verdict paragraph of results.md: what the numbers say about the paper's claim
//! (GRU-DDQN 3-8% shorter paths and 5-8% less time than the other methods); among moving
//! obstacles ([`dynamic_verdict`]) whether GRU-DDQN beats DDQN outside the seed spread.

use super::results::{mean, num, Algo, ResultRow};
use gridnav::agent::train::OPTIMAL_REGRET;
use gridnav::map::Preset;

/// How much smaller GRU-DDQN's value is than another method's, in % of the other's:
/// positive = GRU-DDQN shorter (or faster), negative = longer (or slower).
fn pct(other: Option<f64>, gru: Option<f64>) -> Option<f64> {
    match (other, gru) {
        (Some(o), Some(g)) if o > 0.0 => Some(100.0 * (o - g) / o),
        _ => None,
    }
}

/// "+1.2%", "-0.4%", and "0.0%" for what rounds to zero (no signed zero).
fn signed(x: f64) -> String {
    let s = num(Some(x), 1);
    if s == "0.0" || s.starts_with('-') {
        format!("{s}%")
    } else {
        format!("+{s}%")
    }
}

fn list(v: &[f64]) -> String {
    v.iter().map(|x| signed(*x)).collect::<Vec<_>>().join(", ")
}

/// "1.2% shorter than" / "0.4% longer than" / "as long as" for what rounds to 0.0%
/// (`less`, `more`, `same` name the three cases).
fn words(x: f64, less: &str, more: &str, same: &str) -> String {
    match num(Some(x.abs()), 1) {
        zero if zero == "0.0" => same.to_string(),
        a if x > 0.0 => format!("{a}% {less}"),
        a => format!("{a}% {more}"),
    }
}

/// The verdict over every map's rows ([`Algo::ALL`] per map).
pub fn verdict(maps: &[Vec<ResultRow>], preset: Preset) -> String {
    let row = |rows: &'_ [ResultRow], a: Algo| rows.iter().find(|r| r.algo == a).cloned().expect("every map has a row per algorithm");
    let (mut vs_ddqn, mut vs_aco, mut time_vs_ddqn) = (Vec::new(), Vec::new(), Vec::new());
    let (mut gru_opt, mut ddqn_opt, mut gru_fail) = (0, 0, 0);
    let optimal = |r: &ResultRow| r.return_regret_mean.is_some_and(|x| x <= OPTIMAL_REGRET);
    for rows in maps {
        let (gru, ddqn, aco) = (row(rows, Algo::GruDdqn), row(rows, Algo::Ddqn), row(rows, Algo::Aco));
        vs_ddqn.extend(pct(ddqn.length_mean, gru.length_mean));
        vs_aco.extend(pct(aco.length_mean, gru.length_mean));
        time_vs_ddqn.extend(pct(ddqn.time_s_mean, gru.time_s_mean));
        gru_opt += optimal(&gru) as usize;
        ddqn_opt += optimal(&ddqn) as usize;
        gru_fail += gru.success_rate.is_none_or(|s| s < 1.0) as usize;
    }
    let mut out = String::from("## Verdict\n\n");
    out.push_str(&format!(
        "Reward `{preset}`, {} map(s). GRU-DDQN's greedy path was reward-optimal (mean return regret <= {OPTIMAL_REGRET}) on \
         {gru_opt} map(s), DDQN's on {ddqn_opt}; GRU-DDQN failed to reach the goal in some run on {gru_fail}. \
         The percentages compare GRU-DDQN with another method, in % of the other's value: positive = GRU-DDQN's path \
         shorter (its training faster), negative = longer (slower). ",
        maps.len()
    ));
    let (ddqn_m, aco_m, time_m) = (mean(&vs_ddqn), mean(&vs_aco), mean(&time_vs_ddqn));
    match ddqn_m {
        Some(m) => out.push_str(&format!(
            "On the {} map(s) where both reached the goal, GRU-DDQN's path was on average {} DDQN's (per map: {}). ",
            vs_ddqn.len(),
            words(m, "shorter than", "longer than", "as long as"),
            list(&vs_ddqn)
        )),
        None => out.push_str("On no map did both GRU-DDQN and DDQN reach the goal, so their path lengths are not compared. "),
    }
    match aco_m {
        Some(m) => out.push_str(&format!(
            "On the {} map(s) where both GRU-DDQN and ACO reached the goal, GRU-DDQN's path was on average {} ACO's (per map: {}). ",
            vs_aco.len(),
            words(m, "shorter than", "longer than", "as long as"),
            list(&vs_aco)
        )),
        None => out.push_str("On no map did both GRU-DDQN and ACO reach the goal, so their path lengths are not compared. "),
    }
    if let Some(m) = time_m {
        out.push_str(&format!(
            "GRU-DDQN's training took on average {} DDQN's (per map: {}). ",
            words(m, "less time than", "more time than", "as long as"),
            list(&time_vs_ddqn)
        ));
    }
    out.push_str(match (ddqn_m, aco_m, time_m) {
        (Some(d), Some(a), Some(t)) if d >= 3.0 && a >= 3.0 && t >= 5.0 => {
            "On these maps the data agree with the paper's claim of 3-8% shorter paths and 5-8% less time. "
        }
        (Some(_), Some(_), Some(_)) => {
            "On these maps the data do not support the paper's claim of 3-8% shorter paths and 5-8% less time than the other methods. "
        }
        _ => "The paper's claim of 3-8% shorter paths and 5-8% less time cannot be checked on these maps (a comparison above is missing). ",
    });
    out.push_str(
        "A* is the exact shortest path and nothing can be shorter; a length ratio above 1 for the value-iteration row is the \
         clearance the reward buys, so a learner matching that row is optimal for its reward even when longer than A*. ",
    );
    if preset == Preset::Paper2d {
        out.push_str("Under the literal `paper-2d` reward the value-iteration optimum usually avoids the goal (DESIGN section 3), so success rates, not lengths, are the finding for this preset. ");
    }
    out.push_str("Training times are wall time on this machine; planner times are per query.\n");
    out
}

/// How one map's learners compare among movers, by return regret (lower is better).
#[derive(Debug, PartialEq)]
enum Outcome {
    GruBetter,
    DdqnBetter,
    /// The difference is within the seed spread, or a learner has fewer than 2 runs.
    WithinSpread,
}

/// "k/n" of a share over `n` runs.
fn share(rate: Option<f64>, n: usize) -> String {
    format!("{}/{n}", rate.map_or(0, |r| (r * n as f64).round() as usize))
}

/// The verdict among moving obstacles over every map's rows ([`Algo::DYNAMIC`] per map):
/// whether GRU-DDQN beats DDQN, by how much, over how many seeds, with the seed spread. The
/// measure is the return regret against the space-time value-iteration optimum, defined for every
/// run (one that collides or times out too); a difference counts only when the two learners'
/// mean +- std intervals over their seeds do not overlap and each has 2 or more runs.
/// `after_static`: the comparison also had maps without movers (their verdict came first).
pub fn dynamic_verdict(maps: &[Vec<ResultRow>], preset: Preset, after_static: bool) -> String {
    let row = |rows: &'_ [ResultRow], a: Algo| rows.iter().find(|r| r.algo == a).cloned().expect("every map has a row per algorithm");
    let mut out = String::from(if after_static { "## Verdict (moving obstacles)\n\n" } else { "## Verdict\n\n" });
    let seeds: Vec<usize> = maps.iter().flat_map(|rows| [row(rows, Algo::GruDdqn).seeds, row(rows, Algo::Ddqn).seeds]).collect();
    let (lo, hi) = (seeds.iter().copied().min().unwrap_or(0), seeds.iter().copied().max().unwrap_or(0));
    out.push_str(&format!(
        "Moving obstacles, reward `{preset}`, {} map(s), {} seed(s) per learner. The measure is the return regret of the \
         greedy path against the space-time value-iteration optimum (lower is better; defined for every run, one that collides \
         or times out too), mean ± std over the seeds; a difference counts only when the two learners' mean ± std intervals do \
         not overlap (|difference| > std GRU-DDQN + std DDQN) and each has 2 or more seeds, else it is within the seed spread. ",
        maps.len(),
        if lo == hi { lo.to_string() } else { format!("{lo}-{hi}") }
    ));
    let (mut wins, mut losses, mut win_by, mut loss_by) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for rows in maps {
        let (gru, ddqn) = (row(rows, Algo::GruDdqn), row(rows, Algo::Ddqn));
        let learner = |r: &ResultRow| {
            format!(
                "regret {} ± {}, reached the goal in {}, collided in {}, length ratio {}",
                num(r.return_regret_mean, 4),
                num(r.return_regret_std, 4),
                share(r.success_rate, r.seeds),
                share(r.collision_rate, r.seeds),
                num(r.length_ratio_mean, 3)
            )
        };
        out.push_str(&format!("On {}: GRU-DDQN {}; DDQN {}. ", gru.map, learner(&gru), learner(&ddqn)));
        let outcome = match (gru.return_regret_mean, ddqn.return_regret_mean) {
            (Some(g), Some(d)) if gru.seeds >= 2 && ddqn.seeds >= 2 => {
                let spread = gru.return_regret_std.unwrap_or(0.0) + ddqn.return_regret_std.unwrap_or(0.0);
                let diff = d - g;
                out.push_str(&format!(
                    "Regret difference DDQN - GRU-DDQN {} against a spread of {}: ",
                    num(Some(diff), 4),
                    num(Some(spread), 4)
                ));
                if diff > spread {
                    win_by.push(diff);
                    Outcome::GruBetter
                } else if -diff > spread {
                    loss_by.push(-diff);
                    Outcome::DdqnBetter
                } else {
                    Outcome::WithinSpread
                }
            }
            _ => {
                out.push_str("Fewer than 2 seeds (or no regret) for a learner, so no spread to judge against: ");
                Outcome::WithinSpread
            }
        };
        out.push_str(match outcome {
            Outcome::GruBetter => "GRU-DDQN better. ",
            Outcome::DdqnBetter => "DDQN better. ",
            Outcome::WithinSpread => "no winner. ",
        });
        match outcome {
            Outcome::GruBetter => wins.push(gru.map.clone()),
            Outcome::DdqnBetter => losses.push(gru.map.clone()),
            Outcome::WithinSpread => {}
        }
        let (ra, rc, blind) = (row(rows, Algo::ReplanAstar), row(rows, Algo::ReplanAco), row(rows, Algo::BlindAstar));
        out.push_str(&format!(
            "Baselines: replanning A* reached the goal in {} (collided in {}, length ratio {}), replanning ACO in {} (collided in {}), \
             A* ignoring the movers in {} (collided in {}). ",
            share(ra.success_rate, ra.seeds),
            share(ra.collision_rate, ra.seeds),
            num(ra.length_ratio_mean, 3),
            share(rc.success_rate, rc.seeds),
            share(rc.collision_rate, rc.seeds),
            share(blind.success_rate, blind.seeds),
            share(blind.collision_rate, blind.seeds)
        ));
    }
    let n = maps.len();
    let within = n - wins.len() - losses.len();
    out.push_str(&format!(
        "In all: GRU-DDQN better on {} of {n} map(s), DDQN better on {}, within the seed spread on {within}. ",
        wins.len(),
        losses.len()
    ));
    out.push_str(&match (wins.is_empty(), losses.is_empty()) {
        (false, true) => format!(
            "On these maps GRU-DDQN beats DDQN with moving obstacles, by {} in return regret on average over the map(s) where it wins ({}).",
            num(mean(&win_by), 4),
            wins.join(", ")
        ),
        (true, false) => format!(
            "On these maps GRU-DDQN does not beat DDQN with moving obstacles: DDQN is better, by {} in return regret on average over \
             the map(s) where it wins ({}).",
            num(mean(&loss_by), 4),
            losses.join(", ")
        ),
        (true, true) => "On these maps GRU-DDQN does not beat DDQN with moving obstacles: no difference is outside the seed spread.".into(),
        (false, false) => "The maps disagree (each learner is better on some), so neither beats the other on these maps.".into(),
    });
    if preset == Preset::Paper3d {
        out.push_str(" Under the literal `paper-3d` reward the reward optimum may avoid the goal; see the map headings.");
    }
    out.push('\n');
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::compare::results::Samples;

    fn rows(gru_len: f64, ddqn_len: f64, aco_len: f64, gru_t: f64, ddqn_t: f64) -> Vec<ResultRow> {
        let s = |len: f64, t: f64, regret: f64| Samples {
            length: vec![len],
            regret: vec![regret],
            time_s: vec![t],
            success: vec![if len.is_finite() { 1.0 } else { 0.0 }],
            ..Default::default()
        };
        let by = |a: Algo| match a {
            Algo::GruDdqn => s(gru_len, gru_t, 0.0),
            Algo::Ddqn => s(ddqn_len, ddqn_t, 0.5),
            Algo::Aco => s(aco_len, 0.01, f64::NAN),
            _ => s(10.0, 0.001, 0.0),
        };
        Algo::ALL.iter().map(|&a| ResultRow::new("m", a, "clearance", &by(a))).collect()
    }

    #[test]
    fn states_the_sign_and_numbers() {
        // GRU 10 vs DDQN 10.5 (4.8% shorter) and ACO 10.4 (3.8% shorter); time 9 s vs 10 s (10% less)
        let v = verdict(&[rows(10.0, 10.5, 10.4, 9.0, 10.0)], Preset::Clearance);
        assert!(v.contains("positive = GRU-DDQN's path shorter"), "{v}");
        assert!(v.contains("4.8% shorter than DDQN's (per map: +4.8%)"), "{v}");
        assert!(v.contains("3.8% shorter than ACO's"), "{v}");
        assert!(v.contains("10.0% less time than DDQN's (per map: +10.0%)"), "{v}");
        assert!(v.contains("optimal (mean return regret <= 0.01) on 1 map(s), DDQN's on 0"), "{v}");
        assert!(v.contains("data agree with the paper's claim"), "{v}");
    }

    /// A map with movers: GRU-DDQN and DDQN regrets per seed.
    fn dynamic_rows(gru: &[f64], ddqn: &[f64]) -> Vec<ResultRow> {
        let learner = |regret: &[f64]| Samples {
            length: regret.iter().map(|_| 30.0).collect(),
            ratio: regret.iter().map(|_| 1.1).collect(),
            regret: regret.to_vec(),
            time_s: regret.iter().map(|_| 5.0).collect(),
            success: regret.iter().map(|&r| (r < 1.0) as u8 as f64).collect(),
            collision: regret.iter().map(|&r| (r >= 1.0) as u8 as f64).collect(),
            ..Default::default()
        };
        let planner = |hit: f64| Samples { time_s: vec![0.01], success: vec![1.0 - hit], collision: vec![hit], ..Default::default() };
        Algo::DYNAMIC
            .iter()
            .map(|&a| {
                let s = match a {
                    Algo::GruDdqn => learner(gru),
                    Algo::Ddqn => learner(ddqn),
                    Algo::BlindAstar => planner(1.0),
                    _ => planner(0.0),
                };
                ResultRow::new("room", a, "dynamic", &s)
            })
            .collect()
    }

    #[test]
    fn dynamic_verdict_claims_a_win_only_outside_the_spread() {
        // GRU 0.1, 0.2, 0.3 (mean 0.2, std 0.1) vs DDQN 0.6, 0.7, 0.8 (mean 0.7, std 0.1): 0.5 > 0.2
        let v = dynamic_verdict(&[dynamic_rows(&[0.1, 0.2, 0.3], &[0.6, 0.7, 0.8])], Preset::Dynamic, false);
        assert!(v.starts_with("## Verdict\n\n"), "{v}");
        assert!(v.contains("3 seed(s) per learner"), "{v}");
        assert!(v.contains("GRU-DDQN regret 0.2000 ± 0.1000, reached the goal in 3/3, collided in 0/3"), "{v}");
        assert!(v.contains("Regret difference DDQN - GRU-DDQN 0.5000 against a spread of 0.2000: GRU-DDQN better."), "{v}");
        assert!(v.contains("A* ignoring the movers in 0/1 (collided in 1/1)"), "{v}");
        assert!(v.contains("GRU-DDQN beats DDQN with moving obstacles, by 0.5000 in return regret"), "{v}");
        // the same means with a wide spread: no claim
        let v = dynamic_verdict(&[dynamic_rows(&[0.0, 0.2, 0.4], &[0.3, 0.7, 1.1])], Preset::Dynamic, true);
        assert!(v.starts_with("## Verdict (moving obstacles)"), "{v}");
        assert!(v.contains("against a spread of 0.6000: no winner."), "{v}");
        assert!(v.contains("no difference is outside the seed spread"), "{v}");
        // DDQN better on one map, GRU-DDQN on another: the maps disagree
        let v = dynamic_verdict(
            &[dynamic_rows(&[0.6, 0.7, 0.8], &[0.1, 0.2, 0.3]), dynamic_rows(&[0.1, 0.2, 0.3], &[0.6, 0.7, 0.8])],
            Preset::Dynamic,
            false,
        );
        assert!(v.contains("GRU-DDQN better on 1 of 2 map(s), DDQN better on 1"), "{v}");
        assert!(v.contains("The maps disagree"), "{v}");
        // one seed: no spread, no claim, whatever the means
        let v = dynamic_verdict(&[dynamic_rows(&[0.0], &[5.0])], Preset::Dynamic, false);
        assert!(v.contains("Fewer than 2 seeds") && v.contains("within the seed spread on 1"), "{v}");
        assert!(v.contains("collided in 1/1"), "{v}");
        assert!(!v.contains("NaN") && !v.contains("-0.0"), "{v}");
    }

    #[test]
    fn no_nan_and_no_negative_zero() {
        // equal lengths up to rounding noise, and a GRU-DDQN that never reaches the goal on the second map
        let v = verdict(&[rows(10.000001, 10.0, 10.0, 10.0, 10.0), rows(f64::NAN, 12.0, 12.0, 11.0, 10.0)], Preset::Clearance);
        assert!(!v.contains("NaN") && !v.contains("-0.0"), "{v}");
        assert!(v.contains("on average as long as DDQN's (per map: 0.0%)"), "{v}");
        assert!(v.contains("(per map: 0.0%, -10.0%)"), "{v}");
        assert!(v.contains("failed to reach the goal in some run on 1"), "{v}");
        assert!(v.contains("do not support"), "{v}");
        let none = verdict(&[rows(f64::NAN, 12.0, 12.0, 11.0, 10.0)], Preset::Clearance);
        assert!(none.contains("On no map did both GRU-DDQN and DDQN reach the goal") && none.contains("cannot be checked"), "{none}");
        assert!(!none.contains("NaN"), "{none}");
    }
}
