//! What can go wrong in a run that a caller branches on. Everything else is an `anyhow` error
//! with context; these travel inside it (`err.downcast_ref::<LearnerError>()`).

use quaid_robot::LinkError;

#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// The link to the robot failed (timeout, broker down, robot offline) or refused a command.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The policy's action was refused before anything was sent: wrong length or not finite.
    #[error("action refused, nothing was sent: {0}")]
    BadAction(String),
    /// No usable motion-capture pose has arrived yet.
    #[error("no motion-capture pose has arrived yet: is the mocap stream running?")]
    NoMocap,
    /// A frame or value from the robot or mocap was not finite (counted, never used).
    #[error("not finite: {0}")]
    NonFinite(String),
    /// A TD3 update produced a non-finite loss: the networks are no longer usable, so nothing
    /// of them is saved or acted on after it.
    #[error("the TD3 update diverged at update {update}: {what} is not finite")]
    Diverged { update: u64, what: String },
    /// The run was asked to stop (Ctrl-C, SIGTERM): it stopped cleanly and saved what it had.
    #[error("stopped on request (Ctrl-C or SIGTERM)")]
    Stopped,
}
