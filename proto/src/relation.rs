//! The spatial-relation vocabulary of the grounding contract.

use std::fmt;
use std::str::FromStr;

/// The dominant navigational relation of a clause, exactly the eleven tokens
/// of the paper's relation-offset table. The edge turns each into a metric
/// offset; `None` means "the object or region itself".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Relation {
    /// The visible side of the object, seen from the UAV at grounding time.
    Front,
    /// The side opposite the visible face.
    Behind,
    /// The UAV-left side in the heading frame frozen at grounding time.
    Left,
    /// The UAV-right side in the frozen heading frame.
    Right,
    /// Above the object.
    Above,
    /// Below the object (only while above the minimum altitude).
    Below,
    /// A short visible-side standoff.
    Near,
    /// A ring of candidates around the object.
    Around,
    /// The centroid of a navigable region.
    Inside,
    /// The midpoint of two referents.
    Between,
    /// The lifted object or region centroid, no offset.
    None,
}

impl Relation {
    /// Every token, in the paper's order. The schema's `enum` is built from this.
    pub const ALL: [Relation; 11] = [
        Relation::Front,
        Relation::Behind,
        Relation::Left,
        Relation::Right,
        Relation::Above,
        Relation::Below,
        Relation::Near,
        Relation::Around,
        Relation::Inside,
        Relation::Between,
        Relation::None,
    ];

    /// The wire token (lower case, as the model writes it).
    pub const fn as_str(self) -> &'static str {
        match self {
            Relation::Front => "front",
            Relation::Behind => "behind",
            Relation::Left => "left",
            Relation::Right => "right",
            Relation::Above => "above",
            Relation::Below => "below",
            Relation::Near => "near",
            Relation::Around => "around",
            Relation::Inside => "inside",
            Relation::Between => "between",
            Relation::None => "none",
        }
    }
}

impl fmt::Display for Relation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A token that is not one of the eleven relations.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown relation token {0:?}")]
pub struct UnknownRelation(pub String);

impl FromStr for Relation {
    type Err = UnknownRelation;

    /// Exact match only: `"Front"` or `" front"` are not tokens of the
    /// contract, and accepting them would make the vocabulary fuzzy.
    fn from_str(token: &str) -> Result<Self, Self::Err> {
        Relation::ALL
            .into_iter()
            .find(|relation| relation.as_str() == token)
            .ok_or_else(|| UnknownRelation(token.to_owned()))
    }
}

impl serde::Serialize for Relation {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.as_str())
    }
}

impl<'de> serde::Deserialize<'de> for Relation {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let token = <std::borrow::Cow<'de, str>>::deserialize(deserializer)?;
        token.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exactly_the_eleven_paper_tokens() {
        let tokens: Vec<&str> = Relation::ALL.iter().map(|r| r.as_str()).collect();
        assert_eq!(
            tokens,
            [
                "front", "behind", "left", "right", "above", "below", "near", "around", "inside",
                "between", "none"
            ]
        );
    }

    #[test]
    fn tokens_round_trip_and_strangers_are_refused() {
        for relation in Relation::ALL {
            assert_eq!(relation.as_str().parse::<Relation>(), Ok(relation));
        }
        for stranger in ["Front", " front", "on top of", "", "beside", "NONE"] {
            assert_eq!(
                stranger.parse::<Relation>(),
                Err(UnknownRelation(stranger.to_owned()))
            );
        }
    }
}
