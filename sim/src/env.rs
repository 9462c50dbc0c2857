//! One environment: a task in a cabin, reset by seed and stepped by 7-D actions.
//!
//! What it is for: the gym-like API (`reset(seed)`, `step(&action)`) with action
//! validation (wrong length or NaN/inf is an error, out-of-range values are clipped),
//! the robot part of the observation, the reward convention (shaped below 1, exactly 1
//! while the success predicate holds) and episode limits. What it is not for: running
//! many environments (that is [`crate::vec_env`]) or storing episodes ([`crate::record`]).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::grasp::GraspAssist;
use crate::params::Params;
use crate::robot::ARM_DOF;
use crate::tasks::{self, ACTION_DIM, ROBOT_OBS, Task, TaskSpec, push_quat, push_vec};
use crate::world::Cabin;

/// An observation: a flat `f32` vector (layout in each task's docs).
pub type Obs = Vec<f32>;

/// Joint noise added to the home posture at reset, rad (uniform ±).
pub const ARM_NOISE: f32 = 0.02;

/// Extra facts about a step, for logging and plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// Control steps taken since reset.
    pub elapsed_steps: usize,
    /// The task's current stage (see the task docs).
    pub stage: u32,
    /// End-effector pose: position 3, quaternion (x, y, z, w) 4.
    pub ee_pose: [f32; 7],
    /// Main object pose: position 3, quaternion 4.
    pub object_pose: [f32; 7],
    /// Whether the grasp-stabilising constraint holds an object.
    pub grasp_assist: bool,
}

/// The result of one control step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Observation after the step.
    pub obs: Obs,
    /// Reward in [0, 1]; exactly 1 while `success`.
    pub reward: f32,
    /// Whether the success predicate holds.
    pub success: bool,
    /// The episode ended by success (only when `end_on_success` is set).
    pub terminated: bool,
    /// The episode hit `max_episode_steps`.
    pub truncated: bool,
    /// Extra facts.
    pub info: StepInfo,
}

/// Flattens a pose into position 3 + quaternion 4 (w ≥ 0).
pub fn pose_array(p: &Pose) -> [f32; 7] {
    let mut v = Vec::with_capacity(7);
    push_vec(&mut v, p.translation);
    push_quat(&mut v, p.rotation);
    v.try_into().expect("seven entries")
}

/// A single environment.
#[derive(Debug)]
pub struct Env {
    task: Box<dyn Task>,
    params: Params,
    spec: TaskSpec,
    end_on_success: bool,
    cabin: Option<Cabin>,
    grasp: GraspAssist,
    rng: ChaCha8Rng,
    steps: usize,
    seed: u64,
}

impl Env {
    /// Creates the environment for task `task` (one of [`crate::TASK_NAMES`]).
    pub fn new(task: &str, params: Params) -> Result<Self> {
        params.validate()?;
        let task = tasks::make(task)?;
        let spec = TaskSpec {
            name: task.name().to_owned(),
            obs_dim: ROBOT_OBS + task.object_obs_dim(),
            action_dim: ACTION_DIM,
            max_episode_steps: task.max_episode_steps(),
            control_dt: params.control_dt(),
        };
        Ok(Self {
            task,
            params,
            spec,
            end_on_success: false,
            cabin: None,
            grasp: GraspAssist::default(),
            rng: ChaCha8Rng::seed_from_u64(0),
            steps: 0,
            seed: 0,
        })
    }

    /// Overrides the episode length (control steps, at least 1).
    pub fn with_max_episode_steps(mut self, steps: usize) -> Self {
        self.spec.max_episode_steps = steps.max(1);
        self
    }

    /// Ends episodes (`terminated`) as soon as the task succeeds; default off.
    pub fn with_end_on_success(mut self, on: bool) -> Self {
        self.end_on_success = on;
        self
    }

    /// The task's specification.
    pub fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    /// The physics parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The cabin (world, robot) of the current episode, if reset.
    pub fn cabin(&self) -> Option<&Cabin> {
        self.cabin.as_ref()
    }

    /// End-effector and main-object poses (position 3, quaternion 4) of the current
    /// state, if reset.
    pub fn poses(&self) -> Option<([f32; 7], [f32; 7])> {
        let cabin = self.cabin.as_ref()?;
        Some((
            pose_array(&cabin.robot.ee_pose(&cabin.world)),
            pose_array(&self.task.object_pose(cabin)),
        ))
    }

    /// Starts a new episode drawn from `seed`; returns the first observation.
    pub fn reset(&mut self, seed: u64) -> Obs {
        self.seed = seed;
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        let mut q_offset = [0.0; ARM_DOF];
        for q in &mut q_offset {
            *q = self.rng.random_range(-ARM_NOISE..=ARM_NOISE);
        }
        let mut cabin = Cabin::new(&self.params, &q_offset);
        self.task.build(&mut cabin, &mut self.rng);
        self.task.update(&cabin);
        self.grasp = GraspAssist::default();
        self.steps = 0;
        let obs = self.observe(&cabin);
        self.cabin = Some(cabin);
        obs
    }

    fn observe(&self, cabin: &Cabin) -> Obs {
        let mut out = Vec::with_capacity(self.spec.obs_dim);
        let ee = cabin.robot.ee_pose(&cabin.world);
        push_vec(&mut out, ee.translation);
        push_quat(&mut out, ee.rotation);
        out.extend_from_slice(&cabin.robot.finger_positions(&cabin.world));
        self.task.observe(cabin, &mut out);
        debug_assert_eq!(out.len(), self.spec.obs_dim);
        out
    }

    /// Checks an action and clips it to [-1, 1].
    pub fn check_action(action: &[f32]) -> Result<[f32; ACTION_DIM]> {
        if action.len() != ACTION_DIM {
            return Err(SimError::ActionLength {
                expected: ACTION_DIM,
                got: action.len(),
            });
        }
        let mut a = [0.0; ACTION_DIM];
        for (i, v) in action.iter().enumerate() {
            if !v.is_finite() {
                return Err(SimError::NonFiniteAction {
                    index: i,
                    value: *v,
                });
            }
            a[i] = v.clamp(-1.0, 1.0);
        }
        Ok(a)
    }

    /// Advances one control step (`substeps` physics steps).
    pub fn step(&mut self, action: &[f32]) -> Result<Step> {
        let a = Self::check_action(action)?;
        let mut cabin = self.cabin.take().ok_or(SimError::NotReset)?;
        let ee = cabin.robot.ee_pose(&cabin.world);
        let params = cabin.params.clone();
        cabin.controller.set_action(&ee, &a, &params);
        let graspable = self.task.graspable();
        self.grasp.update(&mut cabin, &graspable);
        // Extra solver iterations only while the robot touches a graspable object: an
        // unconverged squeeze kicks the object when it is released. Rapier runs the
        // largest iteration count for the whole world, so a permanent setting would slow
        // every step.
        for (body, col) in &graspable {
            let extra = if cabin.robot_touches(*col) {
                params.free_object_iterations
            } else {
                0
            };
            cabin.world.bodies[*body].set_additional_solver_iterations(extra);
        }
        if params.disturbance > 0.0 {
            for body in self.task.free_bodies() {
                if self.rng.random::<f32>() < 0.1 {
                    let dir = tasks::random_direction(&mut self.rng);
                    cabin.world.bodies[body].apply_impulse(dir * params.disturbance, true);
                }
            }
        }
        for _ in 0..params.substeps {
            self.task.substep(&mut cabin);
            cabin.physics_step();
        }
        self.task.update(&cabin);
        self.steps += 1;
        let success = self.task.success();
        let reward = if success {
            1.0
        } else {
            self.task.shaped_reward(&cabin).clamp(0.0, 0.999)
        };
        let info = StepInfo {
            elapsed_steps: self.steps,
            stage: self.task.stage(),
            ee_pose: pose_array(&cabin.robot.ee_pose(&cabin.world)),
            object_pose: pose_array(&self.task.object_pose(&cabin)),
            grasp_assist: self.grasp.held().is_some(),
        };
        let obs = self.observe(&cabin);
        self.cabin = Some(cabin);
        Ok(Step {
            obs,
            reward,
            success,
            terminated: success && self.end_on_success,
            truncated: self.steps >= self.spec.max_episode_steps,
            info,
        })
    }
}
