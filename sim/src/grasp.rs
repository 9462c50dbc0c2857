//! The grasp-stabilising constraint.
//!
//! What it is for: a grasp in this cabin comes from real finger contact with friction;
//! to keep a pinched free object from creeping in the fingers over long carries, a fixed
//! joint between the hand and the object may engage — only while both finger pads touch
//! the object and the gripper command is closing, after the squeeze has lasted
//! [`SETTLE_STEPS`] control steps — and it is removed as soon as the
//! gripper command opens or the pinch is lost. What it is not for: picking anything up
//! that the fingers do not already hold.

use rapier3d::prelude::*;

use crate::robot::ARM_DOF;
use crate::world::Cabin;

/// The constraint's state: the joint and the body it holds, if engaged.
#[derive(Debug, Default, Clone)]
pub struct GraspAssist {
    held: Option<(ImpulseJointHandle, RigidBodyHandle)>,
    pinch_steps: u32,
}

/// Control steps both pads must have squeezed the object (gripper closing) before the
/// constraint engages, so the squeeze first settles the object between the pads.
pub const SETTLE_STEPS: u32 = 3;

impl GraspAssist {
    /// The body currently held by the constraint, if any.
    pub fn held(&self) -> Option<RigidBodyHandle> {
        self.held.map(|(_, b)| b)
    }

    /// Engages or releases the constraint for this control step.
    pub fn update(&mut self, cabin: &mut Cabin, graspable: &[(RigidBodyHandle, ColliderHandle)]) {
        let closing = cabin.controller.gripper > 0.0;
        if let Some((joint, body)) = self.held {
            let still = graspable
                .iter()
                .find(|(b, _)| *b == body)
                .is_some_and(|(_, c)| cabin.pinched(*c));
            if !closing || !still {
                cabin.world.remove_impulse_joint(joint);
                self.held = None;
            }
            return;
        }
        if !closing || !cabin.params.grasp_assist {
            self.pinch_steps = 0;
            return;
        }
        let Some(&(body, _)) = graspable.iter().find(|(_, c)| cabin.pinched(*c)) else {
            self.pinch_steps = 0;
            return;
        };
        self.pinch_steps += 1;
        if self.pinch_steps < SETTLE_STEPS {
            return;
        }
        let hand = cabin.robot.links[ARM_DOF - 1];
        let rel =
            cabin.world.bodies[hand].position().inverse() * *cabin.world.bodies[body].position();
        let joint = FixedJointBuilder::new()
            .local_frame1(rel)
            .local_frame2(Pose::IDENTITY)
            .build();
        let h = cabin.world.insert_impulse_joint(hand, body, joint);
        self.held = Some((h, body));
        self.pinch_steps = 0;
    }
}
