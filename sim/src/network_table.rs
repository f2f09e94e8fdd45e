//! The network-degradation table (`fly0-sim network-table`): one row per
//! condition from the `metrics.jsonl` of its `fly0-sim run --network`
//! folder, each rate with its Wilson 95 % interval, the success rate
//! compared with the baseline condition on the same episodes and seeds
//! (exact McNemar), and the paper's values beside the paper's six rows.

use std::collections::HashMap;

use crate::metrics::EpisodeMetrics;
use crate::stats::{mcnemar_exact, wilson_95};

/// One condition's flights.
#[derive(Debug, Clone)]
pub struct Condition {
    /// Its name (the scenario's file stem: `normal`, `delay-100ms`, …).
    pub name: String,
    /// Every flight's metrics.
    pub flights: Vec<EpisodeMetrics>,
}

/// The paper's network table (SR %, CR %, goal age P95 s), by scenario name.
fn paper_row(name: &str) -> Option<(f64, f64, f64)> {
    Some(match name {
        "normal" => (62.9, 7.0, 0.9),
        "delay-100ms" => (62.1, 7.0, 1.0),
        "delay-300ms" => (60.4, 9.0, 1.6),
        "delay-1s" => (55.2, 12.0, 3.8),
        "loss-5pct" => (58.6, 10.0, 2.7),
        "outage-10s" => (53.9, 11.0, 4.1),
        _ => return None,
    })
}

fn rate(k: usize, n: usize) -> String {
    let (lo, hi) = wilson_95(k, n);
    let pct = if n == 0 {
        0.0
    } else {
        100.0 * k as f64 / n as f64
    };
    format!("{pct:.1} ({:.1}–{:.1})", 100.0 * lo, 100.0 * hi)
}

fn median(mut values: Vec<f64>) -> Option<f64> {
    values.retain(|v| v.is_finite());
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let mid = values.len() / 2;
    Some(if values.len() % 2 == 1 {
        values[mid]
    } else {
        (values[mid - 1] + values[mid]) / 2.0
    })
}

fn or_dash(value: Option<String>) -> String {
    value.unwrap_or_else(|| "–".into())
}

fn sum_known(values: impl Iterator<Item = Option<u32>>) -> Option<u64> {
    let mut total = None;
    for v in values.flatten() {
        *total.get_or_insert(0) += u64::from(v);
    }
    total
}

/// Paired comparison with the baseline on the (episode, seed) pairs both
/// flew: the SR difference in points, the McNemar p, and the pair count.
fn paired(flights: &[EpisodeMetrics], baseline: &[EpisodeMetrics]) -> (f64, f64, usize) {
    let base: HashMap<(&str, u64), bool> = baseline
        .iter()
        .map(|m| ((m.episode_id.as_str(), m.seed), m.success))
        .collect();
    let (mut only_base, mut only_this, mut pairs, mut diff) = (0, 0, 0, 0i64);
    for m in flights {
        let Some(&b) = base.get(&(m.episode_id.as_str(), m.seed)) else {
            continue;
        };
        pairs += 1;
        match (b, m.success) {
            (true, false) => only_base += 1,
            (false, true) => only_this += 1,
            _ => {}
        }
        diff += i64::from(m.success) - i64::from(b);
    }
    let points = if pairs == 0 {
        0.0
    } else {
        100.0 * diff as f64 / pairs as f64
    };
    (points, mcnemar_exact(only_base, only_this), pairs)
}

/// The table as Markdown; `baseline` names the condition the others are
/// compared with (its own row compares nothing).
pub fn render(conditions: &[Condition], baseline: &str) -> String {
    let base = conditions.iter().find(|c| c.name == baseline);
    let mut out = String::new();
    out.push_str(
        "| condition | flights | SR % (95 %) | paper SR | ΔSR vs baseline (paired) | SR@2m % | CR % (95 %) | paper CR | goal age P95 (s) | paper | fallback taken % (95 %) | hover (s, mean) | returns home | NE (m, median) | queries given up | replies discarded | queries lost | replies lost | collisions |\n",
    );
    out.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for c in conditions {
        let f = &c.flights;
        let n = f.len();
        let count = |pred: &dyn Fn(&EpisodeMetrics) -> bool| f.iter().filter(|m| pred(m)).count();
        let success = count(&|m| m.success);
        let collisions = count(&|m| m.collision);
        let paper = paper_row(&c.name);
        let versus = match base {
            Some(b) if b.name != c.name => {
                let (points, p, pairs) = paired(f, &b.flights);
                let p = if p < 0.001 {
                    "p < 0.001".to_owned()
                } else {
                    format!("p = {p:.3}")
                };
                format!("{points:+.1} ({p}, {pairs} pairs)")
            }
            Some(_) => "baseline".into(),
            None => "–".into(),
        };
        let hover = {
            let known: Vec<f64> = f.iter().filter_map(|m| m.hover_s).collect();
            (!known.is_empty())
                .then(|| format!("{:.1}", known.iter().sum::<f64>() / known.len() as f64))
        };
        let returns = {
            let known: Vec<u32> = f.iter().filter_map(|m| m.return_home_count).collect();
            (!known.is_empty()).then(|| {
                format!(
                    "{} of {}",
                    known.iter().filter(|&&r| r > 0).count(),
                    known.len()
                )
            })
        };
        let row = [
            c.name.clone(),
            n.to_string(),
            rate(success, n),
            or_dash(paper.map(|p| format!("{:.1}", p.0))),
            versus,
            format!(
                "{:.1}",
                if n == 0 {
                    0.0
                } else {
                    100.0 * count(&|m| m.success_2m) as f64 / n as f64
                }
            ),
            rate(collisions, n),
            or_dash(paper.map(|p| format!("{:.0}", p.1))),
            or_dash(
                median(f.iter().filter_map(|m| m.goal_age_p95_s).collect())
                    .map(|v| format!("{v:.1}")),
            ),
            or_dash(paper.map(|p| format!("{:.1}", p.2))),
            rate(count(&|m| m.fallback_events > 0), n),
            or_dash(hover),
            or_dash(returns),
            or_dash(
                median(f.iter().map(|m| m.navigation_error_m).collect()).map(|v| format!("{v:.1}")),
            ),
            f.iter()
                .map(|m| u64::from(m.queries_given_up))
                .sum::<u64>()
                .to_string(),
            f.iter()
                .map(|m| u64::from(m.replies_discarded))
                .sum::<u64>()
                .to_string(),
            or_dash(sum_known(f.iter().map(|m| m.queries_lost)).map(|v| v.to_string())),
            or_dash(sum_known(f.iter().map(|m| m.replies_lost)).map(|v| v.to_string())),
            collisions.to_string(),
        ];
        out.push_str(&format!("| {} |\n", row.join(" | ")));
    }
    out.push_str(
        "\nSR and CR with Wilson 95 % intervals over flights (episodes × seeds). ΔSR: points against the \
         baseline on the same episodes and seeds, p from the exact McNemar test on the discordant pairs. \
         Goal age P95: the median over flights of each flight's P95 anchor age at control time (the paper \
         pools the ticks). Fallback taken: flights with at least one hold, hover or return home caused by \
         the semantic side. Returns home: flights that began one. Collisions are the one safety invariant \
         this table checks; the paper's CR is given as a percentage.\n",
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::InstructionType;

    fn flight(id: &str, seed: u64, success: bool, collision: bool) -> EpisodeMetrics {
        let mut m: EpisodeMetrics = serde_json::from_value(serde_json::json!({
            "episode_id": id, "seed": seed, "instruction_type": InstructionType::ObjectOnly,
            "relations": [], "compositional": false, "success": success, "success_2m": false,
            "navigation_error_m": 3.0, "collision": collision, "safety_abort": false, "timed_out": false,
            "spl": 0.5, "path_length_m": 10.0, "reference_path_m": 9.0, "path_ratio": 1.1,
            "min_clearance_m": 1.0, "near_miss": false, "jerk_rms_m_s3": null, "duration_s": 20.0,
            "replans_per_min": 10.0, "false_lock": false, "false_lock_events": 0,
            "longest_wrong_anchor_s": 0.0, "goal_age_p95_s": 1.0, "fallback_events": 1,
            "semantic_queries": 10, "clauses_reached": 1
        }))
        .unwrap();
        m.hover_s = Some(4.0);
        m.return_home_count = Some(u32::from(collision));
        m
    }

    #[test]
    fn rows_carry_intervals_the_paired_test_and_the_paper() {
        let normal = Condition {
            name: "normal".into(),
            flights: (0..6)
                .map(|i| flight(&format!("e{i}"), 0, true, false))
                .collect(),
        };
        let outage = Condition {
            name: "outage-10s".into(),
            flights: (0..6)
                .map(|i| flight(&format!("e{i}"), 0, false, i == 0))
                .collect(),
        };
        let table = render(&[normal, outage], "normal");
        let rows: Vec<&str> = table
            .lines()
            .filter(|l| l.starts_with("| normal") || l.starts_with("| outage"))
            .collect();
        assert_eq!(rows.len(), 2, "{table}");
        assert!(
            rows[0].contains("| 100.0 (61.0–100.0) | 62.9 | baseline |"),
            "{}",
            rows[0]
        );
        // Six discordant pairs all one way: p = 2 · ½⁶.
        assert!(
            rows[1].contains("| 0.0 (0.0–39.0) | 53.9 | -100.0 (p = 0.031, 6 pairs) |"),
            "{}",
            rows[1]
        );
        assert!(
            rows[1].contains("| 16.7 (3.0–56.4) | 11 |"),
            "CR: {}",
            rows[1]
        );
        assert!(rows[1].contains("| 1 of 6 |"), "returns home: {}", rows[1]);
        assert!(rows[1].ends_with("| 1 |"), "collisions: {}", rows[1]);
    }
}
