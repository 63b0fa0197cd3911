//! Mutation fuzzing for the parsers a user can reach (feature `fuzz`, for tests): start from a
//! valid document and apply a few random edits — tokens that break numbers, sizes and syntax
//! (`NaN`, `-1`, `1e400`, brackets, quotes), deleted and repeated spans — so that most cases get
//! past the first character and reach the checks behind it. Run through proptest with a fixed
//! number of cases, so the suite's run time is bounded.

use proptest::prelude::*;

/// Tokens an edit may insert: non-finite and out-of-range numbers, wrong types, and syntax.
pub const TOKENS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "Infinity",
    "-1",
    "0",
    "-0.0",
    "1e400",
    "1e-400",
    "1e308",
    "18446744073709551616",
    "4294967296",
    "2.5",
    "\"x\"",
    "\"\"",
    "[]",
    "{}",
    "[[]]",
    "null",
    "true",
    ",",
    ":",
    "=",
    "[",
    "]",
    "{",
    "}",
    "\"",
    "\\",
    "\n",
    "#",
    "-",
    ".",
    "é",
    "\u{0}",
];

/// One edit of a document.
#[derive(Debug, Clone)]
pub enum Edit {
    /// Insert a token at a place (a place `p` is `p mod (length + 1)` characters in).
    Insert(u32, &'static str),
    /// Replace the span starting at a place (up to 8 characters) with a token.
    Replace(u32, usize, &'static str),
    /// Delete up to 16 characters from a place.
    Delete(u32, usize),
    /// Repeat the span starting at a place (up to 32 characters) right after it.
    Repeat(u32, usize),
}

/// Edits of any kind.
pub fn edit() -> impl Strategy<Value = Edit> {
    let token = proptest::sample::select(TOKENS);
    prop_oneof![
        (any::<u32>(), token.clone()).prop_map(|(i, t)| Edit::Insert(i, t)),
        (any::<u32>(), 1..8usize, token).prop_map(|(i, n, t)| Edit::Replace(i, n, t)),
        (any::<u32>(), 1..16usize).prop_map(|(i, n)| Edit::Delete(i, n)),
        (any::<u32>(), 1..32usize).prop_map(|(i, n)| Edit::Repeat(i, n)),
    ]
}

/// Up to `max` edits.
pub fn edits(max: usize) -> impl Strategy<Value = Vec<Edit>> {
    proptest::collection::vec(edit(), 1..=max)
}

/// `text` with `edits` applied in order (places taken on character boundaries).
pub fn apply(text: &str, edits: &[Edit]) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    for e in edits {
        // A place anywhere from before the first character to after the last.
        let at = |i: &u32, len: usize| *i as usize % (len + 1);
        match e {
            Edit::Insert(i, token) => {
                let p = at(i, chars.len());
                chars.splice(p..p, token.chars());
            }
            Edit::Replace(i, n, token) => {
                let p = at(i, chars.len());
                let end = (p + n).min(chars.len());
                chars.splice(p..end, token.chars());
            }
            Edit::Delete(i, n) => {
                let p = at(i, chars.len());
                let end = (p + n).min(chars.len());
                chars.drain(p..end);
            }
            Edit::Repeat(i, n) => {
                let p = at(i, chars.len());
                let end = (p + n).min(chars.len());
                let span: Vec<char> = chars[p..end].to_vec();
                chars.splice(end..end, span);
            }
        }
    }
    chars.into_iter().collect()
}

/// proptest settings for a fuzz test: `cases` cases, no failure files written into the source
/// tree, and shrinking bounded so a failure reports quickly.
pub fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        max_shrink_iters: 2000,
        ..ProptestConfig::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest! {
        #![proptest_config(config(500))]
        #[test]
        fn edits_land_on_character_boundaries(edits in edits(6)) {
            let out = apply("{\"é\": [1, 2.5, \"ü\"]}", &edits);
            prop_assert!(out.chars().count() < 400);
        }
    }

    #[test]
    fn an_edit_does_what_it_says() {
        let first = 0;
        assert_eq!(apply("[1]", &[Edit::Insert(first, "NaN")]), "NaN[1]");
        assert_eq!(apply("[1]", &[Edit::Delete(first, 1)]), "1]");
        assert_eq!(apply("[1]", &[Edit::Repeat(first, 2)]), "[1[1]");
        assert_eq!(apply("[1]", &[Edit::Replace(first, 2, "{")]), "{]");
    }
}
