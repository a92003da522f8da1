//! The verdict paragraph of results.md: what the numbers say about the paper's claim
//! (GRU-DDQN 3-8% shorter paths and 5-8% less time than the other methods).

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
