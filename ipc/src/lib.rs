//! The shared vocabulary of AUC's crates: the plant dynamic parameters (PDPs) they all speak of,
//! and how data that comes from outside — a file, a message, a setting — is checked before
//! anything acts on it. (The pipeline's payloads join it; this crate depends on no crate of
//! ours.)

#[cfg(feature = "fuzz")]
pub mod fuzz;
pub mod journal;
pub mod json;
pub mod link;
pub mod message;
pub mod node;
pub mod pdp;
pub mod ports;
pub mod sender;
pub mod setting;

pub use json::JsonError;
pub use pdp::PdpSpec;
pub use setting::SettingError;
