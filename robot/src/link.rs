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

/// One link of the robot's body: its collision shapes as a triangle mesh in the link's own frame
/// (metres), and where the link is now in the world (z up). For renders and recordings.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyMesh {
    pub link: String,
    /// The link frame's origin in the world, metres.
    pub position_m: [f32; 3],
    /// The link frame's orientation in the world, a unit quaternion (w, x, y, z).
    pub quat_wxyz: [f32; 4],
    /// In the link's frame.
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl BodyMesh {
    /// The vertices where they are now, in the world frame. (A quaternion rotation by hand: the
    /// robot's contract crate carries no linear algebra library for these six lines.)
    pub fn world_vertices(&self) -> Vec<[f32; 3]> {
        let [w, qx, qy, qz] = self.quat_wxyz;
        let cross = |a: [f32; 3], b: [f32; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
        self.vertices
            .iter()
            .map(|&v| {
                // v' = v + 2w (q × v) + 2 q × (q × v), q the quaternion's vector part.
                let q = [qx, qy, qz];
                let t = cross(q, v).map(|c| 2.0 * c);
                let u = cross(q, t);
                [0, 1, 2].map(|k| v[k] + w * t[k] + u[k] + self.position_m[k])
            })
            .collect()
    }

    /// The mean of its vertices in the world frame (where a camera following it looks).
    pub fn centre(&self) -> [f32; 3] {
        let world = self.world_vertices();
        let n = world.len().max(1) as f32;
        [0, 1, 2].map(|k| world.iter().map(|p| p[k]).sum::<f32>() / n)
    }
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
    /// Where [`Link::body`] knows the body: every link's name, position and orientation
    /// (w, x, y, z) alone, without building its meshes again.
    fn link_poses(&self) -> Option<Vec<(String, [f32; 3], [f32; 4])>> {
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

#[cfg(test)]
mod tests {
    use super::BodyMesh;

    #[test]
    fn a_links_vertices_are_turned_and_moved_into_the_world() {
        // A quarter turn about z (w = cos 45°, z = sin 45°), then 1 m up.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let mesh = BodyMesh { link: "l".into(), position_m: [0.0, 0.0, 1.0], quat_wxyz: [h, 0.0, 0.0, h], vertices: vec![[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]], triangles: vec![] };
        let world = mesh.world_vertices();
        for (got, want) in world.iter().zip([[0.0, 1.0, 1.0], [-2.0, 0.0, 1.0]]) {
            assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-6), "{got:?} != {want:?}");
        }
        assert!(mesh.centre().iter().zip([-1.0, 0.5, 1.0]).all(|(g, w)| (g - w).abs() < 1e-6), "{:?}", mesh.centre());
    }
}
