//! The statics of standing: each servo's torque holding the robot on four feet in its
//! calibrated pose, from the URDF's masses (`RobotModel::standing_torque_nm`, which
//! `RobotModel::standing_warning` holds against the servos' stall torque).

use quaid_robot::{NUM_SERVOS, RobotConfig};
use rapier3d_urdf::urdf_rs;

/// Each servo's static torque standing on four feet in the calibrated pose (u = 0), N·m: the
/// sagittal statics of the URDF's masses, the weight shared between the front and the rear
/// feet by where the centre of mass lies between them (left and right alike), each joint
/// carrying its foot's force less the weight of the links below it. Joints of a leg the
/// statics cannot read (no `[legs]`) count 0.
pub(super) fn standing_torques(config: &RobotConfig, urdf: &urdf_rs::Robot) -> [f32; NUM_SERVOS] {
    let mut out = [0.0f32; NUM_SERVOS];
    let Some(legs) = config.legs else { return out };
    let joint = |name: &str| urdf.joints.iter().find(|j| j.name == name);
    let link = |name: &str| urdf.links.iter().find(|l| l.name == name);
    // A link-frame point (x, z) of a link turned by `a` about +y, in its parent's frame.
    let turn = |[x, _, z]: [f64; 3], a: f64| (x * a.cos() + z * a.sin(), -x * a.sin() + z * a.cos());
    // Per leg: hip x, foot x, knee x, the thigh's and the shank's (mass, centre x).
    let mut per_leg = Vec::new();
    for pair in config.joints.chunks(2) {
        let (Some(hip), Some(knee)) = (joint(&pair[0].name), joint(&pair[1].name)) else { return out };
        let (Some(thigh), Some(shank)) = (link(&hip.child.link), link(&knee.child.link)) else { return out };
        let (h, k) = (f64::from(pair[0].to_angle(0.0)), f64::from(pair[1].to_angle(0.0)));
        let hip_x = hip.origin.xyz.0[0];
        let (knee_x, _) = turn(knee.origin.xyz.0, h);
        let (foot_x, _) = quaid_robot::gait::forward_kinematics(&legs, h, k);
        let (thigh_c, _) = turn(thigh.inertial.origin.xyz.0, h);
        let (shank_c, _) = turn(shank.inertial.origin.xyz.0, h + k);
        per_leg.push((hip_x, hip_x + foot_x, hip_x + knee_x, (thigh.inertial.mass.value, hip_x + thigh_c), (shank.inertial.mass.value, hip_x + knee_x + shank_c)));
    }
    let g = 9.81;
    // Links outside the legs (the body) at their own centre, legs' links where the pose puts them.
    let leg_links: Vec<&str> = config.joints.iter().filter_map(|j| joint(&j.name)).map(|j| j.child.link.as_str()).collect();
    let (mut mass, mut moment) = (0.0, 0.0);
    for l in urdf.links.iter().filter(|l| !leg_links.contains(&l.name.as_str())) {
        mass += l.inertial.mass.value;
        moment += l.inertial.mass.value * l.inertial.origin.xyz.0[0];
    }
    for (_, _, _, (mt, ct), (ms, cs)) in &per_leg {
        mass += mt + ms;
        moment += mt * ct + ms * cs;
    }
    let centre = moment / mass;
    let front: Vec<usize> = (0..per_leg.len()).filter(|&i| per_leg[i].1 > centre).collect();
    let (xf, xr) = {
        let mean = |idx: Vec<usize>| idx.iter().map(|&i| per_leg[i].1).sum::<f64>() / idx.len().max(1) as f64;
        (mean(front.clone()), mean((0..per_leg.len()).filter(|i| !front.contains(i)).collect()))
    };
    let n_front = front.len().max(1) as f64;
    let n_rear = (per_leg.len() - front.len()).max(1) as f64;
    for (leg, (hip_x, foot_x, knee_x, (mt, ct), (ms, cs))) in per_leg.into_iter().enumerate() {
        let share = if (xf - xr).abs() < 1e-9 { 1.0 / 4.0 } else if front.contains(&leg) { (centre - xr) / (xf - xr) / n_front } else { (xf - centre) / (xf - xr) / n_rear };
        let force = mass * g * share;
        out[2 * leg] = (force * (foot_x - hip_x) - g * (mt * (ct - hip_x) + ms * (cs - hip_x))).abs() as f32;
        out[2 * leg + 1] = (force * (foot_x - knee_x) - g * ms * (cs - knee_x)).abs() as f32;
    }
    out
}
