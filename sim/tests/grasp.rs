//! Grasping guards: a friction grasp carries an object on its own, and the
//! grasp-stabilising constraint engages only on a real pinch with the gripper closing and
//! lets go as soon as the gripper opens.

use rapier3d::prelude::*;
use sim::Params;
use sim::grasp::{GraspAssist, SETTLE_STEPS};
use sim::world::Cabin;

/// A cabin with a 0.2 kg block (4 × 2.4 × 2.4 cm) between the open fingers.
fn block_between_fingers(params: &Params) -> (Cabin, RigidBodyHandle, ColliderHandle) {
    let mut c = Cabin::new(params, &[0.0; 7]);
    let ee = c.robot.ee_pose(&c.world);
    let (b, col) = c.add_free_cuboid(
        Pose::from_translation(ee.translation),
        Vector::new(0.02, 0.012, 0.012),
        0.2,
    );
    (c, b, col)
}

fn control_step(c: &mut Cabin) {
    for _ in 0..c.params.substeps {
        c.physics_step();
    }
}

#[test]
fn friction_grasp_carries_a_block_without_the_stabilising_constraint() {
    let params = Params {
        grasp_assist: false,
        ..Params::default()
    };
    for dir in [Vector::X, Vector::Z] {
        let (mut c, b, col) = block_between_fingers(&params);
        c.controller.gripper = 1.0;
        for _ in 0..4 {
            control_step(&mut c);
        }
        assert!(c.pinched(col), "both pads must squeeze the block");
        let b0 = c.world.bodies[b].translation();
        let h0 = c.robot.ee_pose(&c.world).translation;
        c.controller.target_pos += dir * 0.03;
        for _ in 0..6 {
            control_step(&mut c);
        }
        let moved_hand = (c.robot.ee_pose(&c.world).translation - h0).dot(dir);
        let moved_block = (c.world.bodies[b].translation() - b0).dot(dir);
        assert!(moved_hand > 0.029, "hand moved only {moved_hand} m");
        assert!(
            (moved_hand - moved_block).abs() < 0.001,
            "block slipped: hand {moved_hand} m, block {moved_block} m"
        );
    }
}

#[test]
fn stabilising_constraint_needs_a_pinch_and_releases_on_open() {
    let params = Params::default();
    let (mut c, b, col) = block_between_fingers(&params);
    let mut assist = GraspAssist::default();
    // Open gripper: never engages even though the block sits between the pads.
    c.controller.gripper = -1.0;
    for _ in 0..5 {
        assist.update(&mut c, &[(b, col)]);
        control_step(&mut c);
    }
    assert!(assist.held().is_none());
    // Closing: engages only after SETTLE_STEPS control steps of a real pinch.
    c.controller.gripper = 1.0;
    let mut engaged_at = None;
    for k in 0..10 {
        assist.update(&mut c, &[(b, col)]);
        if assist.held().is_some() && engaged_at.is_none() {
            engaged_at = Some(k);
            assert!(c.pinched(col), "engaged without a pinch");
        }
        control_step(&mut c);
    }
    let k = engaged_at.expect("constraint never engaged on a pinched block");
    assert!(k as u32 >= SETTLE_STEPS, "engaged after {k} steps");
    // Opening: released at once.
    c.controller.gripper = -1.0;
    assist.update(&mut c, &[(b, col)]);
    assert!(
        assist.held().is_none(),
        "still held after the gripper opened"
    );
    assert_eq!(c.world.impulse_joints.len(), 0);
}

#[test]
fn closing_on_nothing_holds_nothing() {
    let params = Params::default();
    let mut c = Cabin::new(&params, &[0.0; 7]);
    let far = Pose::from_translation(Vector::new(0.3, 0.3, 0.6));
    let (b, col) = c.add_free_cuboid(far, Vector::splat(0.02), 0.2);
    let mut assist = GraspAssist::default();
    c.controller.gripper = 1.0;
    for _ in 0..10 {
        assist.update(&mut c, &[(b, col)]);
        control_step(&mut c);
    }
    assert!(assist.held().is_none());
    assert!(!c.robot_touches(col));
}
