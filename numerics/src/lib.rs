//! The numerical toolkit the learner (f64), the controller and the baselines (f32) share.
//!
//! * [`dense`]: a dense layer (affine map and activation) as one op on the `gemm` kernels.
//! * [`adam`]: one Adam over candle variables, generic over the float it updates in, with
//!   state that can follow a growing parameter and a checkpoint of its moments.
//! * [`init`]: PyTorch's `nn.Linear` initialisation from a seeded generator (candle's own
//!   initialisers draw from an unseeded one).
//! * [`op`]: what every custom op needs on the host: its input as one contiguous slice, and an
//!   error naming the op.

pub mod adam;
pub mod dense;
pub mod init;
pub mod op;

pub use adam::{Adam, AdamConfig, Float};
