//! The environment over any link: the trainer's view of a task ([`Environment`]) and the
//! quadruped's ([`RobotEnv`]): the observation assembled from telemetry and mocap part by part
//! ([`layout`], [`observation`]), the reward from named, weighted terms ([`reward`]), actions
//! through the exponential filter to the servos, directly or on the reference gait
//! ([`action`]), one exchange with the robot through outages ([`link`]), the left-right mirror
//! image ([`mirror`]).

mod action;
mod environment;
pub mod layout;
mod link;
mod mirror;
mod observation;
mod pose;
mod reward;
mod robot;
#[cfg(test)]
mod tests;

pub use environment::{Agg, Environment, EpisodeKind, Step};
pub use layout::{Layout, STRIDE_ACTIONS};
pub use mirror::{Affine, Mirror};
pub use pose::wrap;
pub use reward::{ROBOT_METRICS, RewardTerms};
pub use robot::{EnvCounters, RobotEnv, Servos};
