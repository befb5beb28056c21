//! The rapier side of the twin: the robot loaded from its URDF as a reduced-coordinate
//! multibody (steadier than impulse joints for a standing servo robot), on a flat ground.

use std::path::{Path, PathBuf};

use quaid_robot::{NUM_SERVOS, RobotConfig};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot, urdf_rs};

use crate::{PhysicsConfig, SimError};

/// A parsed, checked robot description, ready to be put into a world any number of times.
#[derive(Clone, Debug)]
pub struct RobotModel {
    pub config: RobotConfig,
    /// Each servo's static torque standing in the calibrated pose, N·m ([`standing_torques`]).
    pub standing_torque_nm: [f32; NUM_SERVOS],
    urdf: urdf_rs::Robot,
    origin: String,
    mesh_dir: PathBuf,
}

/// Where and how to put the robot down.
#[derive(Clone, Debug)]
pub struct Placement {
    /// Body position (x, y) on the ground and heading (yaw about z), radians.
    pub x_m: f32,
    pub y_m: f32,
    pub yaw_rad: f32,
    /// Joint angles to assemble the robot in.
    pub joints_rad: [f32; NUM_SERVOS],
}

/// Physical knobs of one build (after domain randomization).
#[derive(Clone, Debug)]
pub struct BuildParams {
    pub ground_friction: f32,
    /// Per URDF link (in URDF order), multiplies mass and inertia.
    pub link_mass_scale: Vec<f32>,
    pub armature_kg_m2: f32,
    pub friction_nm: f32,
    /// Clamp the body at this height instead of standing it on the ground (0 = off).
    pub body_fixed_at_m: f32,
}

/// A world holding one robot.
pub struct World {
    pub physics: PhysicsWorld,
    pub body: RigidBodyHandle,
    joints: [MultibodyJointHandle; NUM_SERVOS],
    /// Every URDF link's rigid body, by link name (for renders).
    links: Vec<(String, RigidBodyHandle)>,
    /// Body height above the ground when assembled in the placement's pose with rigid joints.
    pub spawn_height_m: f32,
}

/// Gap left under the lowest point of the robot when it is put down, metres.
const DROP_CLEARANCE_M: f32 = 0.001;

impl RobotModel {
    /// Parses `urdf_text` and checks it against `config`; `origin` names the URDF in errors and
    /// `mesh_dir` is where mesh files would be looked up.
    pub fn new(mut config: RobotConfig, urdf_text: &str, origin: &str, mesh_dir: &Path) -> Result<Self, SimError> {
        let (_, urdf) = UrdfRobot::from_str(urdf_text, UrdfLoaderOptions::default(), mesh_dir)
            .map_err(|e| SimError::Urdf { origin: origin.to_string(), message: format!("{e:#}") })?;
        let mismatch = |message: String| SimError::Mismatch { origin: origin.to_string(), message };
        if !urdf.links.iter().any(|l| l.name == config.body_link) {
            return Err(mismatch(format!(
                "body link `{}` (robot configuration `body_link`) is not a link of the URDF; its links are: {}",
                config.body_link,
                urdf.links.iter().map(|l| l.name.as_str()).collect::<Vec<_>>().join(", ")
            )));
        }
        for calib in &config.joints {
            let Some(joint) = urdf.joints.iter().find(|j| j.name == calib.name) else {
                return Err(mismatch(format!(
                    "joint `{}` named in the robot configuration is not in the URDF; its joints are: {}",
                    calib.name,
                    urdf.joints.iter().map(|j| j.name.as_str()).collect::<Vec<_>>().join(", ")
                )));
            };
            if !matches!(joint.joint_type, urdf_rs::JointType::Revolute) {
                return Err(mismatch(format!("joint `{}` must be revolute to carry a servo", calib.name)));
            }
            let (lo, hi) = calib.angle_range();
            let (lower, upper) = (joint.limit.lower as f32, joint.limit.upper as f32);
            if lo < lower - 1e-4 || hi > upper + 1e-4 {
                return Err(mismatch(format!(
                    "joint `{}`: the calibrated travel [{lo:.3}, {hi:.3}] rad leaves the URDF limits [{lower:.3}, {upper:.3}] rad",
                    calib.name
                )));
            }
        }
        check_leg_order(&config, &urdf).map_err(mismatch)?;
        // Left out of the configuration, the legs are the URDF's (its first leg's; every leg
        // must then agree with it).
        if config.legs.is_none() {
            config.legs = Some(measure_leg(&urdf, &config.joints[1].name).map_err(mismatch)?);
        }
        if let Some(legs) = &config.legs {
            check_leg_lengths(&config, &urdf, legs).map_err(mismatch)?;
            check_stance(&config, legs).map_err(mismatch)?;
        }
        check_mass_budget(&config, &urdf).map_err(mismatch)?;
        let standing_torque_nm = standing_torques(&config, &urdf);
        let model = Self { config, standing_torque_nm, urdf, origin: origin.to_string(), mesh_dir: mesh_dir.to_path_buf() };
        if let Some(warning) = model.standing_warning() {
            eprintln!("warning: {warning}");
        }
        Ok(model)
    }

    /// Where standing needs more than [`crate::margin::MARGIN_LIMIT`] of a servo's stall torque:
    /// the worst joint and its figure.
    pub fn standing_warning(&self) -> Option<String> {
        let stall = self.config.servo.stall_torque_nm;
        let (i, tau) = self.standing_torque_nm.iter().copied().enumerate().max_by(|a, b| a.1.total_cmp(&b.1))?;
        (tau > crate::margin::MARGIN_LIMIT * stall).then(|| {
            format!(
                "robot `{}` standing needs {:.0} % of the stall torque at `{}` ({tau:.3} of {stall:.3} N·m, statics of the URDF's masses in the calibrated pose); a servo should stay at or below {:.0} %: lighter parts, shorter legs or stronger servos",
                self.config.name,
                100.0 * tau / stall,
                self.config.joints[i].name,
                100.0 * crate::margin::MARGIN_LIMIT
            )
        })
    }

    /// The shipped quadruped.
    pub fn builtin() -> Self {
        Self::new(RobotConfig::builtin(), quaid_robot::DEFAULT_URDF, "<builtin urdf>", Path::new("."))
            .unwrap_or_else(|e| panic!("the embedded robot is invalid: {e}"))
    }

    /// A built-in robot by name (`quaid_robot::BUILTIN_ROBOTS`).
    pub fn builtin_named(name: &str) -> Result<Self, SimError> {
        let Some((config, urdf)) = quaid_robot::builtin_robot(name) else {
            let known: Vec<&str> = quaid_robot::BUILTIN_ROBOTS.iter().map(|(n, ..)| *n).collect();
            return Err(SimError::OutOfRange { field: "robot.config".into(), value: format!("\"builtin:{name}\""), expected: format!("a built-in robot ({}) or a path", known.join(", ")) });
        };
        let config = RobotConfig::from_toml_str(config, &format!("<builtin robot {name}>"))?;
        Self::new(config, urdf, &format!("<builtin urdf {name}>"), Path::new("."))
    }

    /// Loads a robot configuration file and the URDF it names.
    pub fn load(config_path: &Path) -> Result<Self, SimError> {
        let config = RobotConfig::load(config_path)?;
        let dir = config_path.parent().unwrap_or(Path::new("."));
        let urdf_path = config.urdf_path(dir);
        let text = std::fs::read_to_string(&urdf_path)
            .map_err(|source| SimError::Io { what: "URDF", path: urdf_path.clone(), source })?;
        let mesh_dir = urdf_path.parent().unwrap_or(Path::new(".")).to_path_buf();
        Self::new(config, &text, &urdf_path.display().to_string(), &mesh_dir)
    }

    pub fn num_links(&self) -> usize {
        self.urdf.links.len()
    }

    /// Builds a fresh world with the robot put down at `placement`.
    pub fn build(&self, physics: &PhysicsConfig, params: &BuildParams, placement: &Placement) -> Result<World, SimError> {
        // Measure the assembled robot's lowest point with the body at the origin, then put it
        // down so that point sits just above the ground.
        let probe = self.assemble(physics, params, placement, 0.0)?;
        let lowest = lowest_point(&probe.physics);
        let standing = -lowest;
        let z = if params.body_fixed_at_m > 0.0 { params.body_fixed_at_m } else { standing + DROP_CLEARANCE_M };
        let mut world = self.assemble(physics, params, placement, z)?;
        world.spawn_height_m = standing;
        Ok(world)
    }

    fn assemble(&self, physics: &PhysicsConfig, params: &BuildParams, placement: &Placement, z: f32) -> Result<World, SimError> {
        let mut urdf = self.urdf.clone();
        for (link, scale) in urdf.links.iter_mut().zip(&params.link_mass_scale) {
            let s = f64::from(*scale);
            link.inertial.mass.value *= s;
            let i = &mut link.inertial.inertia;
            for v in [&mut i.ixx, &mut i.ixy, &mut i.ixz, &mut i.iyy, &mut i.iyz, &mut i.izz] {
                *v *= s;
            }
        }
        let options = UrdfLoaderOptions {
            // Mass and inertia come from the URDF's <inertial>, not from collider densities.
            // Robot parts touch the ground, and each other with `self_collisions` (rapier then
            // still skips the pairs joined by a joint).
            collider_blueprint: ColliderBuilder::default()
                .density(0.0)
                .friction(params.ground_friction)
                .collision_groups(InteractionGroups::new(
                    Group::GROUP_1,
                    if physics.self_collisions { Group::GROUP_1 | Group::GROUP_2 } else { Group::GROUP_2 },
                    InteractionTestMode::And,
                )),
            rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
            make_roots_fixed: params.body_fixed_at_m > 0.0,
            ..Default::default()
        };
        let mut robot = UrdfRobot::from_robot(&urdf, options, &self.mesh_dir);
        robot.append_transform(&Pose::new(
            Vec3::new(placement.x_m, placement.y_m, z),
            Vec3::new(0.0, 0.0, placement.yaw_rad),
        ));
        let joint_names: Vec<String> = robot.joints.iter().map(|j| urdf.joints[j.urdf_joint_index].name.clone()).collect();
        let body_index = robot
            .links
            .iter()
            .position(|l| urdf.links[l.urdf_link_index].name == self.config.body_link)
            .ok_or_else(|| SimError::Mismatch {
                origin: self.origin.clone(),
                message: format!("body link `{}` was dropped by the loader", self.config.body_link),
            })?;

        let mut w = PhysicsWorld::new();
        w.gravity = Vec3::new(0.0, 0.0, -9.81);
        w.integration_parameters.dt = physics.dt_s();
        w.integration_parameters.num_solver_iterations = physics.solver_iterations;
        // rapier's simplified friction (one constraint per manifold) and contact recycling, its
        // defaults, stay: turning either off cost speed and did not remove the standing creep
        // (README "The twin"). That creep comes from rapier leaving friction out of the biased
        // (penetration-correcting) pass of each substep, which then pushes the articulated feet
        // sideways unopposed: 26 mm in 100 s without friction in that pass, 3 mm with it.
        w.integration_parameters.contact_recycling = true;
        w.integration_parameters.friction_model = FrictionModel::Simplified;
        w.integration_parameters.friction_in_bias_pass = true;
        let ground = w.insert_body(RigidBodyBuilder::fixed().translation(Vec3::new(0.0, 0.0, -0.5)));
        w.insert_collider(
            ColliderBuilder::cuboid(500.0, 500.0, 0.5)
                .friction(params.ground_friction)
                .collision_groups(InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And)),
            Some(ground),
        );

        let link_names: Vec<String> = robot.links.iter().map(|l| urdf.links[l.urdf_link_index].name.clone()).collect();
        let handles = robot.insert_using_multibody_joints(
            &mut w.bodies,
            &mut w.colliders,
            &mut w.multibody_joints,
            if physics.self_collisions { UrdfMultibodyOptions::empty() } else { UrdfMultibodyOptions::DISABLE_SELF_CONTACTS },
        );
        let body = handles.links[body_index].body;
        let links = link_names.into_iter().zip(&handles.links).map(|(name, h)| (name, h.body)).collect();
        let mut joints = [MultibodyJointHandle::invalid(); NUM_SERVOS];
        for (slot, calib) in joints.iter_mut().zip(&self.config.joints) {
            let k = joint_names.iter().position(|n| n == &calib.name).ok_or_else(|| SimError::Mismatch {
                origin: self.origin.clone(),
                message: format!("joint `{}` was dropped by the loader", calib.name),
            })?;
            *slot = handles.joints[k].joint.ok_or_else(|| SimError::Mismatch {
                origin: self.origin.clone(),
                message: format!("joint `{}` could not be inserted as a multibody joint", calib.name),
            })?;
        }

        let mut world = World { physics: w, body, joints, links, spawn_height_m: z };
        world.configure_servos(params, &placement.joints_rad);
        Ok(world)
    }
}

impl World {
    /// Sets the joint coordinates, armature, dry friction and an initial motor holding each angle.
    fn configure_servos(&mut self, params: &BuildParams, q: &[f32; NUM_SERVOS]) {
        let dofs: Vec<usize> = self.joints.iter().map(|h| self.dof_index(*h)).collect();
        let w = &mut self.physics;
        let (mb, _) = w.multibody_joints.get_mut(self.joints[0]).expect("robot multibody exists");
        let mut displacement = vec![0.0; mb.ndofs()];
        // rapier gives every angular DoF a default viscous damping of 0.1 N·m·s/rad, the free
        // body's included. At a servo's rated 7.5 rad/s that is 0.75 N·m, twice the D85MG's
        // stall torque: the servo would crawl at less than half its speed. The servo's own
        // damping is in its position loop; nothing else damps a joint or the body in the air.
        mb.damping_mut().fill(0.0);
        for (dof, q) in dofs.iter().zip(q) {
            displacement[*dof] = *q;
            mb.armature_mut()[*dof] = params.armature_kg_m2;
            mb.frictions_mut()[*dof] = params.friction_nm;
        }
        mb.apply_displacements(&displacement);
        mb.forward_kinematics(&w.bodies, true);
        mb.update_rigid_bodies(&mut w.bodies, false);
        for (h, q) in self.joints.into_iter().zip(q) {
            self.set_motor(h, *q, 0.0, 0.0, 0.0, 0.0);
        }
    }

    fn dof_index(&self, h: MultibodyJointHandle) -> usize {
        let (mb, link_id) = self.physics.multibody_joints.get(h).expect("robot joint exists");
        mb.link(link_id).expect("link exists").assembly_id()
    }

    fn set_motor(&mut self, h: MultibodyJointHandle, pos: f32, vel: f32, k: f32, d: f32, max_torque: f32) {
        if let Some((mb, link_id)) = self.physics.multibody_joints.get_mut(h)
            && let Some(link) = mb.link_mut(link_id)
        {
            let data = &mut link.joint.data;
            data.set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
            data.set_motor(JointAxis::AngX, pos, vel, k, d);
            data.set_motor_max_force(JointAxis::AngX, max_torque);
        }
    }

    /// Drives servo `i` towards `pos` (moving at `vel`) with gains `k`, `d`, bounded by `max_torque`.
    pub fn drive(&mut self, i: usize, pos: f32, vel: f32, k: f32, d: f32, max_torque: f32) {
        self.set_motor(self.joints[i], pos, vel, k, d, max_torque);
    }

    /// Sets the viscous damping of servo `i`'s joint (a DC motor's back-EMF, τs/ω0, on top of
    /// its drive; rapier solves it implicitly), N·m·s/rad.
    pub fn set_joint_damping(&mut self, i: usize, damping: f32) {
        let dof = self.dof_index(self.joints[i]);
        if let Some((mb, _)) = self.physics.multibody_joints.get_mut(self.joints[i]) {
            mb.damping_mut()[dof] = damping;
        }
    }

    /// Joint angle and rate of each servo.
    pub fn joint_states(&self) -> [(f32, f32); NUM_SERVOS] {
        std::array::from_fn(|i| {
            let (mb, link_id) = self.physics.multibody_joints.get(self.joints[i]).expect("robot joint exists");
            let link = mb.link(link_id).expect("link exists");
            // A revolute joint's one free coordinate is its first angular one (index 3 of 6).
            (link.joint().coords()[3], mb.joint_velocity(link)[0])
        })
    }

    /// True body pose: position and rotation.
    pub fn body_pose(&self) -> Pose {
        *self.physics.bodies[self.body].position()
    }

    /// Every link's name and true pose, in URDF order.
    pub fn link_poses(&self) -> Vec<(String, Pose)> {
        self.links.iter().map(|(name, h)| (name.clone(), *self.physics.bodies[*h].position())).collect()
    }

    /// Every link's collision shapes as triangle meshes where they are now (world frame).
    pub fn body_meshes(&self) -> Vec<quaid_robot::BodyMesh> {
        self.links
            .iter()
            .map(|(name, h)| {
                let body = &self.physics.bodies[*h];
                let (mut vertices, mut triangles) = (Vec::new(), Vec::new());
                for &c in body.colliders() {
                    let collider = &self.physics.colliders[c];
                    let pose = *body.position() * *collider.position_wrt_parent().unwrap_or(&Pose::IDENTITY);
                    let (v, t) = match collider.shape().as_typed_shape() {
                        TypedShape::Cuboid(s) => s.to_trimesh(),
                        TypedShape::Capsule(s) => s.to_trimesh(12, 6),
                        TypedShape::Ball(s) => s.to_trimesh(12, 6),
                        TypedShape::Cylinder(s) => s.to_trimesh(12),
                        // Anything else: its bounding box.
                        _ => Cuboid::new(collider.shape().compute_local_aabb().half_extents()).to_trimesh(),
                    };
                    let base = vertices.len() as u32;
                    vertices.extend(v.into_iter().map(|p| pose.transform_point(p).to_array()));
                    triangles.extend(t.into_iter().map(|[a, b, c]| [a + base, b + base, c + base]));
                }
                quaid_robot::BodyMesh { link: name.clone(), vertices, triangles }
            })
            .collect()
    }

    /// The pairs of the robot's own links in contact now (always empty without `self_collisions`),
    /// with their deepest contact point's distance (negative: penetrating), metres.
    pub fn touching_links(&self) -> Vec<(&str, &str, f32)> {
        let name = |collider| {
            let parent = self.physics.colliders.get(collider)?.parent()?;
            self.links.iter().find(|(_, h)| *h == parent).map(|(n, _)| n.as_str())
        };
        self.physics
            .narrow_phase
            .contact_pairs()
            .filter(|pair| pair.has_any_active_contact())
            .filter_map(|pair| {
                let dist = pair.manifolds().iter().flat_map(|m| &m.points).map(|p| p.dist).fold(f32::INFINITY, f32::min);
                Some((name(pair.collider1)?, name(pair.collider2)?, dist))
            })
            .collect()
    }

    pub fn body_angvel(&self) -> Vec3 {
        self.physics.bodies[self.body].angvel()
    }

    pub fn step(&mut self) {
        self.physics.step();
    }
}

fn lowest_point(w: &PhysicsWorld) -> f32 {
    let mut lowest = f32::INFINITY;
    for (_, collider) in w.colliders.iter() {
        let Some(parent) = collider.parent() else { continue };
        let body = &w.bodies[parent];
        if !body.is_dynamic() {
            continue;
        }
        let pose = *body.position() * *collider.position_wrt_parent().unwrap_or(&Pose::IDENTITY);
        lowest = lowest.min(collider.shape().compute_aabb(&pose).mins.z);
    }
    lowest
}

/// Servos come in (hip, knee) pairs per leg: a hip's joint hangs from the body, its knee from
/// the hip's child. A swapped pair would drive the wrong joints (and the robot would fall).
fn check_leg_order(config: &RobotConfig, urdf: &urdf_rs::Robot) -> Result<(), String> {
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
fn check_stance(config: &RobotConfig, legs: &quaid_robot::LegGeometry) -> Result<(), String> {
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
fn check_leg_lengths(config: &RobotConfig, urdf: &urdf_rs::Robot, legs: &quaid_robot::LegGeometry) -> Result<(), String> {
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
fn measure_leg(urdf: &urdf_rs::Robot, knee: &str) -> Result<quaid_robot::LegGeometry, String> {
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
fn check_mass_budget(config: &RobotConfig, urdf: &urdf_rs::Robot) -> Result<(), String> {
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

/// Each servo's static torque standing on four feet in the calibrated pose (u = 0), N·m: the
/// sagittal statics of the URDF's masses, the weight shared between the front and the rear
/// feet by where the centre of mass lies between them (left and right alike), each joint
/// carrying its foot's force less the weight of the links below it. Joints of a leg the
/// statics cannot read (no `[legs]`) count 0.
fn standing_torques(config: &RobotConfig, urdf: &urdf_rs::Robot) -> [f32; NUM_SERVOS] {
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
