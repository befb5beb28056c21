//! A twin's running state as bytes, for resumable checkpoints: rapier's whole world and the
//! `TwinState`, restored only into a twin of the same configuration.

use serde::{Deserialize, Serialize};

use super::{Twin, TwinState};
use crate::SimError;

/// Everything of a twin that changes as it runs (the rest is rebuilt from its configuration):
/// rapier's whole world (bodies, joints, contacts and their warm-start impulses, islands, the
/// broad phase), the servo and mocap models and every random stream.
#[derive(Serialize, Deserialize)]
struct Snapshot<W, S> {
    /// The configuration and build the snapshot was taken with (a twin restores only its own).
    made_by: String,
    physics: W,
    state: S,
}

impl Twin {
    /// The twin's whole running state as bytes: restored into a twin built from the same
    /// configuration ([`Twin::restore`]), it goes on exactly as this one does, bit for bit.
    pub fn snapshot(&self) -> Vec<u8> {
        let s = Snapshot { made_by: self.made_by(), physics: &self.world.physics, state: &self.state };
        postcard::to_allocvec(&s).expect("a twin's state always encodes")
    }

    /// Puts this twin into the state [`Twin::snapshot`] saved. Refused (and nothing changed)
    /// for bytes that do not decode or come from a twin of another configuration.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<(), SimError> {
        let s: Snapshot<rapier3d::prelude::PhysicsWorld, TwinState> =
            postcard::from_bytes(bytes).map_err(|e| SimError::Snapshot(format!("the saved state does not decode ({e}); it is damaged or from another version of quaid")))?;
        if s.made_by != self.made_by() {
            return Err(SimError::Snapshot(
                "the saved state is of a twin with another configuration (seed, physics, robot or domain randomization), or of one saved by another version of quaid (whose configuration had other keys): resume it with the version that made it, or train the run again"
                    .into(),
            ));
        }
        // A fresh build has the same handles as the world saved (every build, the first and each
        // re-placement, inserts the same bodies in the same order).
        if s.physics.bodies.len() != self.world.physics.bodies.len() || s.physics.multibody_joints.iter().count() != self.world.physics.multibody_joints.iter().count() {
            return Err(SimError::Snapshot("the saved world holds another robot".into()));
        }
        self.world.physics = s.physics;
        self.state = s.state;
        Ok(())
    }

    fn made_by(&self) -> String {
        format!("{:?} {:?}", self.config, self.build)
    }
}
