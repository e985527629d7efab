//! Header cards: the [`Value`] of a keyword, one [`Card`], and their 80-column text.
//!
//! Parsing follows the FITS 4.0 standard's fixed and free formats (logical, integer, real
//! with `E` or `D` exponent, strings with `''` escapes); long strings use the OGIP
//! `CONTINUE` convention both ways ([`merge_continue`] when reading, [`card_records`] when
//! writing). Formatting is deterministic: the same card always gives the same bytes.

use super::CARD;

/// A header value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Logical(bool),
    Int(i64),
    Float(f64),
    Str(String),
    /// A card with a value indicator but no value (or a value velmap does not parse,
    /// such as a complex number).
    Undefined,
}

impl Value {
    /// The value as a float, when it is a number.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Int(i) => Some(*i as f64),
            Value::Float(f) => Some(*f),
            _ => None,
        }
    }
    /// The value as an integer, when it is an integer (or a float with integer value).
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            Value::Int(i) => Some(*i),
            Value::Float(f) if f.fract() == 0.0 && f.abs() < 9.0e15 => Some(*f as i64),
            _ => None,
        }
    }
    /// The value as a string, when it is one (trailing blanks removed, as FITS specifies).
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::Str(s) => Some(s.as_str()),
            _ => None,
        }
    }
    /// The value as a logical.
    pub fn as_bool(&self) -> Option<bool> {
        match self {
            Value::Logical(b) => Some(*b),
            _ => None,
        }
    }
}

/// One header card.
#[derive(Debug, Clone, PartialEq)]
pub struct Card {
    /// Keyword, upper case, without padding (`""` for a blank card).
    pub key: String,
    /// The value (`None` for commentary cards: COMMENT, HISTORY, blank).
    pub value: Option<Value>,
    /// The comment after `/`, trimmed (or the text of a commentary card).
    pub comment: String,
}

impl Card {
    /// A card with a value and a comment.
    pub fn new(key: &str, value: Value, comment: &str) -> Self {
        Card {
            key: key.to_string(),
            value: Some(value),
            comment: comment.to_string(),
        }
    }
}

/// The header of one HDU, with the structural keywords decoded.

/// Parse one 80-character card.
pub(crate) fn parse_card(s: &str) -> Card {
    let key = s[..8].trim_end().to_uppercase();
    let rest = &s[8..];
    if key == "COMMENT" || key == "HISTORY" || key.is_empty() || !rest.starts_with("= ") {
        if key == "CONTINUE" {
            // Long-string continuation: value without the indicator.
            let (v, c) = parse_value(rest.trim_start());
            return Card {
                key,
                value: Some(v),
                comment: c,
            };
        }
        return Card {
            key,
            value: None,
            comment: rest.trim().to_string(),
        };
    }
    let (value, comment) = parse_value(&rest[2..]);
    Card {
        key,
        value: Some(value),
        comment,
    }
}

/// Parse a value field (after `= `): returns the value and the comment.
fn parse_value(field: &str) -> (Value, String) {
    let t = field.trim_start();
    if let Some(body) = t.strip_prefix('\'') {
        let mut out = String::new();
        let mut chars = body.chars().peekable();
        let mut closed = false;
        while let Some(c) = chars.next() {
            if c == '\'' {
                if chars.peek() == Some(&'\'') {
                    out.push('\'');
                    chars.next();
                } else {
                    closed = true;
                    break;
                }
            } else {
                out.push(c);
            }
        }
        let after: String = chars.collect();
        let comment = after
            .find('/')
            .map(|i| after[i + 1..].trim().to_string())
            .unwrap_or_default();
        if !closed {
            return (Value::Undefined, comment);
        }
        return (Value::Str(out.trim_end().to_string()), comment);
    }
    let (v, comment) = match t.find('/') {
        Some(i) => (t[..i].trim(), t[i + 1..].trim().to_string()),
        None => (t.trim(), String::new()),
    };
    let value = if v.is_empty() {
        Value::Undefined
    } else if v == "T" {
        Value::Logical(true)
    } else if v == "F" {
        Value::Logical(false)
    } else if let Ok(i) = v.parse::<i64>() {
        Value::Int(i)
    } else if let Ok(f) = v.replace(['D', 'd'], "E").parse::<f64>() {
        Value::Float(f)
    } else {
        Value::Undefined
    };
    (value, comment)
}

/// Join `CONTINUE` cards onto the preceding long string (OGIP long-string convention).
pub(crate) fn merge_continue(cards: &mut Vec<Card>) {
    let mut out: Vec<Card> = Vec::with_capacity(cards.len());
    for c in cards.drain(..) {
        if c.key == "CONTINUE" {
            if let Some(Card {
                value: Some(Value::Str(prev)),
                comment,
                ..
            }) = out.last_mut()
            {
                if prev.ends_with('&') {
                    prev.pop();
                    if let Some(Value::Str(s)) = &c.value {
                        prev.push_str(s);
                    }
                    // The comment of a long string is on its last part.
                    if !c.comment.is_empty() {
                        *comment = c.comment;
                    }
                    continue;
                }
            }
        }
        out.push(c);
    }
    *cards = out;
}

/// Format a card as exactly 80 characters (fixed format: values right-justified to
/// column 30, strings left-justified from column 11 and padded to 8 characters).
pub fn format_card(c: &Card) -> String {
    let mut s = String::with_capacity(CARD);
    let key: String = c.key.chars().take(8).collect();
    match &c.value {
        None => {
            s.push_str(&format!("{key:<8}"));
            s.push_str(&c.comment);
        }
        Some(v) => {
            s.push_str(&format!("{key:<8}= "));
            let text = match v {
                Value::Logical(b) => format!("{:>20}", if *b { "T" } else { "F" }),
                Value::Int(i) => format!("{i:>20}"),
                Value::Float(f) => format!("{:>20}", format_float(*f)),
                Value::Str(st) => {
                    let esc = st.replace('\'', "''");
                    format!("'{esc:<8}'")
                }
                Value::Undefined => " ".repeat(20),
            };
            s.push_str(&text);
            if !c.comment.is_empty() {
                s.push_str(" / ");
                s.push_str(&c.comment);
            }
        }
    }
    let mut s: String = s
        .chars()
        .filter(|ch| (' '..='~').contains(ch))
        .take(CARD)
        .collect();
    while s.len() < CARD {
        s.push(' ');
    }
    s
}

/// The shortest text that reads back as exactly `f` (FITS real: mantissa with a decimal
/// point, upper-case `E` exponent). Non-finite values cannot be written to headers; callers
/// skip them.
pub fn format_float(f: f64) -> String {
    let plain = format!("{f:?}");
    if plain.len() <= 20 && !plain.contains('e') && plain.contains('.') {
        return plain;
    }
    let e = format!("{f:E}");
    let (m, x) = e.split_once('E').unwrap_or((&e, "0"));
    let m = if m.contains('.') {
        m.to_string()
    } else {
        format!("{m}.0")
    };
    format!("{m}E{x}")
}

/// Longest string, in characters between the quotes (escaped `''` counting two), that fits
/// on one card starting at column 11.
const MAX_STR: usize = 68;

/// The 80-column records of one card: one record, or for a string longer than fits on a
/// card the OGIP long-string convention (the value split over the card and `CONTINUE`
/// cards, every part but the last ending in `&`; the comment on the last part, or on an
/// empty last part of its own when it does not fit). A string
/// that fits gives exactly [`format_card`]'s record.
pub fn card_records(c: &Card) -> Vec<String> {
    let Some(Value::Str(s)) = &c.value else {
        return vec![format_card(c)];
    };
    let esc = s.replace('\'', "''");
    if esc.len() <= MAX_STR || c.key == "CONTINUE" {
        return vec![format_card(c)];
    }
    // Split the escaped text into parts of at most MAX_STR - 1 characters (plus '&'),
    // never between the two quotes of an escape.
    let chars: Vec<char> = esc.chars().filter(|ch| (' '..='~').contains(ch)).collect();
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while chars.len() - i > MAX_STR {
        let mut end = i + MAX_STR - 1;
        // Count quotes before `end` in this part: an odd count means `end` splits a pair.
        let quotes = chars[i..end].iter().filter(|&&ch| ch == '\'').count();
        if quotes % 2 == 1 {
            end -= 1;
        }
        parts.push(chars[i..end].iter().collect());
        i = end;
    }
    parts.push(chars[i..].iter().collect());
    // The comment goes on the last part; when it does not fit there, on a part of its own
    // (`CONTINUE  '' / comment`), as cfitsio does.
    let room = CARD - 12 - parts.last().map_or(0, String::len);
    if !c.comment.is_empty() && c.comment.len() + 3 > room {
        parts.push(String::new());
    }
    let last = parts.len() - 1;
    let mut out = Vec::with_capacity(parts.len());
    for (k, p) in parts.iter().enumerate() {
        let amp = if k < last { "&" } else { "" };
        let mut rec = if k == 0 {
            let key: String = c.key.chars().take(8).collect();
            format!("{key:<8}= '{p}{amp}'")
        } else {
            format!("CONTINUE  '{p}{amp}'")
        };
        if k == last && !c.comment.is_empty() {
            rec.push_str(" / ");
            rec.push_str(&c.comment);
        }
        let mut rec: String = rec
            .chars()
            .filter(|ch| (' '..='~').contains(ch))
            .take(CARD)
            .collect();
        while rec.len() < CARD {
            rec.push(' ');
        }
        out.push(rec);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cards_parse_and_format_round_trip() {
        let c = parse_card(&format!(
            "{:<80}",
            "EXTNAME = 'FLUX    '           / extension name"
        ));
        assert_eq!(c.key, "EXTNAME");
        assert_eq!(c.value, Some(Value::Str("FLUX".into())));
        assert_eq!(c.comment, "extension name");
        let c = parse_card(&format!("{:<80}", "CRVAL1  =   3.5595000044968375D0"));
        assert_eq!(c.value, Some(Value::Float(3.5595000044968375)));
        let c = parse_card(&format!("{:<80}", "OBJECT  = 'it''s / here'  / c"));
        assert_eq!(c.value, Some(Value::Str("it's / here".into())));
        for f in [1e-17, 3621.59598486, 0.0001, -2.5, 1.0, 6.02e23, 5e-324] {
            let s = format_card(&Card::new("X", Value::Float(f), ""));
            assert_eq!(s.len(), 80);
            assert_eq!(parse_card(&s).value, Some(Value::Float(f)), "{s}");
        }
        let s = format_card(&Card::new("N", Value::Int(-42), "x"));
        assert_eq!(&s[..30], "N       =                  -42");
        assert_eq!(parse_card(&s).value, Some(Value::Int(-42)));
    }

    #[test]
    fn long_strings_split_and_merge_back() {
        for n in [60, 68, 69, 120, 134, 135, 140, 300] {
            // Quotes at varied places, so that some fall on a part boundary.
            let long: String = (0..n)
                .map(|i| {
                    if i % 23 == 22 || i % 67 == 66 {
                        '\''
                    } else {
                        (b'a' + (i % 26) as u8) as char
                    }
                })
                .collect();
            let recs = card_records(&Card::new(
                "CONFIG",
                Value::Str(long.clone()),
                "the comment",
            ));
            assert!(recs.iter().all(|r| r.len() == 80));
            assert_eq!(recs.len() > 1, long.replace('\'', "''").len() > 68, "{n}");
            let mut cards: Vec<Card> = recs.iter().map(|r| parse_card(r)).collect();
            merge_continue(&mut cards);
            assert_eq!(cards.len(), 1);
            assert_eq!(
                cards[0].value,
                Some(Value::Str(long.clone())),
                "{n}: {recs:?}"
            );
            // A long string keeps its whole comment (on a part of its own if need be); on a
            // single card the comment is cut at column 80.
            if recs.len() > 1 {
                assert_eq!(cards[0].comment, "the comment", "{n}: {recs:?}");
            }
        }
        let short = Card::new("OBJECT", Value::Str("7991-12701".into()), "c");
        assert_eq!(card_records(&short), vec![format_card(&short)]);
    }
}
