//! The digital twin: the quadruped's URDF in rapier3d, with hobby-servo, motion-capture and
//! on-board sensor models, on the paper's 3.5 m × 2.5 m platform.
//!
//! The twin produces exactly the streams the hardware produces (servo telemetry, mocap poses)
//! and takes exactly its input (servo commands). It emulates the person at the platform, who
//! puts the robot back when it leaves the platform or falls, and counts those interventions.
//!
//! Behind feature `device` it also plays the robot over MQTT (`device`, `quaid twin`).
//!
//! Dependencies: `quaid-robot` (the contract; its `mqtt` transport with `device`) and the physics stack.
//! It must not depend on the learner or the models: the twin cannot know who drives it.

mod config;
#[cfg(feature = "device")]
pub mod device;
mod error;
pub mod fit;
pub mod margin;
mod mocap;
pub mod protocol;
pub mod report;
pub mod scripted;
mod sensors;
pub mod servo;
mod twin;
mod world;

pub use config::{
    DEFAULT_TWIN_CONFIG, DeviceConfig, DomainRandConfig, GaitConfig, ImuConfig, MocapConfig, PhysicsConfig, PlatformConfig,
    NetworkConfig, RangeConfig, RobotSection, SafeMode, ServoLinkConfig, TwinConfig,
};
pub use error::SimError;
pub use quaid_robot::{Intervention, InterventionKind};
pub use twin::{ServoLoad, StepOutput, Truth, Twin, TwinStats};
pub use world::{BuildParams, Placement, RobotModel};
