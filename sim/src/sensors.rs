//! On-board sensors for robots without motion capture, as the paper's robot first had: an IMU
//! whose yaw drifts, and a forward time-of-flight range sensor that sees the platform's walls.

use quaid_robot::{ImuReading, RangeReading};
use rand::Rng;
use rapier3d::parry::query::{Ray, RayCast};
use rapier3d::parry::shape::{Cuboid, HalfSpace};
use rapier3d::prelude::{Pose, Rotation, Vec3};

use crate::mocap::{quat_wxyz, small_rotation};
use crate::servo::gaussian;
use crate::{ImuConfig, PlatformConfig, RangeConfig};

/// The walls around the platform, seen by the range sensor only, m (estimate: a 15 cm rim).
const WALL_HEIGHT_M: f32 = 0.15;

pub struct Imu {
    config: ImuConfig,
}

impl Imu {
    pub fn new(config: ImuConfig) -> Self {
        Self { config }
    }

    /// Reading at time `t_s` for the true pose and world-frame angular velocity.
    pub fn read(&self, t_s: f64, truth: &Pose, angvel_world: Vec3, rng: &mut impl Rng) -> ImuReading {
        let c = &self.config;
        // Without a magnetometer the fused yaw integrates the gyro's z bias: a steady drift.
        let drift = Rotation::from_rotation_z((f64::from(c.yaw_drift_rad_s) * t_s) as f32);
        let orientation = drift * truth.rotation * small_rotation(rng, c.orientation_noise_rad);
        let gyro = truth.rotation.inverse() * angvel_world
            + Vec3::new(0.0, 0.0, c.yaw_drift_rad_s)
            + Vec3::new(gaussian(rng, c.gyro_noise_rad_s), gaussian(rng, c.gyro_noise_rad_s), gaussian(rng, c.gyro_noise_rad_s));
        ImuReading { quat_wxyz: quat_wxyz(orientation), gyro_rad_s: gyro.to_array() }
    }
}

/// Forward-looking time-of-flight sensor: a parry ray cast against the platform's walls and
/// the floor.
pub struct RangeSensor {
    config: RangeConfig,
    walls: Vec<(Pose, Cuboid)>,
}

impl RangeSensor {
    pub fn new(config: RangeConfig, platform: &PlatformConfig) -> Self {
        let (hx, hy, h) = (platform.size_x_m / 2.0, platform.size_y_m / 2.0, WALL_HEIGHT_M / 2.0);
        let t = 0.01; // wall half-thickness
        let walls = vec![
            (Pose::from_translation(Vec3::new(0.0, hy + t, h)), Cuboid::new(Vec3::new(hx + 2.0 * t, t, h))),
            (Pose::from_translation(Vec3::new(0.0, -hy - t, h)), Cuboid::new(Vec3::new(hx + 2.0 * t, t, h))),
            (Pose::from_translation(Vec3::new(hx + t, 0.0, h)), Cuboid::new(Vec3::new(t, hy + 2.0 * t, h))),
            (Pose::from_translation(Vec3::new(-hx - t, 0.0, h)), Cuboid::new(Vec3::new(t, hy + 2.0 * t, h))),
        ];
        Self { config, walls }
    }

    /// True distance along the sensor's axis to the nearest wall or the floor, within range.
    pub fn true_distance(&self, truth: &Pose) -> Option<f32> {
        let origin = *truth * Vec3::from_array(self.config.mount_m);
        let ray = Ray::new(origin, truth.rotation * Vec3::X);
        let floor = HalfSpace::new(Vec3::Z).cast_ray(&Pose::IDENTITY, &ray, self.config.max_range_m, true);
        self.walls
            .iter()
            .filter_map(|(pose, wall)| wall.cast_ray(pose, &ray, self.config.max_range_m, true))
            .chain(floor)
            .reduce(f32::min)
    }

    pub fn read(&self, truth: &Pose, rng: &mut impl Rng) -> RangeReading {
        let distance_m = self.true_distance(truth).map(|d| (d + gaussian(rng, self.config.noise_m)).max(0.0));
        RangeReading { distance_m }
    }
}
