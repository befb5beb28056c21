//! The motion-capture model: an OptiTrack-like stream of body poses at its own rate and on its
//! own clock, with noise, latency and dropped frames, independent of the robot's telemetry.

use std::collections::VecDeque;

use quaid_robot::MocapPose;
use rand::Rng;
use rapier3d::prelude::{Pose, Rotation, Vec3};

use crate::servo::gaussian;

/// Noise and timing of the stream (after domain randomization).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct MocapParams {
    pub period_s: f64,
    pub latency_s: f64,
    pub position_noise_m: f32,
    pub orientation_noise_rad: f32,
    pub dropout_probability: f32,
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Mocap {
    params: MocapParams,
    next_exposure_s: f64,
    /// Frame counter: it advances for dropped frames too, so a receiver sees the gap.
    frame: u64,
    in_flight: VecDeque<(f64, MocapPose)>,
    /// Frames lost so far (for reports; a receiver infers them from the frame numbers).
    pub dropped: u64,
}

impl Mocap {
    pub fn new(params: MocapParams) -> Self {
        Self { next_exposure_s: 0.0, frame: 0, in_flight: VecDeque::new(), dropped: 0, params }
    }

    /// Called after each physics step ending at `now_s` with the true body pose: exposes every
    /// frame whose exposure time has come (the pose is the one at the end of the physics step,
    /// so exposure timing is resolved to one physics step).
    pub fn observe(&mut self, now_s: f64, truth: &Pose, rng: &mut impl Rng) {
        while self.next_exposure_s <= now_s + 1e-9 {
            let exposure = self.next_exposure_s;
            self.next_exposure_s += self.params.period_s;
            self.frame += 1;
            if rng.random::<f32>() < self.params.dropout_probability {
                self.dropped += 1;
                continue;
            }
            let p = &self.params;
            let position = truth.translation
                + Vec3::new(gaussian(rng, p.position_noise_m), gaussian(rng, p.position_noise_m), gaussian(rng, p.position_noise_m));
            let rotation = truth.rotation * small_rotation(rng, p.orientation_noise_rad);
            let pose = MocapPose {
                seq: self.frame,
                t_us: (exposure * 1e6).round() as u64,
                position_m: position.to_array(),
                quat_wxyz: quat_wxyz(rotation),
            };
            self.in_flight.push_back((exposure + p.latency_s, pose));
        }
    }

    /// Frames published by `now_s`, oldest first.
    pub fn deliver(&mut self, now_s: f64, out: &mut Vec<MocapPose>) {
        while let Some((at, _)) = self.in_flight.front() {
            if *at > now_s + 1e-9 {
                break;
            }
            out.extend(self.in_flight.pop_front().map(|(_, pose)| pose));
        }
    }
}

/// A rotation by a random small angle: each axis-angle component drawn from N(0, sigma²).
pub fn small_rotation(rng: &mut impl Rng, sigma: f32) -> Rotation {
    Rotation::from_scaled_axis(Vec3::new(gaussian(rng, sigma), gaussian(rng, sigma), gaussian(rng, sigma)))
}

pub fn quat_wxyz(r: Rotation) -> [f32; 4] {
    [r.w, r.x, r.y, r.z]
}
