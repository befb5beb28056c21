//! The twin: one simulated robot on its platform, driven exactly as the real one is.
//!
//! The in-process API is the robot's and the motion-capture system's: apply a servo command,
//! advance one control period, read the telemetry and mocap frames that arrived. The only
//! other output is what the person at the platform records (interventions). Ground truth
//! exists for tests and reports only (`Twin::truth`), never for the learner.

use std::collections::VecDeque;

use quaid_robot::{Intervention, InterventionKind, MocapPose, NUM_SERVOS, ServoCommand, Telemetry};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Pose, Vec3};
use serde::{Deserialize, Serialize};

use crate::mocap::{Mocap, MocapParams, quat_wxyz};
use crate::sensors::{Imu, RangeSensor};
use crate::servo::{Servo, ServoParams};
use crate::world::{BuildParams, Placement, RobotModel, World};
use crate::{ResetPlacement, ResetYaw, SimError, TwinConfig};

/// What one control period produced: the robot's telemetry sample, the motion-capture frames
/// published during the period (oldest first; may be empty), and any interventions.
#[derive(Clone, Debug)]
pub struct StepOutput {
    pub telemetry: Telemetry,
    pub mocap: Vec<MocapPose>,
    pub interventions: Vec<Intervention>,
}

/// Simulator truth, for tests and reports only.
#[derive(Clone, Copy, Debug)]
pub struct Truth {
    pub time_s: f64,
    pub position_m: [f32; 3],
    pub quat_wxyz: [f32; 4],
    /// Angle between the body's up axis and the world's, radians.
    pub tilt_rad: f32,
    /// Heading of the body's x axis in the ground plane, radians.
    pub yaw_rad: f32,
    pub joints_rad: [f32; NUM_SERVOS],
    pub joint_rates_rad_s: [f32; NUM_SERVOS],
}

/// What one servo did over the last control period, from the twin's servo model: for reports
/// and tests (the margin report), never the learner.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct ServoLoad {
    /// Mean |torque| of the position loop (the motor's torque, bounded by the envelope), N·m.
    pub mean_abs_torque_nm: f32,
    /// Rated stall torque (at the servo's rated voltage, after domain randomization), N·m.
    pub stall_torque_nm: f32,
    /// Highest driving power over the period (torque × joint rate where both agree), W.
    pub peak_power_w: f32,
    /// The motor's peak power τs(V)·ω0(V)/4 at the supply voltage of that step, W.
    pub available_power_w: f32,
    /// Fraction of physics steps with the loop's drive at its bound (the stall torque at the
    /// supply's voltage: the motor at full voltage).
    pub saturated_frac: f32,
    /// Fraction of physics steps outside the DC motor's torque–speed line (driving faster than
    /// it could at that torque: what the rectangular envelope allows).
    pub beyond_line_frac: f32,
}

/// Counters a report or a health check wants.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TwinStats {
    pub physics_steps: u64,
    pub control_steps: u64,
    pub commands_applied: u64,
    pub commands_rejected: u64,
    pub mocap_frames_dropped: u64,
    pub interventions: u64,
}

#[derive(Clone, Serialize, Deserialize)]
struct PendingCommand {
    apply_at_s: f64,
    seq: u64,
    targets: [f32; NUM_SERVOS],
}

/// Independent random streams, so that switching one model on does not change another's draws.
#[derive(Clone, Serialize, Deserialize)]
struct Streams {
    command: ChaCha8Rng,
    readback: ChaCha8Rng,
    mocap: ChaCha8Rng,
    imu: ChaCha8Rng,
    range: ChaCha8Rng,
    /// The person at the platform (re-placement yaw).
    platform: ChaCha8Rng,
}

pub struct Twin {
    config: TwinConfig,
    model: RobotModel,
    build: BuildParams,
    world: World,
    /// Everything else that changes as it runs (with `world.physics`, what a snapshot holds).
    state: TwinState,
    /// Per-servo trim error (the horn's true offset from the nominal calibration), radians.
    trim_error_rad: [f32; NUM_SERVOS],
    command_latency_s: f64,
    imu: Option<Imu>,
    range: Option<RangeSensor>,
    stand_rad: [f32; NUM_SERVOS],
    nominal_height_m: f32,
    /// The last control period's servo loads and lowest supply voltage (for reports).
    loads: [ServoLoad; NUM_SERVOS],
    supply_v: f32,
}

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

/// The servo and mocap models, the command queue, every random stream and counter.
#[derive(Serialize, Deserialize)]
struct TwinState {
    servos: [Servo; NUM_SERVOS],
    pending: VecDeque<PendingCommand>,
    last_scheduled_s: f64,
    last_cmd_seq: u64,
    mocap: Mocap,
    streams: Streams,
    time_s: f64,
    telemetry_seq: u64,
    fallen_for_s: f64,
    stuck_for_s: f64,
    interventions: Vec<Intervention>,
    stats: TwinStats,
    /// Servo pulses off: the motors apply no torque (e-stop or watchdog).
    limp: bool,
    /// The servos' summed current in the last physics step, amperes: the supply's voltage in
    /// this one follows from it (the `dc_motor` envelope).
    supply_current_a: f32,
}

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
                    platform: stream(seed, 6),
                },
                servos,
                pending: VecDeque::new(),
                last_scheduled_s: 0.0,
                last_cmd_seq: 0,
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

    pub fn config(&self) -> &TwinConfig {
        &self.config
    }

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
            return Err(SimError::Snapshot("the saved state is of a twin with another configuration (seed, physics, robot or domain randomization)".into()));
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

    pub fn robot(&self) -> &RobotModel {
        &self.model
    }

    /// Body height of the robot standing in its neutral pose with rigid servos, metres.
    pub fn nominal_height_m(&self) -> f32 {
        self.nominal_height_m
    }

    pub fn control_period_s(&self) -> f64 {
        self.config.physics.substeps() as f64 / f64::from(self.config.physics.physics_hz)
    }

    pub fn stats(&self) -> TwinStats {
        TwinStats { mocap_frames_dropped: self.state.mocap.dropped, interventions: self.state.interventions.len() as u64, ..self.state.stats.clone() }
    }

    pub fn interventions(&self) -> &[Intervention] {
        &self.state.interventions
    }

    /// The robot receives a servo command now. It takes effect after the link latency and the
    /// PWM frame's jitter. A command with a non-finite or out-of-range target is rejected whole,
    /// counted, and never reaches a servo.
    pub fn command(&mut self, cmd: &ServoCommand) -> Result<(), SimError> {
        if let Some((i, u)) = cmd.targets.iter().enumerate().find(|(_, u)| !(u.is_finite() && u.abs() <= 1.0)) {
            self.state.stats.commands_rejected += 1;
            return Err(SimError::BadCommand(format!(
                "target {i} ({}) is {u}; targets must be finite and within [-1, 1]",
                self.model.config.joints[i].name
            )));
        }
        let c = &self.config.servo_link;
        let jitter = f64::from(c.jitter_s) * self.state.streams.command.random::<f64>();
        // PWM frames go out in order: a command never overtakes the one before it.
        let apply_at_s = (self.state.time_s + self.command_latency_s + jitter).max(self.state.last_scheduled_s);
        self.state.last_scheduled_s = apply_at_s;
        self.state.pending.push_back(PendingCommand { apply_at_s, seq: cmd.seq, targets: cmd.targets });
        Ok(())
    }

    /// Turns the servo pulses off (`true`: the motors apply no torque, the gears backdrive) or
    /// back on (`false`: each servo starts again from where its joint is, towards its target).
    pub fn set_limp(&mut self, limp: bool) {
        if self.state.limp && !limp {
            let states = self.world.joint_states();
            for (i, servo) in self.state.servos.iter_mut().enumerate() {
                servo.rest_at(states[i].0 - self.trim_error_rad[i]);
            }
        }
        self.state.limp = limp;
    }

    pub fn is_limp(&self) -> bool {
        self.state.limp
    }

    /// Advances one control period and returns what the robot and the mocap system published.
    pub fn advance(&mut self) -> StepOutput {
        let substeps = self.config.physics.substeps();
        let dt = self.config.physics.dt_s();
        let mut current_sum = [0.0f32; NUM_SERVOS];
        let rated_v = self.model.config.servo.supply_voltage_v;
        let supply = self.model.config.supply.filter(|_| self.model.config.servo.envelope == quaid_robot::Envelope::DcMotor);
        let mut loads = [ServoLoad::default(); NUM_SERVOS];
        let mut supply_v = f32::INFINITY;
        for _ in 0..substeps {
            self.apply_due_commands();
            let states = self.world.joint_states();
            // The rectangular envelope's supply is ideal: always the rated voltage.
            let v = supply.as_ref().map_or(rated_v, |s| s.voltage_at(self.state.supply_current_a));
            let scale = if supply.is_some() { v / rated_v } else { 1.0 };
            supply_v = supply_v.min(v);
            let mut current = 0.0;
            for (i, servo) in self.state.servos.iter_mut().enumerate() {
                let back_emf = servo.back_emf_nm_s_per_rad();
                if self.state.limp {
                    // Pulses off: the H-bridge lets go, and an open motor does not brake.
                    self.world.drive(i, 0.0, 0.0, 0.0, 0.0, 0.0);
                    if back_emf > 0.0 {
                        self.world.set_joint_damping(i, 0.0);
                    }
                    current_sum[i] += servo.params.idle_current_a;
                    current += servo.params.idle_current_a;
                    continue;
                }
                let (setpoint, rate) = servo.advance_at(dt, scale);
                let trim = self.trim_error_rad[i];
                let (q, qd) = (states[i].0 - trim, states[i].1);
                let limit = servo.drive_limit_nm(scale);
                let p = &servo.params;
                self.world.drive(i, setpoint + trim, rate, p.gain_nm_per_rad, p.damping_nm_s_per_rad, limit);
                if back_emf > 0.0 {
                    self.world.set_joint_damping(i, back_emf);
                }
                let torque = servo.motor_torque_nm(q, qd, limit);
                let a = servo.current_a(torque);
                current_sum[i] += a;
                current += a;
                let (stall, no_load) = (p.stall_torque_nm * scale, p.speed_rad_s * scale);
                let power = torque * qd;
                let l = &mut loads[i];
                l.mean_abs_torque_nm += torque.abs() / substeps as f32;
                // The motor's peak power τs·ω0/4 in the same step as the peak (the voltage sags).
                if l.available_power_w == 0.0 || power > l.peak_power_w {
                    l.peak_power_w = l.peak_power_w.max(power);
                    l.available_power_w = stall * no_load / 4.0;
                }
                l.saturated_frac += f32::from(u8::from(servo.torque_within_nm(q, qd, limit).abs() >= limit - 1e-6)) / substeps as f32;
                l.beyond_line_frac += f32::from(u8::from(power > 0.0 && torque.abs() > stall * (1.0 - qd.abs() / no_load) + 1e-6)) / substeps as f32;
            }
            self.state.supply_current_a = current;
            self.world.step();
            self.state.stats.physics_steps += 1;
            // Time from the step count, not a running f32 sum, so clocks do not drift.
            self.state.time_s = self.state.stats.physics_steps as f64 / f64::from(self.config.physics.physics_hz);
            let pose = self.world.body_pose();
            self.state.mocap.observe(self.state.time_s, &pose, &mut self.state.streams.mocap);
        }
        for (l, servo) in loads.iter_mut().zip(&self.state.servos) {
            l.stall_torque_nm = servo.params.stall_torque_nm;
        }
        (self.loads, self.supply_v) = (loads, supply_v);
        self.state.stats.control_steps += 1;
        let interventions = self.supervise();

        let pose = self.world.body_pose();
        let states = self.world.joint_states();
        let calib = &self.model.config.joints;
        let positions = std::array::from_fn(|i| {
            let servo_angle = self.state.servos[i].readback(states[i].0 - self.trim_error_rad[i], &mut self.state.streams.readback);
            // The core's calibration, the one the firmware runs (robot/core).
            crate::protocol::joint(&calib[i]).normalized(servo_angle)
        });
        let imu = self.imu.as_ref().map(|imu| imu.read(self.state.time_s, &pose, self.world.body_angvel(), &mut self.state.streams.imu));
        let range = self.range.as_ref().map(|r| r.read(&pose, &mut self.state.streams.range));
        self.state.telemetry_seq += 1;
        let telemetry = Telemetry {
            seq: self.state.telemetry_seq,
            t_us: (self.state.time_s * 1e6).round() as u64,
            positions,
            current_a: current_sum.map(|c| c / substeps as f32),
            last_cmd_seq: self.state.last_cmd_seq,
            imu,
            range,
        };
        let mut mocap = Vec::new();
        self.state.mocap.deliver(self.state.time_s, &mut mocap);
        StepOutput { telemetry, mocap, interventions }
    }

    fn apply_due_commands(&mut self) {
        while self.state.pending.front().is_some_and(|c| c.apply_at_s <= self.state.time_s + 1e-9) {
            let Some(cmd) = self.state.pending.pop_front() else { break };
            for (i, servo) in self.state.servos.iter_mut().enumerate() {
                servo.set_target(crate::protocol::joint(&self.model.config.joints[i]).angle(cmd.targets[i]));
            }
            self.state.last_cmd_seq = cmd.seq;
            self.state.stats.commands_applied += 1;
        }
    }

    /// The person at the platform: puts the robot back when it has left the platform or fallen.
    fn supervise(&mut self) -> Vec<Intervention> {
        let truth = self.truth();
        let [x, y, _] = truth.position_m;
        let platform = &self.config.platform;
        let period = self.control_period_s();
        let kind = if !platform.contains(x, y) {
            Some(InterventionKind::LeftPlatform)
        } else {
            if truth.tilt_rad > platform.fall_tilt_deg.to_radians() {
                self.state.fallen_for_s += period;
            } else {
                self.state.fallen_for_s = 0.0;
            }
            if platform.stuck_enabled && self.trapped(&truth) {
                self.state.stuck_for_s += period;
            } else {
                self.state.stuck_for_s = 0.0;
            }
            if self.state.fallen_for_s >= f64::from(platform.fall_duration_s) {
                Some(InterventionKind::Fell)
            } else {
                (platform.stuck_enabled && self.state.stuck_for_s >= f64::from(platform.stuck_duration_s)).then_some(InterventionKind::Stuck)
            }
        };
        let Some(kind) = kind else { return Vec::new() };
        let (hx, hy) = (platform.size_x_m / 2.0 - platform.reset_margin_m, platform.size_y_m / 2.0 - platform.reset_margin_m);
        let [px, py] = match platform.reset {
            ResetPlacement::Center => [0.0, 0.0],
            ResetPlacement::Inside => [x.clamp(-hx, hx), y.clamp(-hy, hy)],
        };
        let yaw = match platform.reset_yaw {
            ResetYaw::Keep => truth.yaw_rad,
            ResetYaw::FaceCenter => (-py).atan2(-px),
            ResetYaw::Random => self.state.streams.platform.random_range(-std::f32::consts::PI..std::f32::consts::PI),
        };
        let placement = Placement {
            x_m: px,
            y_m: py,
            yaw_rad: yaw,
            joints_rad: std::array::from_fn(|i| self.stand_rad[i] + self.trim_error_rad[i]),
        };
        match self.model.build(&self.config.physics, &self.build, &placement) {
            Ok(world) => self.world = world,
            // The same model and parameters built at start-up; failing now is a bug, not input.
            Err(e) => panic!("rebuilding the twin after an intervention failed: {e}"),
        }
        for (servo, q) in self.state.servos.iter_mut().zip(self.stand_rad) {
            servo.rest_at(q);
        }
        self.state.fallen_for_s = 0.0;
        self.state.stuck_for_s = 0.0;
        let event = Intervention {
            seq: self.state.interventions.len() as u64 + 1,
            t_us: (self.state.time_s * 1e6).round() as u64,
            kind,
            position_m: [x, y],
            placed_at_m: [px, py],
        };
        self.state.interventions.push(event.clone());
        vec![event]
    }

    /// Tilted, sunk or with a joint forced far outside its calibrated travel (not yet fallen).
    fn trapped(&self, truth: &Truth) -> bool {
        let p = &self.config.platform;
        let excess = self.model.config.joints.iter().zip(truth.joints_rad).zip(self.trim_error_rad).any(|((calib, q), trim)| {
            let (lo, hi) = calib.angle_range();
            let q = q - trim;
            q < lo - p.stuck_joint_excess_rad || q > hi + p.stuck_joint_excess_rad
        });
        truth.tilt_rad > p.stuck_tilt_deg.to_radians() || truth.position_m[2] < p.stuck_height_frac * self.nominal_height_m || excess
    }

    /// What each servo did over the last control period (for reports and tests only).
    pub fn servo_loads(&self) -> &[ServoLoad; NUM_SERVOS] {
        &self.loads
    }

    /// The servos' supply voltage, the lowest of the last control period (the rated voltage
    /// where the envelope is rectangular: its supply is ideal), volts.
    pub fn supply_voltage_v(&self) -> f32 {
        self.supply_v
    }

    /// Simulator truth, for tests and reports only: the learner never sees this.
    pub fn truth(&self) -> Truth {
        let pose: Pose = self.world.body_pose();
        let up = pose.rotation * Vec3::Z;
        let forward = pose.rotation * Vec3::X;
        let states = self.world.joint_states();
        Truth {
            time_s: self.state.time_s,
            position_m: pose.translation.to_array(),
            quat_wxyz: quat_wxyz(pose.rotation),
            tilt_rad: up.z.clamp(-1.0, 1.0).acos(),
            yaw_rad: forward.y.atan2(forward.x),
            joints_rad: states.map(|s| s.0),
            joint_rates_rad_s: states.map(|s| s.1),
        }
    }

    /// Every link's name, position and orientation (w, x, y, z): simulator truth, for renders of
    /// the whole robot.
    pub fn link_poses(&self) -> Vec<(String, [f32; 3], [f32; 4])> {
        self.world.link_poses().into_iter().map(|(name, p)| (name, p.translation.to_array(), quat_wxyz(p.rotation))).collect()
    }

    /// The pairs of the robot's links in contact after the last physics step, with the deepest
    /// point's distance in metres (negative: penetrating). Empty with `self_collisions = false`.
    pub fn touching_links(&self) -> Vec<(String, String, f32)> {
        self.world.touching_links().into_iter().map(|(a, b, d)| (a.to_owned(), b.to_owned(), d)).collect()
    }

    /// The range sensor's noiseless distance, for tests.
    pub fn true_range_m(&self) -> Option<f32> {
        self.range.as_ref().and_then(|r| r.true_distance(&self.world.body_pose()))
    }
}

/// The twin as a link: the trainer's side of an in-process robot, in lockstep (one control
/// period per telemetry sample). The same trait is implemented over MQTT.
impl quaid_robot::Link for Twin {
    fn send(&mut self, cmd: &ServoCommand) -> Result<(), quaid_robot::LinkError> {
        self.command(cmd).map_err(|e| quaid_robot::LinkError::Refused(e.to_string()))
    }

    fn next(&mut self, _timeout: std::time::Duration) -> Result<quaid_robot::Inbound, quaid_robot::LinkError> {
        let out = self.advance();
        Ok(quaid_robot::Inbound { telemetry: out.telemetry, mocap: out.mocap, events: out.interventions })
    }

    fn body(&self) -> Option<Vec<quaid_robot::BodyMesh>> {
        Some(self.world.body_meshes())
    }

    fn snapshot(&self) -> Option<Vec<u8>> {
        Some(Twin::snapshot(self))
    }

    fn restore(&mut self, state: &[u8]) -> Result<bool, quaid_robot::LinkError> {
        Twin::restore(self, state).map_err(|e| quaid_robot::LinkError::Refused(e.to_string()))?;
        Ok(true)
    }
}
