//! Why a model response is not a valid grounding.
//!
//! The `Display` text of each variant is exactly what the schema-repair prompt
//! quotes back to the model, so it names the field and the rule in plain
//! words and never hints at the answer.

/// A model response that breaks the grounding contract.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GroundingError {
    /// The response is empty or only whitespace.
    #[error("the response is empty; expected one JSON object")]
    Empty,
    /// The response is longer than the parser accepts.
    #[error("the response is {len} bytes long; at most {max} bytes are accepted")]
    TooLong {
        /// Length received.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// The text is not well-formed JSON (syntax error, truncation, NaN literal,
    /// a number too large for a 64-bit float, …).
    #[error("the response is not valid JSON: {detail}")]
    Json {
        /// The JSON reader's message, with line and column.
        detail: String,
    },
    /// Well-formed JSON, but not a single object (an array, a string, …).
    #[error("the response must be a single JSON object: {detail}")]
    NotAnObject {
        /// What was found instead.
        detail: String,
    },
    /// Text after the JSON object (or after the closing code fence).
    #[error("unexpected text after the JSON object: {detail}")]
    TrailingContent {
        /// The JSON reader's message, with line and column.
        detail: String,
    },
    /// A code fence that is opened but not closed, or has a non-JSON language tag.
    #[error("malformed markdown code fence: {detail}")]
    Fence {
        /// What is wrong with it.
        detail: &'static str,
    },
    /// A required field is absent.
    #[error("missing required field \"{0}\"")]
    MissingField(&'static str),
    /// A key occurs twice in the object.
    #[error("duplicate key \"{0}\"")]
    DuplicateField(String),
    /// A field has the wrong JSON type (a number given as a string, an object
    /// where an array is expected, an array of the wrong length, …).
    #[error("field \"{field}\" must be {expected}")]
    WrongType {
        /// The field.
        field: &'static str,
        /// What the schema requires.
        expected: &'static str,
    },
    /// A number that is not finite (only reachable when built from code:
    /// JSON itself has no NaN or infinity).
    #[error("{field} is not a finite number")]
    NonFinite {
        /// The coordinate or field.
        field: &'static str,
    },
    /// A coordinate outside the image by more than the clipping tolerance.
    #[error("{axis} = {value} lies outside the image range [0, {limit}] by more than 2 pixels")]
    OutOfImage {
        /// The coordinate, e.g. `box x2`.
        axis: &'static str,
        /// The value received.
        value: f64,
        /// The image width or height.
        limit: f64,
    },
    /// `x1 > x2` or `y1 > y2`.
    #[error("box corners are swapped: [{x1}, {y1}, {x2}, {y2}] needs x1 < x2 and y1 < y2")]
    InvertedBox {
        /// Left edge as received (after clipping).
        x1: f64,
        /// Top edge.
        y1: f64,
        /// Right edge.
        x2: f64,
        /// Bottom edge.
        y2: f64,
    },
    /// Width or height below the minimum after clipping.
    #[error("box is {width} x {height} pixels; width and height must each be at least 8 pixels")]
    BoxTooSmall {
        /// Width after clipping.
        width: f64,
        /// Height after clipping.
        height: f64,
    },
    /// A relation token outside the vocabulary.
    #[error("relation {0:?} is not one of front, behind, left, right, above, below, near, around, inside, between, none")]
    UnknownRelation(String),
    /// Confidence outside `[0, 1]`.
    #[error("confidence = {value} is outside [0, 1]")]
    ConfidenceOutOfRange {
        /// The value received.
        value: f64,
    },
}

impl GroundingError {
    /// A short stable label for metrics and logs (`reason="box_too_small"`).
    pub fn kind(&self) -> &'static str {
        match self {
            GroundingError::Empty => "empty",
            GroundingError::TooLong { .. } => "too_long",
            GroundingError::Json { .. } => "json",
            GroundingError::NotAnObject { .. } => "not_an_object",
            GroundingError::TrailingContent { .. } => "trailing_content",
            GroundingError::Fence { .. } => "fence",
            GroundingError::MissingField(_) => "missing_field",
            GroundingError::DuplicateField(_) => "duplicate_field",
            GroundingError::WrongType { .. } => "wrong_type",
            GroundingError::NonFinite { .. } => "non_finite",
            GroundingError::OutOfImage { .. } => "out_of_image",
            GroundingError::InvertedBox { .. } => "inverted_box",
            GroundingError::BoxTooSmall { .. } => "box_too_small",
            GroundingError::UnknownRelation(_) => "unknown_relation",
            GroundingError::ConfidenceOutOfRange { .. } => "confidence_out_of_range",
        }
    }
}
