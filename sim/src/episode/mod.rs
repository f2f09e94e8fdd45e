//! Benchmark episodes: what to fly, from where, and where the ground truth
//! says each clause ends (paper, *Datasets and Benchmark Protocol* and
//! *Real-World Benchmark Protocol*).
//!
//! An episode file is JSON Lines, one [`Episode`] a line, documented field by
//! field in `sim/README.md` (section *Episodes*). Files written by hand or by
//! other tools load unchanged as long as they follow that format; unknown
//! fields are errors, and every error names the line and the field.
//!
//! * [`phrasing`]: the vocabulary and templates that word instructions;
//! * [`truth`]: the paper's ground-truth rule (standoffs in the viewpoint's
//!   relation frame, projected to free space in the true scene);
//! * [`reach`]: free-space checks, reachability and the reference shortest
//!   path on a coarse 3D grid;
//! * [`view`]: line of sight and field of view;
//! * [`generate`]: the seeded generator (`fly0-sim episodes`).

pub mod generate;
pub mod phrasing;
pub mod reach;
pub mod truth;
pub mod view;

#[cfg(test)]
mod tests;

use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use fly0_proto::Relation;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::scene::{Scene, SceneKind};

/// The value of `format` this build reads and writes.
pub const FORMAT: u32 = 1;

/// The paper's success tolerance δ (m): the episode ends within it.
pub const SUCCESS_RADIUS_M: f64 = 5.0;

/// The stricter tolerance of SR@2m (m).
pub const STRICT_RADIUS_M: f64 = 2.0;

/// Vehicle body radius used for every clearance check (m), the same ball the
/// simulator's collision test uses.
pub const VEHICLE_RADIUS_M: f64 = 0.25;

/// Clearance an endpoint (and the reference path) keeps from every obstacle
/// beyond the body radius (m): 5 cm beyond the 0.5 m near-miss threshold, so
/// that hovering at a ground-truth endpoint or flying the reference path is
/// never itself a near miss, rounding included.
pub const ENDPOINT_MARGIN_M: f64 = 0.55;

/// The instruction categories of the paper's *Instruction-type breakdown*.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InstructionType {
    /// "fly to the fountain".
    ObjectOnly,
    /// "fly to the bench on your left": a viewer-relative direction word.
    ObjectDirection,
    /// "hover above the red car": a relation token with a metric offset.
    ObjectRelation,
    /// Two or three clauses in order.
    MultiStep,
    /// The target's class is repeated in view; colour or a second referent
    /// ("the tree left of the fountain") picks the instance.
    AmbiguousRepeated,
    /// The target is hidden from the vehicle for part of the flight.
    TemporarilyInvisible,
}

impl InstructionType {
    /// Every type, in the paper's table order.
    pub const ALL: [InstructionType; 6] = [
        InstructionType::ObjectOnly,
        InstructionType::ObjectDirection,
        InstructionType::ObjectRelation,
        InstructionType::MultiStep,
        InstructionType::AmbiguousRepeated,
        InstructionType::TemporarilyInvisible,
    ];

    /// The file token (`object_only`).
    pub fn name(self) -> &'static str {
        match self {
            InstructionType::ObjectOnly => "object_only",
            InstructionType::ObjectDirection => "object_direction",
            InstructionType::ObjectRelation => "object_relation",
            InstructionType::MultiStep => "multi_step",
            InstructionType::AmbiguousRepeated => "ambiguous_repeated",
            InstructionType::TemporarilyInvisible => "temporarily_invisible",
        }
    }

    /// The paper's share of each type (table *Instruction-type breakdown*),
    /// in percent; the generator's mix follows it.
    pub fn paper_share_percent(self) -> u32 {
        match self {
            InstructionType::ObjectOnly => 22,
            InstructionType::ObjectDirection => 18,
            InstructionType::ObjectRelation => 24,
            InstructionType::MultiStep => 12,
            InstructionType::AmbiguousRepeated => 14,
            InstructionType::TemporarilyInvisible => 10,
        }
    }
}

/// How the target can be seen from the start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Visibility {
    /// In the camera's field of view with a clear line of sight at the start
    /// (for multi-step: every clause's referent from the previous endpoint).
    Visible,
    /// Visible at the start, then hidden behind an obstacle along the
    /// reference path for at least a few metres.
    OccludedEnRoute,
    /// In line of sight but outside the camera's field of view at the start
    /// (the vehicle starts facing away).
    OutsideViewAtStart,
}

/// Where the scene comes from: exactly one of `kind` + `seed` (a generated
/// scene, [`crate::scene::generate::generate`]) or `file` (a scene file,
/// [`crate::scene::file::load`]).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneRef {
    /// Generated scene kind: `campus`, `park` or `street`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<SceneKind>,
    /// Generator seed (with `kind`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Scene file (`.toml` or `.json`), relative to the episode file's folder
    /// unless absolute.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
}

/// A [`SceneRef`] once checked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SceneSource {
    /// `generate(kind, seed)`.
    Generated {
        /// The kind (never `custom`).
        kind: SceneKind,
        /// The seed.
        seed: u64,
    },
    /// A scene file.
    File(String),
}

impl SceneRef {
    /// A generated scene.
    pub fn generated(kind: SceneKind, seed: u64) -> Self {
        SceneRef {
            kind: Some(kind),
            seed: Some(seed),
            file: None,
        }
    }

    /// A scene file.
    pub fn file(path: impl Into<String>) -> Self {
        SceneRef {
            kind: None,
            seed: None,
            file: Some(path.into()),
        }
    }

    /// Which form this is; `Err` says which field is wrong.
    pub fn source(&self) -> std::result::Result<SceneSource, (String, String)> {
        match (self.kind, self.seed, &self.file) {
            (Some(SceneKind::Custom), _, _) => Err((
                "scene.kind".into(),
                "custom scenes are files: give \"file\" instead".into(),
            )),
            (Some(kind), Some(seed), None) => Ok(SceneSource::Generated { kind, seed }),
            (None, None, Some(file)) if !file.trim().is_empty() => {
                Ok(SceneSource::File(file.clone()))
            }
            (None, None, Some(_)) => Err(("scene.file".into(), "must not be empty".into())),
            (Some(_), None, None) => Err(("scene.seed".into(), "required with kind".into())),
            (None, Some(_), None) => Err(("scene.kind".into(), "required with seed".into())),
            (None, None, None) => Err((
                "scene".into(),
                "give {\"kind\", \"seed\"} or {\"file\"}".into(),
            )),
            _ => Err((
                "scene".into(),
                "give either {\"kind\", \"seed\"} or {\"file\"}, not both".into(),
            )),
        }
    }

    /// Loads (or generates) the scene; relative files are resolved against
    /// `base_dir` (the episode file's folder).
    pub fn load(&self, base_dir: &Path) -> Result<Scene> {
        match self.source() {
            Ok(SceneSource::Generated { kind, seed }) => {
                crate::scene::generate::generate(kind, seed)
                    .map_err(|e| EpisodeError::Scene(e.to_string()))
            }
            Ok(SceneSource::File(file)) => {
                let path = PathBuf::from(&file);
                let path = if path.is_absolute() {
                    path
                } else {
                    base_dir.join(path)
                };
                crate::scene::file::load(&path).map_err(|e| EpisodeError::Scene(e.to_string()))
            }
            Err((field, message)) => Err(EpisodeError::Field { field, message }),
        }
    }
}

/// Where and how the vehicle starts: on the ground, disarmed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartPose {
    /// Position, world ENU (m); `z` is 0 for a start on the ground.
    pub position_m: [f64; 3],
    /// Heading, degrees counter-clockwise from east.
    pub yaw_deg: f64,
}

/// Ground truth of one clause.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClauseTruth {
    /// The clause as the edge's parser cuts it out of the instruction (for
    /// reading; the runner sends the instruction, not this).
    pub text: String,
    /// The clause's relation token.
    pub relation: Relation,
    /// Index of the referent in the scene's `objects`.
    pub referent: usize,
    /// `between`: the second referent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub second_referent: Option<usize>,
    /// A landmark named only to pick the referent among repeats ("the tree
    /// left of *the fountain*"); not a navigation target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmark: Option<usize>,
    /// Where the clause ends, world ENU (m): free and reachable.
    pub endpoint_m: [f64; 3],
    /// The viewpoint the relation frame was taken from (m), for audit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viewpoint_m: Option<[f64; 3]>,
    /// The frozen heading of that frame (deg, CCW from east), for audit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_yaw_deg: Option<f64>,
}

/// One benchmark episode (one line of an episode file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Episode {
    /// Format version; this build reads and writes [`FORMAT`].
    pub format: u32,
    /// Unique id within the file.
    pub id: String,
    /// The scene.
    pub scene: SceneRef,
    /// Start pose.
    pub start: StartPose,
    /// The operator's instruction, verbatim.
    pub instruction: String,
    /// The instruction category.
    pub instruction_type: InstructionType,
    /// How the (first) target can be seen from the start.
    pub visibility: Visibility,
    /// Ground truth per clause, in execution order (at least one).
    pub clauses: Vec<ClauseTruth>,
    /// The relation of each clause, in order (`clauses[i].relation`), kept
    /// at the top level for filtering.
    pub relations: Vec<Relation>,
    /// Success tolerance δ (m); the paper's 5 m.
    pub success_radius_m: f64,
    /// Time budget from arming to the end of the episode (s).
    pub time_budget_s: f64,
    /// Shortest collision-free path from the start through every clause
    /// endpoint in order (m), the ℓ of SPL.
    pub reference_path_m: f64,
}

/// Why episodes could not be read, checked or written.
#[derive(Debug, Error)]
pub enum EpisodeError {
    /// The file cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A line is not a valid episode.
    #[error("line {line}: {field}: {message}")]
    Line {
        /// 1-based line number.
        line: usize,
        /// The field the problem is about (`clauses[0].endpoint_m`), or the
        /// nearest key before the parser's error position.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A field of one episode is wrong (no line: the episode was built in
    /// memory).
    #[error("{field}: {message}")]
    Field {
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The referenced scene cannot be loaded or generated.
    #[error("scene: {0}")]
    Scene(String),
    /// An episode cannot be serialised.
    #[error("cannot serialise episode: {0}")]
    Serialize(String),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, EpisodeError>;

fn field_err(field: impl Into<String>, message: impl Into<String>) -> EpisodeError {
    EpisodeError::Field {
        field: field.into(),
        message: message.into(),
    }
}

fn check_finite(field: &str, values: &[f64]) -> Result<()> {
    for (i, v) in values.iter().enumerate() {
        if !v.is_finite() {
            return Err(field_err(format!("{field}[{i}]"), "must be finite"));
        }
    }
    Ok(())
}

/// Largest coordinate accepted (m): far beyond any scene, small enough that
/// distances never overflow.
const MAX_COORD_M: f64 = 100_000.0;

fn check_coords(field: &str, values: &[f64]) -> Result<()> {
    check_finite(field, values)?;
    for (i, v) in values.iter().enumerate() {
        if v.abs() > MAX_COORD_M {
            return Err(field_err(
                format!("{field}[{i}]"),
                format!("|{v}| exceeds {MAX_COORD_M} m"),
            ));
        }
    }
    Ok(())
}

impl Episode {
    /// Checks everything that does not need the scene: version, finite and
    /// positive numbers, at least one clause, `relations` matching the
    /// clauses, `between` with a second referent.
    pub fn validate(&self) -> Result<()> {
        if self.format != FORMAT {
            return Err(field_err(
                "format",
                format!(
                    "version {} is not supported (this build reads {FORMAT})",
                    self.format
                ),
            ));
        }
        if self.id.trim().is_empty() {
            return Err(field_err("id", "must not be empty"));
        }
        self.scene
            .source()
            .map_err(|(field, message)| field_err(field, message))?;
        check_coords("start.position_m", &self.start.position_m)?;
        check_finite("start.yaw_deg", &[self.start.yaw_deg])?;
        if self.instruction.trim().is_empty() {
            return Err(field_err("instruction", "must not be empty"));
        }
        let chars = self.instruction.chars().count();
        if chars > fly0_edge::clause::MAX_INSTRUCTION_CHARS {
            return Err(field_err(
                "instruction",
                format!(
                    "{chars} characters, at most {} are accepted",
                    fly0_edge::clause::MAX_INSTRUCTION_CHARS
                ),
            ));
        }
        if self.clauses.is_empty() {
            return Err(field_err("clauses", "at least one clause is required"));
        }
        for (i, c) in self.clauses.iter().enumerate() {
            check_coords(&format!("clauses[{i}].endpoint_m"), &c.endpoint_m)?;
            if let Some(v) = c.viewpoint_m {
                check_coords(&format!("clauses[{i}].viewpoint_m"), &v)?;
            }
            if let Some(y) = c.frame_yaw_deg {
                check_finite(&format!("clauses[{i}].frame_yaw_deg"), &[y])?;
            }
            if (c.relation == Relation::Between) != c.second_referent.is_some() {
                return Err(field_err(
                    format!("clauses[{i}].second_referent"),
                    "required for relation between, and only for it",
                ));
            }
        }
        let relations: Vec<Relation> = self.clauses.iter().map(|c| c.relation).collect();
        if relations != self.relations {
            return Err(field_err(
                "relations",
                format!("must list the clauses' relations in order: {relations:?}"),
            ));
        }
        let positive = [
            ("success_radius_m", self.success_radius_m),
            ("time_budget_s", self.time_budget_s),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(field_err(field, format!("must be finite and > 0, got {v}")));
            }
        }
        if !(self.reference_path_m.is_finite() && self.reference_path_m >= 0.0) {
            return Err(field_err(
                "reference_path_m",
                format!("must be finite and >= 0, got {}", self.reference_path_m),
            ));
        }
        Ok(())
    }

    /// Checks the object indices against the scene the episode names.
    pub fn validate_against(&self, scene: &Scene) -> Result<()> {
        let n = scene.objects.len();
        for (i, c) in self.clauses.iter().enumerate() {
            let refs = [
                ("referent", Some(c.referent)),
                ("second_referent", c.second_referent),
                ("landmark", c.landmark),
            ];
            for (name, index) in refs {
                if let Some(index) = index {
                    if index >= n {
                        return Err(field_err(
                            format!("clauses[{i}].{name}"),
                            format!("object {index} does not exist (the scene has {n})"),
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// The final clause's endpoint (the paper's x_goal).
    pub fn goal_m(&self) -> Option<[f64; 3]> {
        self.clauses.last().map(|c| c.endpoint_m)
    }
}

/// The nearest `"key":` before byte `column` of `line`: serde's type errors
/// give a position, not a field, and this names the field for the reader.
fn key_before(line: &str, column: usize) -> Option<String> {
    let mut cut = column.min(line.len());
    while !line.is_char_boundary(cut) {
        cut -= 1;
    }
    let mut upto = &line[..cut];
    while let Some(end) = upto.rfind("\":") {
        let head = &upto[..end];
        if let Some(start) = head.rfind('"') {
            // A quote closing a string value is not a key: keys are plain words.
            let key = &head[start + 1..];
            if !key.is_empty() && key.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
                return Some(key.to_owned());
            }
        }
        upto = head;
    }
    None
}

/// Parses one line (1-based `line` for errors) into a validated episode.
pub fn parse_line(text: &str, line: usize) -> Result<Episode> {
    let episode: Episode = serde_json::from_str(text).map_err(|e| {
        let message = e.to_string();
        let field = key_before(text, e.column().saturating_sub(1))
            .map_or_else(|| "episode".to_owned(), |k| format!("near \"{k}\""));
        EpisodeError::Line {
            line,
            field,
            message,
        }
    })?;
    episode.validate().map_err(|e| match e {
        EpisodeError::Field { field, message } => EpisodeError::Line {
            line,
            field,
            message,
        },
        other => other,
    })?;
    Ok(episode)
}

/// Parses a whole episode file: one episode a line, blank lines ignored,
/// ids unique.
pub fn parse_jsonl(text: &str) -> Result<Vec<Episode>> {
    let mut out = Vec::new();
    let mut ids = HashSet::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let episode = parse_line(line, i + 1)?;
        if !ids.insert(episode.id.clone()) {
            return Err(EpisodeError::Line {
                line: i + 1,
                field: "id".into(),
                message: format!("duplicate id {:?}", episode.id),
            });
        }
        out.push(episode);
    }
    Ok(out)
}

/// Serialises episodes, one a line, each followed by a newline.
pub fn to_jsonl(episodes: &[Episode]) -> Result<String> {
    let mut out = String::new();
    for e in episodes {
        let line = serde_json::to_string(e).map_err(|e| EpisodeError::Serialize(e.to_string()))?;
        // Writing to a String cannot fail.
        let _ = writeln!(out, "{line}");
    }
    Ok(out)
}

/// Reads an episode file.
pub fn load(path: &Path) -> Result<Vec<Episode>> {
    let text = std::fs::read_to_string(path).map_err(|source| EpisodeError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_jsonl(&text)
}

/// Writes an episode file.
pub fn save(episodes: &[Episode], path: &Path) -> Result<()> {
    let text = to_jsonl(episodes)?;
    std::fs::write(path, text).map_err(|source| EpisodeError::Io {
        path: path.display().to_string(),
        source,
    })
}
