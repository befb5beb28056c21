//! A built world's robot: its servo joints driven (motor, damping, armature, friction) and its
//! state read back (joint angles and rates, link poses, collision meshes, self-contacts).

use quaid_robot::NUM_SERVOS;
use rapier3d::prelude::*;

use super::{BuildParams, World};

impl World {
    /// Sets the joint coordinates, armature, dry friction and an initial motor holding each angle.
    pub(super) fn configure_servos(&mut self, params: &BuildParams, q: &[f32; NUM_SERVOS]) {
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

    /// Every link's collision shapes as triangle meshes in the link's frame, and where it is now.
    pub fn body_meshes(&self) -> Vec<quaid_robot::BodyMesh> {
        self.links
            .iter()
            .map(|(name, h)| {
                let body = &self.physics.bodies[*h];
                let (mut vertices, mut triangles) = (Vec::new(), Vec::new());
                for &c in body.colliders() {
                    let collider = &self.physics.colliders[c];
                    let pose = *collider.position_wrt_parent().unwrap_or(&Pose::IDENTITY);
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
                let at = body.position();
                quaid_robot::BodyMesh { link: name.clone(), position_m: at.translation.to_array(), quat_wxyz: crate::mocap::quat_wxyz(at.rotation), vertices, triangles }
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
