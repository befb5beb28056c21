//! Building a twin: its world, servo, mocap and sensor models from the configuration, with
//! domain randomization's draws (one stream, drawn in a fixed order) and every model's own
//! random stream seeded from the twin's seed.

use std::collections::VecDeque;

use quaid_robot::NUM_SERVOS;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{ServoLoad, Streams, Twin, TwinState, TwinStats};
use crate::mocap::{Mocap, MocapParams};
use crate::sensors::{Imu, RangeSensor};
use crate::servo::{Servo, ServoParams};
use crate::world::{BuildParams, Placement, RobotModel};
use crate::{SimError, TwinConfig};

fn stream(seed: u64, id: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(id);
    rng
}

fn draw(rng: &mut impl Rng, [lo, hi]: [f32; 2]) -> f32 {
    if hi > lo { rng.random_range(lo..=hi) } else { lo }
}

impl Twin {
    /// Builds the twin the configuration describes (its robot, from the builtin or a file).
    pub fn from_config(config: TwinConfig) -> Result<Self, SimError> {
        let model = config.robot_model()?;
        Self::new(config, model)
    }

    /// Builds a twin of `model` configured by `config`.
    pub fn new(config: TwinConfig, model: RobotModel) -> Result<Self, SimError> {
        config.validate()?;
        let seed = config.seed;
        let mut dr = stream(seed, 0);
        let d = &config.domain_rand;
        let on = d.enabled;
        let spec = &model.config.servo;
        let build = BuildParams {
            ground_friction: if on { draw(&mut dr, d.ground_friction) } else { config.physics.ground_friction },
            link_mass_scale: (0..model.num_links()).map(|_| if on { draw(&mut dr, d.link_mass_scale) } else { 1.0 }).collect(),
            armature_kg_m2: spec.armature_kg_m2,
            friction_nm: spec.friction_nm,
            body_fixed_at_m: config.platform.body_fixed_at_m,
        };
        let servo_params: [ServoParams; NUM_SERVOS] = std::array::from_fn(|_| {
            let speed = if on { draw(&mut dr, d.servo_speed_scale) } else { 1.0 };
            let torque = if on { draw(&mut dr, d.servo_torque_scale) } else { 1.0 };
            ServoParams {
                speed_rad_s: spec.rated_speed_rad_s() * speed,
                stall_torque_nm: spec.stall_torque_nm * torque,
                deadband_rad: spec.deadband_rad,
                command_resolution_rad: spec.command_resolution_rad,
                readback_resolution_rad: spec.readback_resolution_rad,
                readback_noise_rad: config.servo_link.readback_noise_rad,
                gain_nm_per_rad: spec.position_gain_nm_per_rad,
                damping_nm_s_per_rad: spec.damping_nm_s_per_rad,
                idle_current_a: spec.idle_current_a,
                stall_current_a: spec.stall_current_a,
                envelope: spec.envelope,
            }
        });
        let trim_error_rad: [f32; NUM_SERVOS] = std::array::from_fn(|_| if on { draw(&mut dr, d.servo_trim_rad) } else { 0.0 });
        let command_latency_s = f64::from(if on { draw(&mut dr, d.servo_latency_s) } else { config.servo_link.latency_s });
        let m = &config.mocap;
        let mocap = Mocap::new(MocapParams {
            period_s: 1.0 / f64::from(m.rate_hz),
            latency_s: f64::from(if on { draw(&mut dr, d.mocap_latency_s) } else { m.latency_s }),
            position_noise_m: m.position_noise_m,
            orientation_noise_rad: m.orientation_noise_rad,
            dropout_probability: m.dropout_probability,
        });

        let (rated_v, idle_a) = (spec.supply_voltage_v, NUM_SERVOS as f32 * spec.idle_current_a);
        let stand_rad: [f32; NUM_SERVOS] = std::array::from_fn(|i| model.config.joints[i].to_angle(0.0));
        let placement = Placement {
            x_m: config.platform.start_m[0],
            y_m: config.platform.start_m[1],
            yaw_rad: config.platform.start_yaw_rad,
            joints_rad: std::array::from_fn(|i| stand_rad[i] + trim_error_rad[i]),
        };
        let world = model.build(&config.physics, &build, &placement)?;
        let nominal_height_m = world.spawn_height_m;
        let servos = std::array::from_fn(|i| Servo::new(servo_params[i].clone(), stand_rad[i]));
        let imu = config.imu.enabled.then(|| Imu::new(config.imu.clone()));
        let range = config.range.enabled.then(|| RangeSensor::new(config.range.clone(), &config.platform));
        Ok(Self {
            config,
            model,
            build,
            world,
            trim_error_rad,
            command_latency_s,
            frame_wait_s: None,
            imu,
            range,
            stand_rad,
            nominal_height_m,
            loads: [ServoLoad::default(); NUM_SERVOS],
            supply_v: rated_v,
            state: TwinState {
                streams: Streams {
                    command: stream(seed, 1),
                    readback: stream(seed, 2),
                    mocap: stream(seed, 3),
                    imu: stream(seed, 4),
                    range: stream(seed, 5),
                },
                servos,
                pending: VecDeque::new(),
                last_scheduled_s: 0.0,
                last_cmd_seq: 0,
                last_frame_wait_s: None,
                mocap,
                time_s: 0.0,
                telemetry_seq: 0,
                fallen_for_s: 0.0,
                stuck_for_s: 0.0,
                interventions: Vec::new(),
                stats: TwinStats::default(),
                limp: false,
                supply_current_a: idle_a,
            },
        })
    }
}
