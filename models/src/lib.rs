//! Neural networks for R-TD3 on burn's CPU backends: the frozen GRU sequence encoder, the actor
//! and the twin critics, each with its `Config`.
//!
//! Empty until the trainer issue lands: the crate exists now so that the workspace has the
//! layout every later issue builds on. It may depend on burn only, never on the twin.
