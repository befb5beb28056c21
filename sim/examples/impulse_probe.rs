//! A probe for the twin's speed (BENCHMARKS.md): the builtin robot on rapier impulse joints
//! instead of the twin's multibody, driven by the default open-loop trot for 20 s through joint
//! motors with the servo's gains and slew — no joint friction, noise or mocap, and the armature
//! only with `ARM=1` (as isotropic link inertia) or `ARM=axis` (link inertia about the joint axis
//! only). Compare with `quaid sim --duration 20 --json` (the twin, the same trot) in the same
//! sitting.
//!
//!     HZ=200 [ARM=1|axis] cargo run --example impulse_probe -p quaid-sim
use quaid_sim::scripted::Script;
use quaid_sim::TwinConfig;
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfRobot};
use std::time::Instant;

fn main() {
    let robot = quaid_robot::RobotConfig::from_toml_str(quaid_robot::QUAID_ROBOT_CONFIG, "<quaid>").unwrap();
    let c = TwinConfig::from_toml_str("", "<x>", ".".into()).unwrap();
    let script = Script::walk(&c.gait, &robot).unwrap();
    let hz: f32 = std::env::var("HZ").ok().and_then(|s| s.parse().ok()).unwrap_or(200.0);
    let urdf = rapier3d_urdf::urdf_rs::read_from_string(quaid_robot::QUAID_URDF).unwrap();
    let options = UrdfLoaderOptions {
        collider_blueprint: ColliderBuilder::default().density(0.0).friction(0.8)
            .collision_groups(InteractionGroups::new(Group::GROUP_1, Group::GROUP_1 | Group::GROUP_2, InteractionTestMode::And)),
        rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
        ..Default::default()
    };
    let mut r = UrdfRobot::from_robot(&urdf, options, std::path::Path::new("."));
    r.append_transform(&Pose::new(Vec3::new(0.0, 0.0, 0.16), Vec3::ZERO));
    let names: Vec<String> = r.joints.iter().map(|j| urdf.joints[j.urdf_joint_index].name.clone()).collect();
    let mut w = PhysicsWorld::new();
    w.gravity = Vec3::new(0.0, 0.0, -9.81);
    w.integration_parameters.dt = 1.0 / hz;
    w.integration_parameters.num_solver_iterations = 1;
    w.integration_parameters.friction_in_bias_pass = true;
    let ground = w.insert_body(RigidBodyBuilder::fixed().translation(Vec3::new(0.0, 0.0, -0.5)));
    w.insert_collider(ColliderBuilder::cuboid(500.0, 500.0, 0.5).friction(0.8)
        .collision_groups(InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And)), Some(ground));
    let h = r.insert_using_impulse_joints(&mut w.bodies, &mut w.colliders, &mut w.impulse_joints);
    let body = h.links[0].body;
    let joints: Vec<ImpulseJointHandle> = robot.joints.iter().map(|j| {
        let k = names.iter().position(|n| n == &j.name).unwrap();
        h.joints[k].joint
    }).collect();
    if std::env::var("ARM").is_ok() {
        w.step(); // the links' mass properties from the URDF are in place after a first step
        for j in &joints {
            let b = w.impulse_joints.get(*j).unwrap().body2();
            let rb = &mut w.bodies[b];
            // The armature as extra link inertia (isotropic: an approximation of joint-space armature).
            let mp = rb.mass_properties().local_mprops;
            let mp = if std::env::var("ARM").as_deref() == Ok("axis") {
                // Only about the joint axis (in the child's frame).
                let a = w.impulse_joints.get(*j).unwrap().data.local_axis2();
                let outer = Mat3::from_cols(a * a.x, a * a.y, a * a.z);
                MassProperties::with_inertia_matrix(mp.local_com, mp.mass(), mp.reconstruct_inertia_matrix() + outer * 0.0005)
            } else {
                MassProperties::with_principal_inertia_frame(mp.local_com, mp.mass(), mp.principal_inertia() + Vec3::splat(0.0005), mp.principal_inertia_local_frame)
            };
            rb.set_additional_mass_properties(mp, true);
        }
    }
    let mut setpoint: Vec<f32> = robot.joints.iter().map(|j| j.to_angle(0.0)).collect();
    let speed = 7.48f32;
    let dt = 1.0 / hz;
    let start = *w.bodies[body].position();
    let (mut max_tilt, mut t) = (0.0f32, 0.0f32);
    let began = Instant::now();
    let steps = (20.0 * hz) as usize;
    for k in 0..steps {
        let targets = script.targets(f64::from(t));
        for (i, j) in joints.iter().enumerate() {
            let goal = robot.joints[i].to_angle(targets[i]);
            let e = goal - setpoint[i];
            let step = speed * dt;
            let rate = if e.abs() <= step { setpoint[i] = goal; 0.0 } else { setpoint[i] += step * e.signum(); speed * e.signum() };
            let jt = w.impulse_joints.get_mut(*j, true).unwrap();
            jt.data.set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
            jt.data.set_motor(JointAxis::AngX, setpoint[i], rate, 6.0, 0.08);
            jt.data.set_motor_max_force(JointAxis::AngX, 0.343);
        }
        w.step();
        t += dt;
        let p = w.bodies[body].position();
        let up = p.rotation * Vec3::Z;
        max_tilt = max_tilt.max(up.z.clamp(-1.0, 1.0).acos().to_degrees());
        if k == steps - 1 {
            let d = p.translation - start.translation;
            println!("impulse joints, {hz} Hz: {:.0} control steps/s ({:.0}x), dx {:.3} dy {:.3} z {:.3} max tilt {:.1}",
                steps as f64 / began.elapsed().as_secs_f64() / (0.05 * f64::from(hz)), steps as f64 / f64::from(hz) / began.elapsed().as_secs_f64(), d.x, d.y, p.translation.z, max_tilt);
        }
    }
}
