//! The learner of AUC: partial preferences over plant dynamic parameters (PDPs) in, a full PDP
//! trajectory with its uncertainty out.
//!
//! * [`feedback`]: feedback items (directions or values for *some* PDPs at a time), their
//!   validation and conversion into targets, and the durable append-only log.
//! * [`model`]: the sparse Bayesian GPLVM with a GP prior over time on its latent points,
//!   trained by doubly-stochastic variational inference; prediction; the safety term.
//! * [`ensemble`]: several starts of the model fitted side by side, the prediction their
//!   mixture.
//! * [`learner`]: log and model together; rebuilding a model from its log exactly.
//! * [`node`]: the learner on the pipeline, with its tally and the feedback rate limit ([`limit`]).
//! * [`query`]: the times where feedback would help most.
//! * [`ops`]: Cholesky and triangular-solve custom ops for candle, with analytic backward passes.
//! * [`synthetic`]: feedback from a known correlated ground truth, for tests and benchmarks.
//! * [`icm`]: the multitask GP (intrinsic coregionalisation) the GPLVM is measured against and
//!   starts from.
//! * [`independent`]: independent per-PDP GP regression on time, the reference the model must beat.

pub mod calibration;
pub mod data;
pub mod ensemble;
pub mod error;
pub mod feedback;
pub mod icm;
pub mod independent;
pub mod learner;
pub mod limit;
pub mod model;
pub mod node;
pub mod ops;
pub mod quadrature;
pub mod query;
pub mod space;
pub mod svgp;
pub mod synthetic;
pub mod tally;

pub use auc_ipc::PdpSpec;
pub use ensemble::Ensemble;
pub use error::{FeedbackError, LearnerError};
pub use feedback::{Direction, FeedbackItem, FeedbackLog, LogRecord, Origin, Preference, Sample};
pub use learner::{INTERIM_ITERATIONS, Learner};
pub use model::{
    AnswerLikelihood, BandCalibration, ElboTerms, Gplvm, GplvmConfig, GplvmParams, Prediction,
    SafetyAnchor, SafetyTerm,
};
pub use space::PdpSpace;
