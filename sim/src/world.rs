//! The rapier side of the twin: the robot loaded from its URDF as a reduced-coordinate
//! multibody (steadier than impulse joints for a standing servo robot), on a flat ground.
//!
//! `RobotModel` parses and checks a robot description once ([`checks`]: the URDF against its
//! configuration; [`statics`]: the servos' standing torques) and builds worlds from it; a
//! `World`'s servo joints are driven and its robot read back in [`state`].

use std::path::{Path, PathBuf};

use quaid_robot::{NUM_SERVOS, RobotConfig};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot, urdf_rs};

use crate::{PhysicsConfig, SimError};

mod checks;
mod state;
mod statics;

use checks::{check_leg_lengths, check_leg_order, check_mass_budget, check_stance, measure_leg};
use statics::standing_torques;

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

    /// The body link's mass, kg, and centre of mass in its frame, metres (the URDF's <inertial>).
    pub fn body_inertial(&self) -> (f64, [f64; 3]) {
        let link = self.body_link();
        (link.inertial.mass.value, link.inertial.origin.xyz.0)
    }

    /// The robot's mass, every link's summed (what a scale reads), kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.urdf.links.iter().map(|l| l.inertial.mass.value).sum()
    }

    /// The same robot with its body link's mass (inertia in proportion) and centre of mass
    /// replaced: what `quaid fit` fits. The mass budget is not checked again.
    pub fn with_body_inertial(&self, mass_kg: f64, com_m: [f64; 3]) -> Self {
        let mut model = self.clone();
        let i = model.urdf.links.iter().position(|l| l.name == model.config.body_link).unwrap_or(0);
        let inertial = &mut model.urdf.links[i].inertial;
        let s = mass_kg / inertial.mass.value;
        inertial.mass.value = mass_kg;
        inertial.origin.xyz.0 = com_m;
        let t = &mut inertial.inertia;
        for v in [&mut t.ixx, &mut t.ixy, &mut t.ixz, &mut t.iyy, &mut t.iyz, &mut t.izz] {
            *v *= s;
        }
        model
    }

    fn body_link(&self) -> &urdf_rs::Link {
        // `new` checked that the body link is a link of the URDF.
        self.urdf.links.iter().find(|l| l.name == self.config.body_link).unwrap_or(&self.urdf.links[0])
    }

    /// The robot's URDF as text (with any body edit), for writing a fitted robot.
    pub fn urdf_text(&self) -> Result<String, SimError> {
        urdf_rs::write_to_string(&self.urdf).map_err(|e| SimError::Urdf { origin: self.origin.clone(), message: format!("writing it back: {e}") })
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
