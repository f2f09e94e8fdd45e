//! Aggregation of per-episode metrics: overall, per instruction type and per
//! relation group, as mean ± standard deviation *over seeds* (the paper's
//! protocol): for each seed, a metric is averaged over the group's episodes
//! flown with that seed; the table shows the mean and the sample standard
//! deviation (n − 1; 0 for one seed) of those per-seed averages. Rates (SR,
//! collision, near miss, false lock) are such averages of 0/1 values; a
//! metric without a value for an episode (no path ratio for a zero
//! reference) is left out of that episode's average.
//!
//! Relation groups follow the paper's per-relation table: an episode is in
//! every group one of its clauses' relations belongs to; `compositional` is
//! [`EpisodeMetrics::compositional`].

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use fly0_proto::Relation;
use serde::Serialize;

use super::EpisodeMetrics;
use crate::episode::InstructionType;

/// Mean and standard deviation over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Mean of the per-seed averages.
    pub mean: f64,
    /// Sample standard deviation of the per-seed averages (0 for one seed).
    pub std: f64,
    /// Seeds that had a value.
    pub seeds: usize,
}

/// One metric column: its name, its Markdown header, and how to read it.
struct Column {
    key: &'static str,
    header: &'static str,
    scale: f64,
    decimals: usize,
    value: fn(&EpisodeMetrics) -> Option<f64>,
}

fn flag(b: bool) -> Option<f64> {
    Some(if b { 1.0 } else { 0.0 })
}

const COLUMNS: [Column; 15] = [
    Column {
        key: "sr",
        header: "SR %",
        scale: 100.0,
        decimals: 1,
        value: |m| flag(m.success),
    },
    Column {
        key: "sr_2m",
        header: "SR@2m %",
        scale: 100.0,
        decimals: 1,
        value: |m| flag(m.success_2m),
    },
    Column {
        key: "ne_m",
        header: "NE m",
        scale: 1.0,
        decimals: 2,
        value: |m| Some(m.navigation_error_m),
    },
    Column {
        key: "collision_rate",
        header: "CR",
        scale: 1.0,
        decimals: 2,
        value: |m| flag(m.collision),
    },
    Column {
        key: "safety_abort_rate",
        header: "abort",
        scale: 1.0,
        decimals: 2,
        value: |m| flag(m.safety_abort),
    },
    Column {
        key: "spl",
        header: "SPL",
        scale: 1.0,
        decimals: 2,
        value: |m| Some(m.spl),
    },
    Column {
        key: "path_ratio",
        header: "path ratio",
        scale: 1.0,
        decimals: 2,
        value: |m| m.path_ratio,
    },
    Column {
        key: "min_clearance_m",
        header: "min clear. m",
        scale: 1.0,
        decimals: 2,
        value: |m| m.min_clearance_m,
    },
    Column {
        key: "near_miss_rate",
        header: "near-miss",
        scale: 1.0,
        decimals: 2,
        value: |m| flag(m.near_miss),
    },
    Column {
        key: "jerk_rms_m_s3",
        header: "jerk m/s³",
        scale: 1.0,
        decimals: 2,
        value: |m| m.jerk_rms_m_s3,
    },
    Column {
        key: "replans_per_min",
        header: "replans/min",
        scale: 1.0,
        decimals: 1,
        value: |m| m.replans_per_min,
    },
    Column {
        key: "false_lock_rate",
        header: "false-lock",
        scale: 1.0,
        decimals: 2,
        value: |m| flag(m.false_lock),
    },
    Column {
        key: "goal_age_p95_s",
        header: "P95 goal age s",
        scale: 1.0,
        decimals: 2,
        value: |m| m.goal_age_p95_s,
    },
    Column {
        key: "fallback_events",
        header: "fallbacks",
        scale: 1.0,
        decimals: 2,
        value: |m| Some(f64::from(m.fallback_events)),
    },
    Column {
        key: "semantic_queries",
        header: "queries",
        scale: 1.0,
        decimals: 1,
        value: |m| Some(f64::from(m.semantic_queries)),
    },
];

/// The aggregate of one group of episodes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupSummary {
    /// `all`, a type name (`object_only`) or a relation group
    /// (`front_behind`).
    pub group: String,
    /// Distinct episodes in the group.
    pub episodes: usize,
    /// Flights (episode × seed) in the group.
    pub runs: usize,
    /// Distinct seeds.
    pub seeds: usize,
    /// Each metric by key (`sr`, `spl`, …), in table units (SR in %).
    pub metrics: BTreeMap<&'static str, Stat>,
}

/// Every aggregate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// All episodes.
    pub overall: GroupSummary,
    /// Per instruction type (types without episodes left out).
    pub by_type: Vec<GroupSummary>,
    /// Per relation group (groups without episodes left out).
    pub by_relation: Vec<GroupSummary>,
}

/// The relation groups of the paper's per-relation table, plus `none`.
pub const RELATION_GROUPS: [(&str, &[Relation]); 7] = [
    ("front_behind", &[Relation::Front, Relation::Behind]),
    ("left_right", &[Relation::Left, Relation::Right]),
    ("above_below", &[Relation::Above, Relation::Below]),
    ("near_around", &[Relation::Near, Relation::Around]),
    ("inside", &[Relation::Inside]),
    ("between", &[Relation::Between]),
    ("none", &[Relation::None]),
];

/// Name of the nested / compositional group.
pub const COMPOSITIONAL: &str = "compositional";

fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// Mean ± sample standard deviation over seeds of one group.
pub fn group(name: &str, members: &[&EpisodeMetrics]) -> GroupSummary {
    let seeds: BTreeSet<u64> = members.iter().map(|m| m.seed).collect();
    let episodes: BTreeSet<&str> = members.iter().map(|m| m.episode_id.as_str()).collect();
    let mut metrics = BTreeMap::new();
    for column in &COLUMNS {
        let per_seed: Vec<f64> = seeds
            .iter()
            .filter_map(|seed| {
                let values: Vec<f64> = members
                    .iter()
                    .filter(|m| m.seed == *seed)
                    .filter_map(|m| (column.value)(m))
                    .filter(|v| v.is_finite())
                    .collect();
                (!values.is_empty()).then(|| column.scale * mean(&values))
            })
            .collect();
        if per_seed.is_empty() {
            continue;
        }
        let m = mean(&per_seed);
        let std = if per_seed.len() > 1 {
            let var =
                per_seed.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (per_seed.len() - 1) as f64;
            var.sqrt()
        } else {
            0.0
        };
        metrics.insert(
            column.key,
            Stat {
                mean: m,
                std,
                seeds: per_seed.len(),
            },
        );
    }
    GroupSummary {
        group: name.to_owned(),
        episodes: episodes.len(),
        runs: members.len(),
        seeds: seeds.len(),
        metrics,
    }
}

/// Aggregates every group.
pub fn summarize(metrics: &[EpisodeMetrics]) -> Summary {
    let all: Vec<&EpisodeMetrics> = metrics.iter().collect();
    let by_type = InstructionType::ALL
        .iter()
        .filter_map(|t| {
            let members: Vec<&EpisodeMetrics> = metrics
                .iter()
                .filter(|m| m.instruction_type == *t)
                .collect();
            (!members.is_empty()).then(|| group(t.name(), &members))
        })
        .collect();
    let mut by_relation: Vec<GroupSummary> = RELATION_GROUPS
        .iter()
        .filter_map(|(name, relations)| {
            let members: Vec<&EpisodeMetrics> = metrics
                .iter()
                .filter(|m| m.relations.iter().any(|r| relations.contains(r)))
                .collect();
            (!members.is_empty()).then(|| group(name, &members))
        })
        .collect();
    let nested: Vec<&EpisodeMetrics> = metrics.iter().filter(|m| m.compositional).collect();
    if !nested.is_empty() {
        by_relation.push(group(COMPOSITIONAL, &nested));
    }
    Summary {
        overall: group("all", &all),
        by_type,
        by_relation,
    }
}

fn table(out: &mut String, title: &str, rows: &[&GroupSummary]) {
    let _ = writeln!(out, "### {title}\n");
    let mut header = String::from("| group | episodes | runs | seeds |");
    let mut rule = String::from("|---|---:|---:|---:|");
    for c in &COLUMNS {
        let _ = write!(header, " {} |", c.header);
        rule.push_str("---:|");
    }
    let _ = writeln!(out, "{header}\n{rule}");
    for row in rows {
        let _ = write!(
            out,
            "| {} | {} | {} | {} |",
            row.group, row.episodes, row.runs, row.seeds
        );
        for c in &COLUMNS {
            match row.metrics.get(c.key) {
                Some(s) => {
                    let _ = write!(
                        out,
                        " {:.*} ± {:.*} |",
                        c.decimals, s.mean, c.decimals, s.std
                    );
                }
                None => out.push_str(" – |"),
            }
        }
        out.push('\n');
    }
    out.push('\n');
}

/// The summary as Markdown: one table overall and per instruction type, one
/// per relation group. Cells are mean ± standard deviation over seeds.
pub fn to_markdown(summary: &Summary) -> String {
    let mut out = String::new();
    let mut rows = vec![&summary.overall];
    rows.extend(summary.by_type.iter());
    table(&mut out, "Overall and per instruction type", &rows);
    let rows: Vec<&GroupSummary> = summary.by_relation.iter().collect();
    table(&mut out, "Per relation", &rows);
    out
}
