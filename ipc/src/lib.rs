//! The shared vocabulary of AUC's crates: how data that comes from outside — a file, a message,
//! a setting — is checked before anything acts on it. (The pipeline's payloads join it with the
//! pipeline issue; this crate depends on no crate of ours.)

#[cfg(feature = "fuzz")]
pub mod fuzz;
pub mod json;
pub mod setting;

pub use json::JsonError;
pub use setting::SettingError;
