//! Checks of configuration values, each failure naming the setting's full key
//! (`learner.learning_rate = NaN: must be a positive finite number`). A crate checks its own
//! section with keys relative to it; whoever nests the section prefixes them with
//! [`SettingError::within`].

/// A setting that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key} = {value}: {rule}")]
pub struct SettingError {
    /// The setting's key, dotted from the outermost section that has been added so far.
    pub key: String,
    /// The value as given.
    pub value: String,
    /// What the value must be.
    pub rule: String,
}

impl SettingError {
    /// An error for `key = value`.
    pub fn new(
        key: impl Into<String>,
        value: impl std::fmt::Display,
        rule: impl Into<String>,
    ) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
            rule: rule.into(),
        }
    }

    /// The same error with `section.` before the key.
    #[must_use]
    pub fn within(mut self, section: &str) -> Self {
        self.key = format!("{section}.{}", self.key);
        self
    }
}

/// `value` is finite and above zero.
///
/// # Errors
/// Otherwise.
pub fn positive(key: &str, value: f64) -> Result<(), SettingError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SettingError::new(
            key,
            value,
            "must be a positive finite number",
        ))
    }
}

/// `value` is finite and not negative.
///
/// # Errors
/// Otherwise.
pub fn non_negative(key: &str, value: f64) -> Result<(), SettingError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SettingError::new(key, value, "must be a finite number ≥ 0"))
    }
}

/// `value` is finite.
///
/// # Errors
/// Otherwise.
pub fn finite(key: &str, value: f64) -> Result<(), SettingError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(SettingError::new(key, value, "must be a finite number"))
    }
}

/// `value` lies in `[low, high]` (and is not NaN).
///
/// # Errors
/// Otherwise.
pub fn within(key: &str, value: f64, low: f64, high: f64) -> Result<(), SettingError> {
    if (low..=high).contains(&value) {
        Ok(())
    } else {
        Err(SettingError::new(
            key,
            value,
            format!("must lie in [{low}, {high}]"),
        ))
    }
}

/// `value` lies in `(0, 1]`.
///
/// # Errors
/// Otherwise.
pub fn fraction(key: &str, value: f64) -> Result<(), SettingError> {
    if value > 0.0 && value <= 1.0 {
        Ok(())
    } else {
        Err(SettingError::new(key, value, "must lie in (0, 1]"))
    }
}

/// A count of at least `min`.
///
/// # Errors
/// Otherwise.
pub fn at_least(key: &str, value: usize, min: usize) -> Result<(), SettingError> {
    if value >= min {
        Ok(())
    } else {
        Err(SettingError::new(
            key,
            value,
            format!("must be at least {min}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_error_names_the_full_key_the_value_and_the_rule() {
        let sut = positive("learning_rate", f64::NAN)
            .unwrap_err()
            .within("learner");
        assert_eq!(
            sut.to_string(),
            "learner.learning_rate = NaN: must be a positive finite number"
        );
        assert_eq!(
            at_least("n_drones", 0, 1)
                .unwrap_err()
                .within("layout")
                .within("swarm")
                .to_string(),
            "swarm.layout.n_drones = 0: must be at least 1"
        );
    }

    #[test]
    fn each_check_refuses_what_it_says_and_nothing_else() {
        assert!(positive("k", 1e-300).is_ok() && positive("k", 0.0).is_err());
        assert!(positive("k", f64::INFINITY).is_err());
        assert!(non_negative("k", 0.0).is_ok() && non_negative("k", -1e-9).is_err());
        assert!(finite("k", -3.0).is_ok() && finite("k", f64::NEG_INFINITY).is_err());
        assert!(within("k", 1.0, 0.0, 1.0).is_ok() && within("k", f64::NAN, 0.0, 1.0).is_err());
        assert!(fraction("k", 1.0).is_ok() && fraction("k", 0.0).is_err());
        assert!(at_least("k", 2, 2).is_ok() && at_least("k", 1, 2).is_err());
    }
}
