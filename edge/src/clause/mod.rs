//! Deterministic clause parser and clause tracker (paper, *Referring Semantic
//! Grounding with Structured Outputs*, clause-parser paragraph).
//!
//! [`Instruction::parse`] decomposes a multi-step instruction into ordered
//! clause-level sub-goals before any MLLM call; only the active clause is
//! grounded at run time. [`ClauseTracker`] advances to the next clause when
//! the UAV enters the completion radius of the clause's anchor or the
//! clause's target was not visible for three consecutive semantic updates.
//!
//! # Splitting rules
//!
//! * Sentence ends (`. ; ! ?`) split, in order.
//! * Sequence markers split, in order: *then* (also "and then", ", then"),
//!   *after that*, *afterwards*, *followed by*, ", finally".
//! * *before* / *after* reorder: "A before B" → A, B; "before B, A" → A, B;
//!   "after A, B" → A, B; "A after B" → B, A. *once*, *when*, *upon*, *as
//!   soon as* behave like *after*, *prior to* like *before*. Mid-sentence
//!   they split only when what follows looks like a clause (a verb, an -ing
//!   form or a subject pronoun: "before landing", "after you pass the
//!   bench"), so the spatial "stop before the bridge" stays one clause; a
//!   leading "before" needs such a clause too, a leading "after NP, …"
//!   ("after the bridge, turn left") splits as "reach the bridge, turn left".
//! * A comma, or an "and", splits only when both sides start with an
//!   imperative verb (`lexicon::VERBS`): lists such as "between the tree,
//!   the bench" or "the red car, near the fountain" stay whole; the first
//!   "and" after *between* never splits.
//! * Anything else is one clause. The same input always gives the same
//!   output; the parser never fails on text that contains a word.
//!
//! # Clause kinds
//!
//! * [`ClauseKind::Goto`]: fly to the relation anchor of a grounded target
//!   ("fly to the front of the red car", "hover above the bushes"); the
//!   clause is complete once the UAV is inside the completion radius.
//! * [`ClauseKind::Hover`]: hold position with no object ("hover", "wait
//!   for 5 seconds", "stop"); optional duration.
//! * [`ClauseKind::Land`]: land where the UAV is ("land", "touch down").
//!   "land on the helipad" becomes `Goto(helipad)` then `Land`; "hover
//!   above the bench for 5 s" becomes `Goto(bench)` then `Hover{5}`.
//! * [`ClauseKind::ReturnHome`]: fly back to the take-off point ("return
//!   home", "go back to the start", "come back", "return").
//! * [`ClauseKind::Maneuver`]: a motion with nothing to ground ("take off",
//!   "turn left", "ascend to 5 meters"). The anchor interface cannot execute
//!   it; the mission state machine skips it with a typed reason.
//!
//! Pronoun targets ("hover above it", "land on it") are replaced by the
//! previous clause's target, in the head phrase and in the clause text, so
//! the MLLM sees "hover above the red car".
//!
//! # Head-noun heuristic
//!
//! 1. drop fillers, subordinators and subject pronouns ("then", "after",
//!    "you"), then take a leading verb in any form ("fly", "landing");
//! 2. skip adverbs ("straight", "back"), measures ("2 m"), plain
//!    prepositions ("to", "toward") and determiners, and read relation
//!    phrases on the way ("the front of", "to the left side of", "above",
//!    "next to"); the last relation phrase read is the hint;
//! 3. the noun phrase is the following words up to the first comma,
//!    preposition, relation word, conjunction, relative pronoun, determiner or
//!    trailing adverb; adjectives before the noun ("red", "tallest", even
//!    "left" in "the left tree") are kept, so "go to the tree left of the
//!    fountain" gives "tree" and "fly to the front of the red car" gives
//!    "red car"; a possessive ("the car's front") names the object and the
//!    relation;
//! 4. for `between`, a second phrase after "and" or a comma gives the second
//!    referent; on a path ("follow the road to the bridge", "fly along the
//!    river until you reach the bridge") the phrase after "to"/"until" wins;
//! 5. a phrase that is only a direction ("the left", "forward") is no target;
//! 6. without a relation phrase, the verb may imply one: "circle"/"orbit" →
//!    around, "approach" → near, "enter" → inside.

mod lexicon;
mod relation;
mod split;
mod target;
mod tracker;

#[cfg(test)]
mod tests;

pub use tracker::{ClauseAdvance, ClauseTracker, ClauseTrackerConfig};

use fly0_proto::Relation;

/// The longest instruction accepted, in characters. Operators speak
/// sentences, not essays; anything longer is a producer bug.
pub const MAX_INSTRUCTION_CHARS: usize = 2000;

/// Why an instruction could not be parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ClauseError {
    /// The instruction is blank or holds no word besides connectives and
    /// punctuation.
    #[error("instruction is empty")]
    Empty,
    /// The instruction is longer than [`MAX_INSTRUCTION_CHARS`].
    #[error("instruction has {chars} characters, at most {max} are accepted")]
    TooLong {
        /// Length of the instruction, in characters.
        chars: usize,
        /// The limit.
        max: usize,
    },
}

/// The object a [`ClauseKind::Goto`] clause flies to.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Target {
    /// Lower-case head noun phrase of the target: adjectives plus noun, with
    /// verb, prepositions, determiners and relation phrase removed, cut at
    /// the next relation word ("fly to the front of the red car" → "red
    /// car"; "go to the tree left of the fountain" → "tree"). This is the
    /// key of the repeated-object cache. For `between` it is the first
    /// referent.
    pub head: String,
    /// Relation hint read from the clause.
    pub relation: Relation,
    /// For `between`, the two referent phrases when both were found.
    pub between: Option<[String; 2]>,
}

/// What a clause asks the UAV to do.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum ClauseKind {
    /// Fly to the relation anchor of a grounded target.
    Goto(Target),
    /// Hold position with no object; `duration_s` when the operator said how
    /// long ("for 5 seconds").
    Hover {
        /// Requested hover time in seconds.
        duration_s: Option<f64>,
    },
    /// Land where the UAV is.
    Land,
    /// Fly back to the take-off point.
    ReturnHome,
    /// An object-less motion ("turn left", "ascend to 5 m") that the anchor
    /// interface cannot ground.
    Maneuver,
}

/// One clause-level sub-goal.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Clause {
    /// The clause as worded by the operator (connectives removed, pronouns
    /// resolved); this is the active clause sent to the MLLM.
    pub text: String,
    /// Base form of the leading verb, if the clause had one ("fly", "land").
    pub verb: Option<String>,
    /// What the clause asks for.
    pub kind: ClauseKind,
}

impl Clause {
    /// The target of a `Goto` clause.
    pub fn target(&self) -> Option<&Target> {
        match &self.kind {
            ClauseKind::Goto(target) => Some(target),
            _ => None,
        }
    }

    /// The head noun phrase of a `Goto` clause.
    pub fn head(&self) -> Option<&str> {
        self.target().map(|t| t.head.as_str())
    }

    /// The relation hint; `None` for clauses without a target.
    pub fn relation(&self) -> Relation {
        self.target().map_or(Relation::None, |t| t.relation)
    }

    /// True when the clause needs semantic grounding.
    pub fn needs_grounding(&self) -> bool {
        matches!(self.kind, ClauseKind::Goto(_))
    }
}

/// A parsed instruction: a non-empty, ordered list of clauses.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Instruction {
    clauses: Vec<Clause>,
}

impl Instruction {
    /// Parses an operator instruction. Deterministic; never panics.
    pub fn parse(text: &str) -> Result<Instruction, ClauseError> {
        let chars = text.chars().count();
        if chars > MAX_INSTRUCTION_CHARS {
            return Err(ClauseError::TooLong {
                chars,
                max: MAX_INSTRUCTION_CHARS,
            });
        }
        let mut clauses: Vec<Clause> = Vec::new();
        let mut previous_sentence_at = 0;
        for sentence in split::tokenize(text) {
            // "Land. Before that, fly to the tree." puts this sentence first.
            let goes_before = sentence.first().is_some_and(|t| t.is("before"))
                && sentence
                    .get(1)
                    .is_some_and(|t| t.is("that") || t.is("this"));
            let (body, insert_at) = if goes_before {
                (&sentence[2..], previous_sentence_at)
            } else {
                (&sentence[..], clauses.len())
            };
            let mut fresh: Vec<Clause> = Vec::new();
            for tokens in split::split_sentence(body) {
                let previous = fresh
                    .iter()
                    .rev()
                    .find_map(Clause::target)
                    .or_else(|| clauses.iter().rev().find_map(Clause::target))
                    .cloned();
                fresh.extend(target::build_clauses(&tokens, previous.as_ref()));
            }
            previous_sentence_at = insert_at;
            clauses.splice(insert_at..insert_at, fresh);
        }
        if clauses.is_empty() {
            return Err(ClauseError::Empty);
        }
        Ok(Instruction { clauses })
    }

    /// The clauses, in execution order.
    pub fn clauses(&self) -> &[Clause] {
        &self.clauses
    }

    /// Number of clauses (at least one).
    pub fn len(&self) -> usize {
        self.clauses.len()
    }

    /// Always false: an instruction has at least one clause.
    pub fn is_empty(&self) -> bool {
        self.clauses.is_empty()
    }

    /// The clauses, by value.
    pub fn into_clauses(self) -> Vec<Clause> {
        self.clauses
    }
}
