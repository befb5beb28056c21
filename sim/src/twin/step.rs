//! One control period: commands queued with the link's latency and jitter, applied when due;
//! each servo's position loop driving its joint through the physics steps (with the supply's
//! voltage sag under the DC-motor envelope); then the telemetry and mocap frames published.

use quaid_robot::{NUM_SERVOS, ServoCommand, Telemetry};
use rand::Rng;

use super::{PendingCommand, ServoLoad, StepOutput, Twin};
use crate::SimError;

/// The supply voltage telemetry reports is read to this step, volts: the INA219's bus-voltage
/// register LSB (datasheet, TI INA219 SBOS448G, "Bus Voltage Register": 4 mV), the sensor the
/// reference firmware reads its current from.
const SUPPLY_V_LSB: f32 = 0.004;

impl Twin {
    /// The robot receives a servo command now. It takes effect after the link latency and its
    /// wait for the next PWM frame (a draw of the jitter), which telemetry reports. A command with a non-finite or out-of-range target is rejected whole,
    /// counted, and never reaches a servo.
    pub fn command(&mut self, cmd: &ServoCommand) -> Result<(), SimError> {
        if let Some((i, u)) = cmd.targets.iter().enumerate().find(|(_, u)| !(u.is_finite() && u.abs() <= 1.0)) {
            self.state.stats.commands_rejected += 1;
            return Err(SimError::BadCommand(format!(
                "target {i} ({}) is {u}; targets must be finite and within [-1, 1]",
                self.model.config.joints[i].name
            )));
        }
        let jitter_s = f64::from(self.config.servo_link.jitter_s);
        let frame_wait_s = self.frame_wait_s.unwrap_or_else(|| jitter_s * self.state.streams.command.random::<f64>());
        let due_s = self.state.time_s + self.command_latency_s + frame_wait_s;
        // PWM frames go out in order: a command never overtakes the one before it.
        let apply_at_s = due_s.max(self.state.last_scheduled_s);
        self.state.last_scheduled_s = apply_at_s;
        self.state.pending.push_back(PendingCommand { apply_at_s, seq: cmd.seq, targets: cmd.targets, frame_wait_s });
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
        let mut supply_v_sum = 0.0f32;
        for _ in 0..substeps {
            self.apply_due_commands();
            let states = self.world.joint_states();
            // The rectangular envelope's supply is ideal: always the rated voltage.
            let v = supply.as_ref().map_or(rated_v, |s| s.voltage_at(self.state.supply_current_a));
            let scale = if supply.is_some() { v / rated_v } else { 1.0 };
            supply_v = supply_v.min(v);
            supply_v_sum += v;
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
            // Clamped: the predictor's waits ([`Twin::set_frame_wait`]) may be below zero. In f32
            // µs, to the nanosecond: a replay then acts where the twin did (rounded to whole µs,
            // the fit's objective at the truth of seed 2, noise off, was 0.25 against 0.24).
            frame_wait_us: self.state.last_frame_wait_s.map(|w| (w.max(0.0) * 1e6) as f32),
            // The period's mean, like the currents.
            supply_v: Some(crate::servo::quantize(supply_v_sum / substeps as f32, SUPPLY_V_LSB)),
            imu,
            range,
        };
        let mut mocap = Vec::new();
        self.state.mocap.deliver(self.state.time_s, &mut mocap);
        StepOutput { telemetry, mocap, interventions }
    }

    fn apply_due_commands(&mut self) {
        while let Some(cmd) = self.pop_due_before(self.state.time_s) {
            for (i, servo) in self.state.servos.iter_mut().enumerate() {
                servo.set_target(crate::protocol::joint(&self.model.config.joints[i]).angle(cmd.targets[i]));
            }
        }
    }

    /// The oldest pending command if it is due by `t_s` (within 1 ns), taken off the queue and
    /// counted as applied.
    fn pop_due_before(&mut self, t_s: f64) -> Option<PendingCommand> {
        if !self.state.pending.front().is_some_and(|c| c.apply_at_s <= t_s + 1e-9) {
            return None;
        }
        let cmd = self.state.pending.pop_front()?;
        self.state.last_cmd_seq = cmd.seq;
        self.state.last_frame_wait_s = Some(cmd.frame_wait_s);
        self.state.stats.commands_applied += 1;
        Some(cmd)
    }
}
