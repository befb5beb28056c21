//! The trainer's view of a robot: send commands, receive what the robot and the motion-capture
//! system published. Everything above a link is the same code whichever link it is: the
//! in-process twin (lockstep), the twin over MQTT, or the hardware over MQTT.

use std::time::Duration;

use crate::{Intervention, MocapPose, ServoCommand, Telemetry};

/// What arrived with one telemetry sample: the sample, the mocap frames published since the
/// previous one (oldest first; possibly none), and interventions.
#[derive(Clone, Debug, PartialEq)]
pub struct Inbound {
    pub telemetry: Telemetry,
    pub mocap: Vec<MocapPose>,
    pub events: Vec<Intervention>,
}

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The link's configuration is impossible (a bad URL, a missing robot id, an unset
    /// password variable): nothing was attempted. `origin` names the file or section.
    #[error("link configuration {origin}: {message}")]
    Config { origin: String, message: String },
    /// The command was refused before it could reach a servo (and counted).
    #[error("command refused: {0}")]
    Refused(String),
    /// No telemetry within the timeout.
    #[error("no telemetry from the robot within {0:?}")]
    Timeout(Duration),
    /// The link is down (broker unreachable, robot offline).
    #[error("link down: {0}")]
    Down(String),
}

/// One link of the robot's body as a triangle mesh in the world frame (metres, z up): its
/// collision shapes where it is now. For renders.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyMesh {
    pub link: String,
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

pub trait Link {
    /// Sends a servo command to the robot.
    fn send(&mut self, cmd: &ServoCommand) -> Result<(), LinkError>;
    /// Waits at most `timeout` for the robot's next telemetry sample.
    fn next(&mut self, timeout: Duration) -> Result<Inbound, LinkError>;
    /// Every link of the body where the link can know it (the in-process twin: simulator
    /// truth). A real robot over MQTT cannot: None.
    fn body(&self) -> Option<Vec<BodyMesh>> {
        None
    }
    /// The robot's whole state as bytes where the link holds it (the in-process twin), for
    /// resumable checkpoints. A real robot is where it is: None.
    fn snapshot(&self) -> Option<Vec<u8>> {
        None
    }
    /// Puts the robot back into the state [`Link::snapshot`] gave. `Ok(false)`: this link's
    /// robot cannot be put anywhere (a real one), nothing was done.
    fn restore(&mut self, _state: &[u8]) -> Result<bool, LinkError> {
        Ok(false)
    }
}
