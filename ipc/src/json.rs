//! JSON input with errors a person can act on. JSON has no NaN or infinity, and serde_json's
//! message for one ("expected value at line 1 column 7") does not say so: [`from_str`] names the
//! token instead, so a non-finite number and any other malformed text get different messages.

use serde::de::DeserializeOwned;

/// Why a JSON text was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum JsonError {
    /// A bare `NaN`, `Infinity` or `inf` where a number should be.
    #[error(
        "line {line} column {column}: {token} is not a number JSON can hold (write a finite number)"
    )]
    NotFinite {
        /// The token as written (`NaN`, `-Infinity`, ..).
        token: String,
        /// 1-based line of its first character.
        line: usize,
        /// 1-based column of its first character.
        column: usize,
    },
    /// Any other malformed text, or JSON of the wrong shape (serde_json's message, with line
    /// and column).
    #[error("{0}")]
    Malformed(#[from] serde_json::Error),
}

/// Parses `text` as a `T`.
///
/// # Errors
/// [`JsonError::NotFinite`] when the first problem is a non-finite number, otherwise
/// [`JsonError::Malformed`].
pub fn from_str<T: DeserializeOwned>(text: &str) -> Result<T, JsonError> {
    serde_json::from_str(text).map_err(|e| diagnose(text, e))
}

/// Turns serde_json's error on `text` into a [`JsonError`], naming a non-finite number that
/// stands at or before the place the parser stopped.
pub fn diagnose(text: &str, error: serde_json::Error) -> JsonError {
    match first_non_finite(text) {
        Some((token, line, column)) if (line, column) <= (error.line(), error.column()) => {
            JsonError::NotFinite {
                token,
                line,
                column,
            }
        }
        _ => JsonError::Malformed(error),
    }
}

/// The first bare word outside strings that spells a non-finite number, with its 1-based line
/// and column.
fn first_non_finite(text: &str) -> Option<(String, usize, usize)> {
    let (mut line, mut column) = (1, 0);
    let (mut in_string, mut escaped) = (false, false);
    let mut word: Option<(String, usize, usize)> = None;
    let finish = |word: &mut Option<(String, usize, usize)>| -> Option<(String, usize, usize)> {
        let (token, l, c) = word.take()?;
        let bare = token.trim_start_matches(['-', '+']).to_ascii_lowercase();
        matches!(bare.as_str(), "nan" | "inf" | "infinity").then_some((token, l, c))
    };
    for ch in text.chars() {
        if ch == '\n' {
            line += 1;
            column = 0;
        } else {
            column += 1;
        }
        if in_string {
            match (escaped, ch) {
                (true, _) => escaped = false,
                (false, '\\') => escaped = true,
                (false, '"') => in_string = false,
                _ => {}
            }
            continue;
        }
        let continues = ch.is_ascii_alphabetic()
            || (matches!(ch, '-' | '+') && word.as_ref().is_none_or(|(w, ..)| w.is_empty()));
        if continues {
            word.get_or_insert_with(|| (String::new(), line, column))
                .0
                .push(ch);
            continue;
        }
        if let Some(found) = finish(&mut word) {
            return Some(found);
        }
        in_string = ch == '"';
    }
    finish(&mut word)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn error(text: &str) -> JsonError {
        from_str::<serde_json::Value>(text).unwrap_err()
    }

    #[test]
    fn a_non_finite_number_is_named_with_its_place() {
        let sut = error("[[0, 0,\n  -Infinity, 1]]");
        assert_eq!(
            sut.to_string(),
            "line 2 column 3: -Infinity is not a number JSON can hold (write a finite number)"
        );
        assert!(matches!(error("{\"a\": NaN}"), JsonError::NotFinite { .. }));
        assert!(matches!(error("[inf]"), JsonError::NotFinite { .. }));
    }

    #[test]
    fn other_malformed_text_gets_serdes_message_without_mentioning_nan() {
        for text in [
            "[1, 2",
            "{\"a\": nope}",
            "[1,, 2]",
            "\"NaN\" x",
            "[true, NaN",
        ] {
            let sut = error(text);
            if text == "[true, NaN" {
                assert!(matches!(sut, JsonError::NotFinite { .. }), "{text}");
                continue;
            }
            assert!(matches!(sut, JsonError::Malformed(_)), "{text}: {sut}");
            assert!(!sut.to_string().contains("NaN"), "{text}: {sut}");
        }
    }

    #[test]
    fn nan_inside_a_string_is_text_not_a_number() {
        let sut: Vec<String> = from_str(r#"["NaN", "a \" NaN"]"#).unwrap();
        assert_eq!(sut, ["NaN", "a \" NaN"]);
    }

    #[test]
    fn a_non_finite_token_after_the_first_error_is_not_blamed() {
        let sut = error("[1 2, NaN]");
        assert!(matches!(sut, JsonError::Malformed(_)), "{sut}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            // A seed of its own, the same on every run: a failure replays anywhere.
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x6a73_6f6e),
            ..proptest::prelude::ProptestConfig::with_cases(2000)
        })]
        #[test]
        fn any_text_parses_or_is_refused_without_panicking(text in "\\PC{0,64}") {
            let _ = from_str::<serde_json::Value>(&text);
        }
    }
}
