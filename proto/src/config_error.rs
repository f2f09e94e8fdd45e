//! Why a configuration is unusable, for every Fly0 config (edge core,
//! planner, PX4 link, service files, cloud, zenoh settings).
//!
//! One type so that each `validate()` reads as a list of checks and every
//! refusal says the same three things: the field's dotted path in the file
//! (`planner.horizon_m`), the value it had, and the rule it breaks. Nested
//! configs check their own fields by local name and the caller prefixes its
//! section with [`ConfigError::within`], so that the path printed is the one
//! the operator has to edit.
//!
//! ```
//! use fly0_proto::config_error::{positive_finite, ConfigError, Rule};
//!
//! let err = positive_finite("horizon_m", -1.0).unwrap_err().within("planner");
//! assert_eq!(err.field(), Some("planner.horizon_m"));
//! assert_eq!(err.rule(), Some(&Rule::PositiveFinite));
//! assert_eq!(err.to_string(), "planner.horizon_m = -1: must be positive and finite");
//! ```

use std::borrow::Cow;
use std::fmt;
use std::path::{Path, PathBuf};

/// A configuration that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A value breaks a rule.
    #[error("{field} = {value}: {rule}")]
    Invalid {
        /// Dotted path of the field, from the top of the file
        /// (`core.lift.min_valid_ratio`).
        field: String,
        /// The value as given, rendered as text.
        value: String,
        /// The rule it breaks.
        rule: Rule,
    },
    /// The text does not parse, has a wrong type or an unknown key (the
    /// parser's message names the key and the line).
    #[error("{origin}: {message}")]
    Parse {
        /// What was parsed: a file path, or "config file" for text.
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// The file cannot be read.
    #[error("cannot read {}: {message}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error's kind, for callers that tell "missing" apart.
        kind: std::io::ErrorKind,
        /// The OS error's message.
        message: String,
    },
}

/// The rule a value breaks. Its `Display` is the sentence printed after the
/// value ("must be positive and finite").
#[derive(Debug, Clone, PartialEq)]
pub enum Rule {
    /// Finite and > 0.
    PositiveFinite,
    /// Finite and >= 0.
    NonNegativeFinite,
    /// Not NaN or infinite.
    Finite,
    /// Inside an interval.
    InRange(Interval),
    /// At least this bound (rendered: a number, or another field and its value).
    AtLeast(String),
    /// At most this bound.
    AtMost(String),
    /// Strictly above this bound.
    Above(String),
    /// Strictly below this bound.
    Below(String),
    /// Not empty (a string after trimming, or a list).
    NonEmpty,
    /// One of these names.
    OneOf(&'static [&'static str]),
    /// A rule particular to one field, in words (or a parser's message for a
    /// value such as a URL or a zenoh endpoint).
    Other(Cow<'static, str>),
}

impl fmt::Display for Rule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Rule::PositiveFinite => f.write_str("must be positive and finite"),
            Rule::NonNegativeFinite => f.write_str("must be non-negative and finite"),
            Rule::Finite => f.write_str("must be finite"),
            Rule::InRange(interval) => write!(f, "must be in {interval}"),
            Rule::AtLeast(bound) => write!(f, "must be at least {bound}"),
            Rule::AtMost(bound) => write!(f, "must be at most {bound}"),
            Rule::Above(bound) => write!(f, "must be above {bound}"),
            Rule::Below(bound) => write!(f, "must be below {bound}"),
            Rule::NonEmpty => f.write_str("must not be empty"),
            Rule::OneOf(names) => write!(f, "must be one of {}", names.join(", ")),
            Rule::Other(words) => f.write_str(words),
        }
    }
}

/// A real interval; each end open or closed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// Lower end.
    pub low: f64,
    /// Whether `low` itself is inside.
    pub low_closed: bool,
    /// Upper end.
    pub high: f64,
    /// Whether `high` itself is inside.
    pub high_closed: bool,
}

impl Interval {
    /// `[low, high]`.
    pub const fn closed(low: f64, high: f64) -> Self {
        Interval {
            low,
            low_closed: true,
            high,
            high_closed: true,
        }
    }

    /// `(low, high)`.
    pub const fn open(low: f64, high: f64) -> Self {
        Interval {
            low,
            low_closed: false,
            high,
            high_closed: false,
        }
    }

    /// `(low, high]`.
    pub const fn open_closed(low: f64, high: f64) -> Self {
        Interval {
            low,
            low_closed: false,
            high,
            high_closed: true,
        }
    }

    /// `[low, high)`.
    pub const fn closed_open(low: f64, high: f64) -> Self {
        Interval {
            low,
            low_closed: true,
            high,
            high_closed: false,
        }
    }

    /// Whether `v` is inside; NaN never is.
    pub fn contains(&self, v: f64) -> bool {
        let above = if self.low_closed {
            v >= self.low
        } else {
            v > self.low
        };
        let below = if self.high_closed {
            v <= self.high
        } else {
            v < self.high
        };
        above && below
    }
}

impl fmt::Display for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.low_closed { '[' } else { '(' };
        let close = if self.high_closed { ']' } else { ')' };
        write!(f, "{open}{}, {}{close}", self.low, self.high)
    }
}

impl ConfigError {
    /// `field = value` breaks `rule`.
    pub fn invalid(field: impl Into<String>, value: impl fmt::Display, rule: Rule) -> Self {
        ConfigError::Invalid {
            field: field.into(),
            value: value.to_string(),
            rule,
        }
    }

    /// A parser's refusal of the text from `origin`.
    pub fn parse(origin: impl Into<String>, message: impl fmt::Display) -> Self {
        ConfigError::Parse {
            origin: origin.into(),
            message: message.to_string(),
        }
    }

    /// `path` could not be read.
    pub fn read(path: &Path, error: &std::io::Error) -> Self {
        ConfigError::Read {
            path: path.to_owned(),
            kind: error.kind(),
            message: error.to_string(),
        }
    }

    /// The same error with the field's path under `section`: a nested
    /// config names its fields locally (`horizon_m`), its parent adds where
    /// it sits (`planner`). Parse and read errors are unchanged.
    #[must_use]
    pub fn within(self, section: &str) -> Self {
        match self {
            ConfigError::Invalid { field, value, rule } => ConfigError::Invalid {
                field: format!("{section}.{field}"),
                value,
                rule,
            },
            other => other,
        }
    }

    /// The dotted path of the field at fault, for [`ConfigError::Invalid`].
    pub fn field(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { field, .. } => Some(field),
            _ => None,
        }
    }

    /// The rule broken, for [`ConfigError::Invalid`].
    pub fn rule(&self) -> Option<&Rule> {
        match self {
            ConfigError::Invalid { rule, .. } => Some(rule),
            _ => None,
        }
    }
}

/// `Ok` when `rule_holds`, else `field = value` breaks `rule`; the building
/// block of the checks below, and of the rules particular to one config.
pub fn check(
    rule_holds: bool,
    field: &str,
    value: impl fmt::Display,
    rule: impl FnOnce() -> Rule,
) -> Result<(), ConfigError> {
    if rule_holds {
        Ok(())
    } else {
        Err(ConfigError::invalid(field, value, rule()))
    }
}

/// Finite and > 0 (durations, rates, lengths, weights).
pub fn positive_finite(field: &str, value: f64) -> Result<(), ConfigError> {
    check(value.is_finite() && value > 0.0, field, value, || {
        Rule::PositiveFinite
    })
}

/// Finite and >= 0 (margins, radii that may be off).
pub fn non_negative_finite(field: &str, value: f64) -> Result<(), ConfigError> {
    check(value.is_finite() && value >= 0.0, field, value, || {
        Rule::NonNegativeFinite
    })
}

/// Not NaN or infinite.
pub fn finite(field: &str, value: f64) -> Result<(), ConfigError> {
    check(value.is_finite(), field, value, || Rule::Finite)
}

/// Inside `interval` (NaN never is).
pub fn in_range(field: &str, value: f64, interval: Interval) -> Result<(), ConfigError> {
    check(interval.contains(value), field, value, || {
        Rule::InRange(interval)
    })
}

/// At least `min` (counts and sizes).
pub fn at_least<T: PartialOrd + fmt::Display>(
    field: &str,
    value: T,
    min: T,
) -> Result<(), ConfigError> {
    let holds = value >= min;
    check(holds, field, &value, || Rule::AtLeast(min.to_string()))
}

/// At most `max`.
pub fn at_most<T: PartialOrd + fmt::Display>(
    field: &str,
    value: T,
    max: T,
) -> Result<(), ConfigError> {
    let holds = value <= max;
    check(holds, field, &value, || Rule::AtMost(max.to_string()))
}

/// `value` finite and strictly above the field `low_field = low`: the upper
/// end of a pair (`depth_max_m` over `depth_min_m`).
pub fn above_field(field: &str, value: f64, low_field: &str, low: f64) -> Result<(), ConfigError> {
    finite(field, value)?;
    check(value > low, field, value, || {
        Rule::Above(format!("{low_field} ({low})"))
    })
}

/// `value` at most the field `high_field = high`.
pub fn at_most_field(
    field: &str,
    value: f64,
    high_field: &str,
    high: f64,
) -> Result<(), ConfigError> {
    check(value <= high, field, value, || {
        Rule::AtMost(format!("{high_field} ({high})"))
    })
}

/// A string with something besides whitespace.
pub fn non_empty(field: &str, value: &str) -> Result<(), ConfigError> {
    check(
        !value.trim().is_empty(),
        field,
        format!("{value:?}"),
        || Rule::NonEmpty,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_check_names_the_field_the_value_and_the_rule() {
        let err = positive_finite("cycle_s", f64::NAN).unwrap_err();
        assert_eq!(
            err.to_string(),
            "cycle_s = NaN: must be positive and finite"
        );
        let err = non_negative_finite("margin_m", -0.5).unwrap_err();
        assert_eq!(err.rule(), Some(&Rule::NonNegativeFinite));
        assert_eq!(
            finite("land_height_m", f64::INFINITY)
                .unwrap_err()
                .to_string(),
            "land_height_m = inf: must be finite"
        );
        let err = in_range("ratio", 1.5, Interval::closed(0.0, 1.0)).unwrap_err();
        assert_eq!(err.to_string(), "ratio = 1.5: must be in [0, 1]");
        let err = in_range("p", 1.0, Interval::open(0.0, 1.0)).unwrap_err();
        assert_eq!(err.to_string(), "p = 1: must be in (0, 1)");
        let err = at_least("max_attempts", 0u32, 1).unwrap_err();
        assert_eq!(err.to_string(), "max_attempts = 0: must be at least 1");
        let err = at_most("heartbeat_period_s", 2.0, 1.0).unwrap_err();
        assert_eq!(err.rule(), Some(&Rule::AtMost("1".into())));
        let err = above_field("depth_max_m", 0.1, "depth_min_m", 0.3).unwrap_err();
        assert_eq!(
            err.to_string(),
            "depth_max_m = 0.1: must be above depth_min_m (0.3)"
        );
        let err = above_field("depth_max_m", f64::NAN, "depth_min_m", 0.3).unwrap_err();
        assert_eq!(err.rule(), Some(&Rule::Finite));
        let err = at_most_field("elevated_s", 3.0, "nominal_s", 2.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "elevated_s = 3: must be at most nominal_s (2)"
        );
        let err = non_empty("mllm.model", "  ").unwrap_err();
        assert_eq!(err.to_string(), "mllm.model = \"  \": must not be empty");
        assert_eq!(
            Rule::OneOf(&["peer", "client"]).to_string(),
            "must be one of peer, client"
        );
    }

    #[test]
    fn values_that_keep_the_rule_pass() {
        positive_finite("a", 1e-9).unwrap();
        non_negative_finite("a", 0.0).unwrap();
        in_range("a", 0.0, Interval::closed_open(0.0, 0.5)).unwrap();
        in_range("a", 1.0, Interval::open_closed(0.0, 1.0)).unwrap();
        assert!(in_range("a", 0.5, Interval::closed_open(0.0, 0.5)).is_err());
        assert!(in_range("a", f64::NAN, Interval::closed(0.0, 1.0)).is_err());
        at_least("a", 1usize, 1).unwrap();
        at_most("a", 1.0, 1.0).unwrap();
        above_field("a", 2.0, "b", 1.0).unwrap();
        assert!(above_field("a", 1.0, "b", 1.0).is_err(), "strictly above");
        at_most_field("a", 1.0, "b", 1.0).unwrap();
        non_empty("a", "x").unwrap();
    }

    #[test]
    fn within_prefixes_only_the_field() {
        let err = positive_finite("voxel_size_m", 0.0)
            .unwrap_err()
            .within("occupancy")
            .within("core");
        assert_eq!(err.field(), Some("core.occupancy.voxel_size_m"));
        let parse = ConfigError::parse("edge.toml", "unknown field `x`");
        assert_eq!(parse.clone().within("core"), parse);
        assert_eq!(parse.to_string(), "edge.toml: unknown field `x`");
        assert_eq!(parse.field(), None);
    }

    #[test]
    fn a_read_error_keeps_the_path_and_the_kind() {
        let path = Path::new("/nonexistent/fly0/edge.toml");
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let err = ConfigError::read(path, &io);
        assert!(
            matches!(
                &err,
                ConfigError::Read {
                    kind: std::io::ErrorKind::NotFound,
                    ..
                }
            ),
            "{err:?}"
        );
        assert_eq!(
            err.to_string(),
            "cannot read /nonexistent/fly0/edge.toml: No such file"
        );
    }
}
