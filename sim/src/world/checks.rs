//! What `RobotModel::new` checks a URDF against its robot configuration: the servos' leg
//! order, the calibrated stance, the legs' lengths (measured from the URDF's shanks) and the
//! mass budget. Each check returns the problem in words; the caller names the file.

use quaid_robot::RobotConfig;
use rapier3d_urdf::urdf_rs;

/// Servos come in (hip, knee) pairs per leg: a hip's joint hangs from the body, its knee from
/// the hip's child. A swapped pair would drive the wrong joints (and the robot would fall).
pub(super) fn check_leg_order(config: &RobotConfig, urdf: &urdf_rs::Robot) -> Result<(), String> {
    let joint = |name: &str| urdf.joints.iter().find(|j| j.name == name);
    for (leg, pair) in config.joints.chunks(2).enumerate() {
        let (Some(hip), Some(knee)) = (joint(&pair[0].name), joint(&pair[1].name)) else { continue };
        if hip.parent.link != config.body_link {
            return Err(format!(
                "servo {} (`{}`) is a leg's first, its hip, but joint `{}` hangs from `{}`, not the body `{}`: are two entries swapped?",
                2 * leg, pair[0].name, hip.name, hip.parent.link, config.body_link
            ));
        }
        if knee.parent.link != hip.child.link {
            return Err(format!(
                "servo {} (`{}`) is the knee of hip `{}`, but joint `{}` hangs from `{}`, not `{}`: are two entries swapped?",
                2 * leg + 1, pair[1].name, pair[0].name, knee.name, knee.parent.link, hip.child.link
            ));
        }
    }
    Ok(())
}

/// The calibrated stance (u = 0) must stand: each foot below its hip, not far in front or
/// behind (a wrong neutral angle or direction would put the robot on its knees).
pub(super) fn check_stance(config: &RobotConfig, legs: &quaid_robot::LegGeometry) -> Result<(), String> {
    let reach = legs.thigh_m + legs.shank_m;
    for (leg, pair) in config.joints.chunks(2).enumerate() {
        let (x, z) = quaid_robot::gait::forward_kinematics(legs, f64::from(pair[0].to_angle(0.0)), f64::from(pair[1].to_angle(0.0)));
        if z > -0.5 * reach || x.abs() > 0.35 * reach {
            return Err(format!(
                "the calibrated stance of leg {leg} (`{}`, `{}` at u = 0: {:.3}, {:.3} rad) puts its foot at x = {x:.3} m, z = {z:.3} m from the hip: a standing foot is below it (z < {:.3}, |x| < {:.3}). Check neutral_rad and direction",
                pair[0].name, pair[1].name, pair[0].to_angle(0.0), pair[1].to_angle(0.0), -0.5 * reach, 0.35 * reach
            ));
        }
    }
    Ok(())
}

/// The configuration's `[legs]` (what the gait's inverse kinematics assumes) against every leg
/// of the URDF, within 2 mm.
pub(super) fn check_leg_lengths(config: &RobotConfig, urdf: &urdf_rs::Robot, legs: &quaid_robot::LegGeometry) -> Result<(), String> {
    const TOLERANCE_M: f64 = 0.002;
    for knee in config.joints.iter().skip(1).step_by(2) {
        let measured = measure_leg(urdf, &knee.name)?;
        for (what, urdf_m, config_m) in [("thigh", measured.thigh_m, legs.thigh_m), ("shank", measured.shank_m, legs.shank_m)] {
            if (urdf_m - config_m).abs() > TOLERANCE_M {
                return Err(format!(
                    "legs.{what}_m = {config_m} m, but the URDF's {what} at `{}` is {urdf_m:.4} m ({}; leave [legs] out to take the URDF's)",
                    knee.name,
                    if what == "thigh" { "the knee joint's offset from the hip" } else { "knee axis to the foot: the centre of the shank's lowest rounded end, a sphere or capsule, or the lowest point of a flat one" }
                ));
            }
        }
    }
    Ok(())
}

/// The leg of `knee` in the URDF: the thigh is the knee joint's offset from the hip axis, the
/// shank the knee axis's distance to the foot ([`foot_centre`]).
pub(super) fn measure_leg(urdf: &urdf_rs::Robot, knee: &str) -> Result<quaid_robot::LegGeometry, String> {
    let joint = urdf.joints.iter().find(|j| j.name == knee).ok_or_else(|| format!("knee `{knee}` is not in the URDF"))?;
    let [x, y, z] = joint.origin.xyz.0;
    let shank = urdf.links.iter().find(|l| l.name == joint.child.link).ok_or_else(|| format!("link `{}` is not in the URDF", joint.child.link))?;
    let [fx, fy, fz] = foot_centre(shank)?;
    Ok(quaid_robot::LegGeometry { thigh_m: x.hypot(y).hypot(z), shank_m: fx.hypot(fy).hypot(fz) })
}

/// Where a shank's foot is, in the shank's frame with the leg straight down: of its collision
/// shapes, the one reaching lowest; its foot is the centre of its rounded end (a sphere's centre,
/// a capsule's lower end: the gait plans that point, which keeps its height above the ground
/// whatever the shank's angle), or the lowest point of a flat end (a cylinder's rim, a box's
/// corner). Meshes are not measured.
fn foot_centre(shank: &urdf_rs::Link) -> Result<[f64; 3], String> {
    use rapier3d::na::{Rotation3, Vector3};
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for c in &shank.collision {
        let [x, y, z] = c.origin.xyz.0;
        let [r, p, w] = c.origin.rpy.0;
        let (centre, rotation) = (Vector3::new(x, y, z), Rotation3::from_euler_angles(r, p, w));
        let lower_end = |half: f64| {
            let axis = rotation * Vector3::z() * half;
            if axis.z > 0.0 { centre - axis } else { centre + axis }
        };
        let (lowest, foot) = match &c.geometry {
            urdf_rs::Geometry::Sphere { radius } => (centre.z - radius, centre),
            urdf_rs::Geometry::Capsule { radius, length } => {
                let end = lower_end(length / 2.0);
                (end.z - radius, end)
            }
            urdf_rs::Geometry::Cylinder { radius, length } => {
                let (end, axis) = (lower_end(length / 2.0), rotation * Vector3::z());
                // The rim's lowest point: down along the end face.
                let down = -Vector3::z() + axis * axis.z;
                let rim = if down.norm() > 1e-9 { end + down.normalize() * *radius } else { end };
                (rim.z, rim)
            }
            urdf_rs::Geometry::Box { size } => {
                let [sx, sy, sz] = size.0;
                let corners = (0..8).map(|i| centre + rotation * Vector3::new(sx / 2.0 * if i & 1 == 0 { 1.0 } else { -1.0 }, sy / 2.0 * if i & 2 == 0 { 1.0 } else { -1.0 }, sz / 2.0 * if i & 4 == 0 { 1.0 } else { -1.0 }));
                let corner = corners.min_by(|a, b| a.z.total_cmp(&b.z)).expect("eight corners");
                (corner.z, corner)
            }
            urdf_rs::Geometry::Mesh { filename, .. } => {
                return Err(format!("the shank `{}` collides as a mesh ({filename}), whose foot is not measured: give the robot configuration's [legs] thigh_m, shank_m", shank.name));
            }
        };
        if best.is_none_or(|(b, _)| lowest < b) {
            best = Some((lowest, foot));
        }
    }
    let (_, foot) = best.ok_or_else(|| format!("link `{}` has no collision shape (no foot)", shank.name))?;
    Ok([foot.x, foot.y, foot.z])
}

/// Where the configuration has a mass budget, every URDF link's mass must be the budget's sum
/// for it, within 3 g.
pub(super) fn check_mass_budget(config: &RobotConfig, urdf: &urdf_rs::Robot) -> Result<(), String> {
    const TOLERANCE_G: f32 = 3.0;
    if config.mass_budget.is_empty() {
        return Ok(());
    }
    let budget = config.budget_by_link();
    if let Some((link, _)) = budget.iter().find(|(l, _)| !urdf.links.iter().any(|u| &u.name == l)) {
        return Err(format!("the mass budget puts parts on link `{link}`, which is not in the URDF"));
    }
    for link in &urdf.links {
        let urdf_g = (link.inertial.mass.value * 1000.0) as f32;
        let budget_g = budget.iter().find(|(l, _)| l == &link.name).map_or(0.0, |(_, g)| *g);
        if (urdf_g - budget_g).abs() > TOLERANCE_G {
            return Err(format!(
                "link `{}` weighs {urdf_g:.1} g in the URDF but {budget_g:.1} g in the mass budget (within {TOLERANCE_G} g): change the URDF's <mass> or the budget's parts",
                link.name
            ));
        }
    }
    Ok(())
}
