//! Tokenizer and the temporal decomposition of a sentence into ordered clause
//! token lists. Nothing here interprets a clause; see `target.rs` for that.

use super::lexicon::{
    verb_form, VerbForm, AFTER_WORDS, AUXILIARIES, DETERMINERS, LEAD_FILLERS, SUBJECTS,
};

/// One word or one comma of the instruction.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Token {
    /// The word as the operator wrote it (commas are ",").
    pub orig: String,
    /// Lower-cased form used for every lookup.
    pub low: String,
    /// True for a comma (or a free-standing dash).
    pub comma: bool,
}

impl Token {
    fn comma() -> Token {
        Token {
            orig: ",".to_owned(),
            low: ",".to_owned(),
            comma: true,
        }
    }

    /// True when this token is the word `word`.
    pub fn is(&self, word: &str) -> bool {
        !self.comma && self.low == word
    }

    /// True when this token is a word from `list`.
    pub fn is_in(&self, list: &[&str]) -> bool {
        !self.comma && list.contains(&self.low.as_str())
    }
}

fn is_stop_char(c: char) -> bool {
    matches!(c, '.' | ';' | '!' | '?' | '…')
}

fn is_comma_char(c: char) -> bool {
    matches!(c, ',' | '–' | '—')
}

fn is_punct(c: char) -> bool {
    c.is_ascii_punctuation()
        || matches!(
            c,
            '“' | '”' | '‘' | '’' | '…' | '–' | '—' | '«' | '»' | '„' | '¿' | '¡'
        )
}

/// Splits `text` into sentences of tokens. Sentence ends (`. ; ! ?`) are hard
/// boundaries; `,` and free-standing dashes become comma tokens; other
/// punctuation at the edge of a word (quotes, brackets, colons) is dropped.
/// A `.` between two digits ("2.5 m") is part of the number.
pub(super) fn tokenize(text: &str) -> Vec<Vec<Token>> {
    let chars: Vec<char> = text.chars().collect();
    let mut spaced = String::with_capacity(text.len() + 16);
    for (i, &c) in chars.iter().enumerate() {
        let c = if c == '’' { '\'' } else { c };
        let decimal_point = c == '.'
            && i > 0
            && chars.get(i - 1).is_some_and(|p| p.is_ascii_digit())
            && chars.get(i + 1).is_some_and(|n| n.is_ascii_digit());
        if (is_stop_char(c) && !decimal_point) || matches!(c, ',' | '–' | '—') {
            spaced.push(' ');
            spaced.push(c);
            spaced.push(' ');
        } else {
            spaced.push(c);
        }
    }
    let mut sentences = Vec::new();
    let mut current: Vec<Token> = Vec::new();
    for piece in spaced.split_whitespace() {
        if piece.chars().all(is_punct) {
            if piece.chars().any(is_stop_char) {
                if !current.is_empty() {
                    sentences.push(std::mem::take(&mut current));
                }
            } else if piece.chars().any(is_comma_char) || piece == "-" {
                current.push(Token::comma());
            }
            continue;
        }
        let word = piece.trim_matches(is_punct);
        if word.is_empty() {
            continue;
        }
        current.push(Token {
            orig: word.to_owned(),
            low: word.to_lowercase(),
            comma: false,
        });
    }
    if !current.is_empty() {
        sentences.push(current);
    }
    sentences
}

/// True when the token list contains at least one word.
pub(super) fn has_word(tokens: &[Token]) -> bool {
    tokens.iter().any(|t| !t.comma)
}

/// Drops commas and filler words at the front.
fn skip_fillers(tokens: &[Token]) -> &[Token] {
    let mut i = 0;
    while let Some(t) = tokens.get(i) {
        if t.comma || t.is_in(LEAD_FILLERS) {
            i += 1;
        } else {
            break;
        }
    }
    &tokens[i..]
}

/// Drops commas and dangling "and"/"then" at the end.
fn trim_tail(tokens: &[Token]) -> &[Token] {
    let mut end = tokens.len();
    while end > 0 {
        let t = &tokens[end - 1];
        if t.comma || t.is("and") || t.is("then") {
            end -= 1;
        } else {
            break;
        }
    }
    &tokens[..end]
}

/// Does the token list start with an imperative verb (after fillers)?
pub(super) fn starts_imperative(tokens: &[Token]) -> bool {
    let rest = skip_fillers(tokens);
    rest.first()
        .filter(|t| !t.comma)
        .and_then(|t| verb_form(&t.low))
        .is_some_and(|(_, form)| form == VerbForm::Base)
}

/// Does the token list start like a subordinate clause: a verb (base or -ing)
/// or a subject pronoun followed by more words ("landing", "you reach …")?
pub(super) fn starts_clause(tokens: &[Token]) -> bool {
    let Some(first) = tokens.first().filter(|t| !t.comma) else {
        return false;
    };
    if let Some((_, form)) = verb_form(&first.low) {
        return matches!(form, VerbForm::Base | VerbForm::Gerund);
    }
    first.is_in(SUBJECTS) && tokens.get(1).is_some_and(|t| !t.comma)
}

/// Length of a leading subordinator and whether it is "before"-like (the
/// subordinate clause happens after the main one).
pub(super) fn subordinator(tokens: &[Token]) -> Option<(usize, bool)> {
    let first = tokens.first()?;
    if first.is("before") {
        return Some((1, true));
    }
    if first.is("prior") && tokens.get(1).is_some_and(|t| t.is("to")) {
        return Some((2, true));
    }
    if first.is_in(AFTER_WORDS) {
        return Some((1, false));
    }
    if first.is("as")
        && tokens.get(1).is_some_and(|t| t.is("soon"))
        && tokens.get(2).is_some_and(|t| t.is("as"))
    {
        return Some((3, false));
    }
    None
}

/// Splits a sentence into ordered clause token lists.
pub(super) fn split_sentence(tokens: &[Token]) -> Vec<Vec<Token>> {
    let mut out = Vec::new();
    for part in split_sequence(tokens) {
        out.extend(split_body(&part, 0));
    }
    out.retain(|c| has_word(c));
    out
}

/// Level 1: explicit sequence markers ("then", "and then", ", then",
/// "after that", "afterwards", "followed by", ", finally").
fn split_sequence(tokens: &[Token]) -> Vec<Vec<Token>> {
    let mut parts = Vec::new();
    let mut start = 0;
    let mut i = 0;
    while i < tokens.len() {
        let t = &tokens[i];
        let next_is = |w: &str| tokens.get(i + 1).is_some_and(|n| n.is(w));
        let prev_joins = i > 0 && (tokens[i - 1].comma || tokens[i - 1].is("and"));
        let marker_len =
            if t.is("then") || t.is("afterwards") || t.is("afterward") || t.is("subsequently") {
                1
            } else if (t.is("after") && (next_is("that") || next_is("this")))
                || (t.is("followed") && next_is("by"))
            {
                2
            } else if (t.is("finally") || t.is("lastly")) && prev_joins {
                1
            } else {
                0
            };
        if marker_len > 0 {
            parts.push(trim_tail(&tokens[start..i]).to_vec());
            i += marker_len;
            start = i;
        } else {
            i += 1;
        }
    }
    parts.push(tokens[start..].to_vec());
    parts.retain(|p| has_word(p));
    parts
}

/// Recursion guard: a pathological input cannot nest deeper than this.
const MAX_DEPTH: usize = 16;

/// Level 2: a leading subordinator ("before landing, fly to the tree"), then
/// comma/"and" imperative lists, then mid-sentence "A before B" / "A after B".
fn split_body(part: &[Token], depth: usize) -> Vec<Vec<Token>> {
    let part = trim_tail(skip_leading_commas(part));
    if depth >= MAX_DEPTH || !has_word(part) {
        return vec![part.to_vec()];
    }
    if let Some((lead_len, before)) = subordinator(part) {
        let rest = &part[lead_len..];
        if let Some((sub, main)) = split_subordinate(rest, before) {
            let mut sub_clauses = split_body(sub, depth + 1);
            let mut main_clauses = split_body(main, depth + 1);
            return if before {
                main_clauses.append(&mut sub_clauses);
                main_clauses
            } else {
                sub_clauses.append(&mut main_clauses);
                sub_clauses
            };
        }
        return vec![part.to_vec()];
    }
    split_imperatives(part)
        .into_iter()
        .flat_map(|piece| split_mid(&piece, depth + 1))
        .collect()
}

fn skip_leading_commas(tokens: &[Token]) -> &[Token] {
    let n = tokens.iter().take_while(|t| t.comma || t.is("and")).count();
    &tokens[n..]
}

/// Finds where a leading subordinate clause ends. Prefers a comma followed by
/// an imperative; without a comma, the first bare imperative verb after the
/// subordinate clause's own verb (and not right after a determiner or "to").
/// A "before" subordinate must itself look like a clause ("before landing"),
/// so that the spatial "before the bridge, stop" is not reordered.
fn split_subordinate(rest: &[Token], before: bool) -> Option<(&[Token], &[Token])> {
    if before && !starts_clause(rest) {
        return None;
    }
    for (c, t) in rest.iter().enumerate() {
        if t.comma && c > 0 && has_word(&rest[..c]) {
            let main = &rest[c + 1..];
            if starts_imperative(main) {
                return Some((&rest[..c], main));
            }
        }
    }
    // No comma: skip the subordinate clause's own subject and verb.
    let mut k = 0;
    while rest
        .get(k)
        .is_some_and(|t| t.is_in(SUBJECTS) || t.is_in(AUXILIARIES))
    {
        k += 1;
    }
    if rest.get(k).is_some_and(|t| verb_form(&t.low).is_some()) {
        k += 1;
    }
    let k = k.max(1);
    for j in k..rest.len() {
        let t = &rest[j];
        let prev = &rest[j - 1];
        let bare_verb = !t.comma && verb_form(&t.low).is_some_and(|(_, f)| f == VerbForm::Base);
        if bare_verb && !prev.is_in(DETERMINERS) && !prev.is("to") && has_word(&rest[..j]) {
            return Some((&rest[..j], &rest[j..]));
        }
    }
    None
}

/// Splits on commas and on "and" when both sides are imperative clauses. The
/// first "and" after "between" belongs to "between X and Y" and never splits.
fn split_imperatives(part: &[Token]) -> Vec<Vec<Token>> {
    let mut pieces = Vec::new();
    let mut start = 0;
    let mut between_open = false;
    for i in 0..part.len() {
        let t = &part[i];
        if t.is("between") {
            between_open = true;
            continue;
        }
        let split = if t.comma {
            starts_imperative(&part[start..i]) && starts_imperative(&part[i + 1..])
        } else if t.is("and") {
            if between_open {
                between_open = false;
                false
            } else {
                let right = &part[i + 1..];
                starts_imperative(&part[start..i]) && starts_imperative(right)
            }
        } else {
            false
        };
        if split {
            pieces.push(trim_tail(&part[start..i]).to_vec());
            start = i + 1;
            between_open = false;
        }
    }
    pieces.push(part[start..].to_vec());
    pieces.retain(|p| has_word(p));
    pieces
}

/// Mid-sentence subordinators: "A before B" → A, B; "A after/once/when/upon
/// B" → B, A; only when B starts like a clause ("before landing", "after you
/// pass the bench"), so spatial uses ("stop before the bridge") stay whole.
fn split_mid(piece: &[Token], depth: usize) -> Vec<Vec<Token>> {
    if depth >= MAX_DEPTH {
        return vec![piece.to_vec()];
    }
    for i in 1..piece.len() {
        let Some((len, before)) = subordinator(&piece[i..]) else {
            continue;
        };
        let left = trim_tail(&piece[..i]);
        let right = &piece[i + len..];
        if !has_word(left) || !starts_clause(right) {
            continue;
        }
        let mut a = split_mid(left, depth + 1);
        let mut b = split_mid(right, depth + 1);
        return if before {
            a.append(&mut b);
            a
        } else {
            b.append(&mut a);
            b
        };
    }
    vec![piece.to_vec()]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(sentence: &[Token]) -> Vec<&str> {
        sentence.iter().map(|t| t.low.as_str()).collect()
    }

    #[test]
    fn tokenizer_separates_punctuation_and_keeps_decimals() {
        let s = tokenize("Fly to the \"Red\" car,then land. Hover 2.5 m above it!");
        assert_eq!(s.len(), 2);
        assert_eq!(
            words(&s[0]),
            ["fly", "to", "the", "red", "car", ",", "then", "land"]
        );
        assert_eq!(words(&s[1]), ["hover", "2.5", "m", "above", "it"]);
        assert_eq!(s[0][3].orig, "Red");
        assert!(tokenize("  ... ;;; ").is_empty());
    }

    #[test]
    fn possessive_apostrophes_survive() {
        let s = tokenize("fly to the car’s front");
        assert_eq!(words(&s[0]), ["fly", "to", "the", "car's", "front"]);
    }
}
