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

/// proptest settings for the fuzz target `target`: `cases` cases from a seed of its own that is
/// the same on every run (a failure in CI fails the same way on any machine), failures kept
/// in `proptest-regressions/` beside the test's source file (proptest tries them first next
/// time; commit one to keep it), and shrinking bounded so a failure reports quickly.
pub fn config(target: &str, cases: u32) -> ProptestConfig {
    use proptest::test_runner::{FileFailurePersistence, RngSeed};
    ProptestConfig {
        cases,
        rng_seed: RngSeed::Fixed(seed_of(target)),
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource(
            "proptest-regressions",
        ))),
        max_shrink_iters: 2000,
        ..ProptestConfig::default()
    }
}

/// A target's seed: FNV-1a of its name.
pub fn seed_of(target: &str) -> u64 {
    target.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest! {
        #![proptest_config(config("edits", 500))]
        #[test]
        fn each_edit_changes_the_text_where_and_as_it_says(edits in edits(6)) {
            // Places are taken on character boundaries (a byte place inside "é" would panic),
            // and each edit keeps what comes before its place and changes the length by what
            // it inserts, removes or repeats.
            let mut text = "{\"é\": [1, 2.5, \"ü\"]}".to_string();
            for e in &edits {
                let chars: Vec<char> = text.chars().collect();
                let len = chars.len();
                let (place, expected) = match *e {
                    Edit::Insert(i, t) => (i, len + t.chars().count()),
                    Edit::Replace(i, n, t) => {
                        let p = i as usize % (len + 1);
                        (i, len - n.min(len - p) + t.chars().count())
                    }
                    Edit::Delete(i, n) => (i, len - n.min(len - i as usize % (len + 1))),
                    Edit::Repeat(i, n) => (i, len + n.min(len - i as usize % (len + 1))),
                };
                let out = apply(&text, std::slice::from_ref(e));
                let kept: String = chars[..place as usize % (len + 1)].iter().collect();
                prop_assert!(out.starts_with(&kept), "{e:?} on {text:?} gave {out:?}");
                prop_assert_eq!(out.chars().count(), expected, "{:?} on {:?}", e, text);
                text = out;
            }
            prop_assert_eq!(text, apply("{\"é\": [1, 2.5, \"ü\"]}", &edits));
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
