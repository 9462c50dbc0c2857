//! The experts' motion layer: a short-horizon model-predictive controller of the
//! end-effector, solved as one clarabel QP every control step.
//!
//! What it is for: turning a target (goal position moving at a known velocity, an
//! orientation error, an optional approach half-space) into the 6 motion entries of the
//! policy's action, with the action limits as hard bounds. What it is not for: deciding
//! the target (that is each task's phase machine) or the gripper entry.
//!
//! Model (per axis, control step k → k+1): p_{k+1} = p_k + a_p·u_k and e_{k+1} = e_k −
//! a_r·u_k for the rotation error vector, where a_p = `track_pos`·0.05 m and a_r =
//! `track_rot`·0.5 rad are the fractions of the commanded delta the sim's resolved-rate
//! controller covers in one 50 ms step (1 − e^{−k·dt}: 0.63 for k_pos = 20, 0.53 for
//! k_rot = 15). The goal moves as r_k = g + v·k·dt (drifting targets are predicted from
//! their observed velocity).
//!
//! Cost over the horizon N: w_pos·Σ‖p_k − r_k‖² + w_rot·Σ‖e_k‖² + w_vel·Σ‖a_p·u_k/dt − v‖²
//! (velocity matching before contact) + w_u·Σ‖u_k‖² + w_du·Σ‖u_k − u_{k−1}‖² (with u_{−1}
//! the last action). Constraints: −1 ≤ u ≤ 1, and, when an approach half-space (n, c) is
//! given, n·(p_k − c_k) ≤ 0 for every predicted step, with c_k moving with the goal — the
//! gripper stays on its side of the pre-grasp plane and comes in along n.
//!
//! The QP (min ½xᵀPx + qᵀx s.t. Ax + s = b, s ≥ 0) is built once with a fixed sparsity
//! (explicit zeros kept) and updated in place every step (presolve off, as clarabel
//! requires for updates). Every status is checked: `Solved` and `AlmostSolved` (reduced
//! accuracy, counted) are used; anything else is an [`crate::ExpertError::Qp`].

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};

use crate::ExpertError;

/// Weights of the MPC cost (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcWeights {
    /// Position error, per m².
    pub pos: f64,
    /// Orientation error, per rad².
    pub rot: f64,
    /// Velocity mismatch, per (m/s)².
    pub vel: f64,
    /// Action magnitude.
    pub effort: f64,
    /// Action change between steps.
    pub smooth: f64,
}

impl Default for MpcWeights {
    fn default() -> Self {
        Self {
            pos: 400.0,
            rot: 40.0,
            vel: 0.0,
            effort: 0.02,
            smooth: 0.05,
        }
    }
}

/// Fixed parameters of the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcConfig {
    /// Horizon, control steps; default 5.
    pub horizon: usize,
    /// Control period, s; default 0.05.
    pub dt: f64,
    /// Metres per unit position action; default 0.05 (the sim's `pos_scale`).
    pub pos_scale: f64,
    /// Radians per unit rotation action; default 0.5 (the sim's `rot_scale`).
    pub rot_scale: f64,
    /// Fraction of a position delta covered per control step; default 0.63.
    pub track_pos: f64,
    /// Fraction of a rotation delta covered per control step; default 0.53.
    pub track_rot: f64,
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            horizon: 5,
            dt: 0.05,
            pos_scale: 0.05,
            rot_scale: 0.5,
            track_pos: 0.63,
            track_rot: 0.53,
        }
    }
}

/// What the end-effector should do this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcTarget {
    /// Goal position now, m.
    pub pos: [f64; 3],
    /// Goal velocity, m/s (zero for fixed goals).
    pub vel: [f64; 3],
    /// Orientation error as a world-frame rotation vector (target ∘ current⁻¹), rad.
    pub rot_err: [f64; 3],
    /// Optional approach half-space: unit normal n (pointing from the gripper toward the
    /// goal) and a point c on the plane, m; the gripper must keep n·(p − c) ≤ 0.
    pub approach: Option<([f64; 3], [f64; 3])>,
}

/// Timing and status counts of the solves so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SolveStats {
    /// Wall time of each solve (update + solve), µs.
    pub solve_us: Vec<f64>,
    /// Solves that ended `AlmostSolved` (used, reduced accuracy).
    pub almost_solved: u64,
}

/// The end-effector MPC: one clarabel solver, built once and updated every step.
pub struct EefMpc {
    cfg: MpcConfig,
    weights: MpcWeights,
    solver: DefaultSolver<f64>,
    /// Nonzero values of A in CSC order, updated in place for the approach rows.
    a_vals: Vec<f64>,
    /// Position of each approach-row entry in `a_vals`: (index, step k, var i, axis d).
    approach_slots: Vec<(usize, usize, usize, usize)>,
    prev: [f64; 6],
    /// Solve statistics.
    pub stats: SolveStats,
}

impl std::fmt::Debug for EefMpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EefMpc")
            .field("cfg", &self.cfg)
            .field("weights", &self.weights)
            .finish_non_exhaustive()
    }
}

const VARS: usize = 6;

impl EefMpc {
    /// Builds the solver for `cfg` and `weights`.
    pub fn new(cfg: MpcConfig, weights: MpcWeights) -> Result<Self, ExpertError> {
        if cfg.horizon == 0 || cfg.horizon > 50 || !cfg.dt.is_finite() || cfg.dt <= 0.0 {
            return Err(ExpertError::Config("MPC horizon must be 1..=50 and dt > 0"));
        }
        let n = cfg.horizon * VARS;
        let p = Self::p_matrix(&cfg, &weights);
        let q = vec![0.0; n];
        // A: rows 0..n are u ≤ 1, rows n..2n are −u ≤ 1, rows 2n..2n+N the approach
        // rows (all position entries of earlier steps kept, zero when unused).
        let rows = 2 * n + cfg.horizon;
        let mut colptr = vec![0usize];
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        let mut approach_slots = Vec::new();
        for col in 0..n {
            let (i, d) = (col / VARS, col % VARS);
            rowval.push(col);
            nzval.push(1.0);
            rowval.push(n + col);
            nzval.push(-1.0);
            if d < 3 {
                // Step k's position depends on u_i for i < k, i.e. rows of k = i+1..=N.
                for k in i + 1..=cfg.horizon {
                    approach_slots.push((nzval.len(), k, i, d));
                    rowval.push(2 * n + k - 1);
                    nzval.push(0.0);
                }
            }
            colptr.push(nzval.len());
        }
        let a = CscMatrix::new(rows, n, colptr, rowval, nzval.clone());
        let mut b = vec![1.0; 2 * n];
        b.extend(std::iter::repeat_n(1e3, cfg.horizon));
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(100)
            // Millimetre-level actions need far less than the default 1e-8 accuracy;
            // 1e-6 saves interior-point iterations (the solve-time floor is 200 µs).
            .tol_gap_abs(1e-6)
            .tol_gap_rel(1e-6)
            .tol_feas(1e-6)
            .tol_ktratio(1e-5)
            .build()
            .map_err(|_| ExpertError::Config("clarabel settings"))?;
        let cones = [NonnegativeConeT(rows)];
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|_| ExpertError::Config("clarabel setup"))?;
        Ok(Self {
            cfg,
            weights,
            solver,
            a_vals: nzval,
            approach_slots,
            prev: [0.0; 6],
            stats: SolveStats::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MpcConfig {
        &self.cfg
    }

    /// Forgets the previous action (call at episode start).
    pub fn reset(&mut self) {
        self.prev = [0.0; 6];
    }

    /// Dense upper-triangular P (all entries stored, so updates keep the sparsity).
    fn p_matrix(cfg: &MpcConfig, w: &MpcWeights) -> CscMatrix<f64> {
        let n = cfg.horizon * VARS;
        let h = Self::hessian(cfg, w);
        let mut colptr = vec![0usize];
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        for c in 0..n {
            for r in 0..=c {
                rowval.push(r);
                nzval.push(h[r * n + c]);
            }
            colptr.push(nzval.len());
        }
        CscMatrix::new(n, n, colptr, rowval, nzval)
    }

    /// The cost Hessian P (row-major dense), for the ½xᵀPx convention.
    fn hessian(cfg: &MpcConfig, w: &MpcWeights) -> Vec<f64> {
        let big_n = cfg.horizon;
        let n = big_n * VARS;
        let mut h = vec![0.0; n * n];
        let mut add = |coeffs: &[(usize, f64)], weight: f64| {
            for &(i, a) in coeffs {
                for &(j, b) in coeffs {
                    h[i * n + j] += 2.0 * weight * a * b;
                }
            }
        };
        let (ap, ar) = (cfg.track_pos * cfg.pos_scale, cfg.track_rot * cfg.rot_scale);
        for d in 0..VARS {
            let (gain, weight) = if d < 3 { (ap, w.pos) } else { (ar, w.rot) };
            for k in 1..=big_n {
                let coeffs: Vec<(usize, f64)> = (0..k).map(|i| (i * VARS + d, gain)).collect();
                add(&coeffs, weight);
            }
            for i in 0..big_n {
                if d < 3 {
                    add(&[(i * VARS + d, ap / cfg.dt)], w.vel);
                }
                add(&[(i * VARS + d, 1.0)], w.effort);
                if i == 0 {
                    add(&[(d, 1.0)], w.smooth);
                } else {
                    add(&[(i * VARS + d, 1.0), ((i - 1) * VARS + d, -1.0)], w.smooth);
                }
            }
        }
        h
    }

    /// Changes the cost weights (same sparsity, updated in place).
    pub fn set_weights(&mut self, weights: MpcWeights) -> Result<(), ExpertError> {
        if weights != self.weights {
            let p = Self::p_matrix(&self.cfg, &weights);
            self.solver
                .update_P(&p.nzval)
                .map_err(|_| ExpertError::Config("clarabel update_P"))?;
            self.weights = weights;
        }
        Ok(())
    }

    /// One step: the 6 motion entries of the action for end-effector position `eef`.
    pub fn solve(&mut self, eef: [f64; 3], target: &MpcTarget) -> Result<[f32; 6], ExpertError> {
        let start = Instant::now();
        let cfg = self.cfg;
        let w = self.weights;
        let big_n = cfg.horizon;
        let n = big_n * VARS;
        let (ap, ar) = (cfg.track_pos * cfg.pos_scale, cfg.track_rot * cfg.rot_scale);
        let mut q = vec![0.0; n];
        for d in 0..VARS {
            for k in 1..=big_n {
                // Residual at zero action: c = p0 − r_k (position) or e0 (rotation).
                let (c, gain, weight) = if d < 3 {
                    (
                        eef[d] - (target.pos[d] + target.vel[d] * cfg.dt * k as f64),
                        ap,
                        w.pos,
                    )
                } else {
                    (target.rot_err[d - 3], -ar, w.rot)
                };
                for i in 0..k {
                    q[i * VARS + d] += 2.0 * weight * c * gain;
                }
            }
            for i in 0..big_n {
                if d < 3 {
                    q[i * VARS + d] += 2.0 * w.vel * (-target.vel[d]) * (ap / cfg.dt);
                }
            }
            q[d] += 2.0 * w.smooth * (-self.prev[d]);
        }
        let mut b = vec![1.0; 2 * n];
        b.resize(2 * n + big_n, 1e3);
        match target.approach {
            Some((normal, point)) => {
                for &(slot, _, _, d) in &self.approach_slots {
                    self.a_vals[slot] = ap * normal[d];
                }
                for k in 1..=big_n {
                    let mut rhs = 0.0;
                    for d in 0..3 {
                        let c_k = point[d] + target.vel[d] * cfg.dt * k as f64;
                        rhs += normal[d] * (c_k - eef[d]);
                    }
                    b[2 * n + k - 1] = rhs.max(0.0);
                }
            }
            None => {
                for &(slot, ..) in &self.approach_slots {
                    self.a_vals[slot] = 0.0;
                }
            }
        }
        let err = |_| ExpertError::Config("clarabel data update");
        self.solver.update_q(&q).map_err(err)?;
        self.solver.update_b(&b).map_err(err)?;
        self.solver.update_A(&self.a_vals).map_err(err)?;
        self.solver.solve();
        let status = self.solver.solution.status;
        match status {
            SolverStatus::Solved => {}
            SolverStatus::AlmostSolved => self.stats.almost_solved += 1,
            other => return Err(ExpertError::Qp(other)),
        }
        let x = &self.solver.solution.x;
        let mut u = [0.0f32; 6];
        for d in 0..VARS {
            let v = x.get(d).copied().unwrap_or(0.0).clamp(-1.0, 1.0);
            self.prev[d] = v;
            u[d] = v as f32;
        }
        self.stats
            .solve_us
            .push(start.elapsed().as_secs_f64() * 1e6);
        Ok(u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mpc() -> EefMpc {
        EefMpc::new(MpcConfig::default(), MpcWeights::default()).expect("solver")
    }

    /// Simulates the MPC's own model for `steps` steps and returns the final position.
    fn closed_loop(m: &mut EefMpc, mut p: [f64; 3], target: MpcTarget, steps: usize) -> [f64; 3] {
        let ap = m.cfg.track_pos * m.cfg.pos_scale;
        let mut t = target;
        for _ in 0..steps {
            let u = m.solve(p, &t).expect("solved");
            for d in 0..3 {
                assert!((-1.0..=1.0).contains(&u[d]));
                p[d] += ap * f64::from(u[d]);
                t.pos[d] += t.vel[d] * m.cfg.dt;
                if let Some((_, ref mut c)) = t.approach {
                    c[d] += t.vel[d] * m.cfg.dt;
                }
            }
        }
        p
    }

    #[test]
    fn reaches_a_fixed_goal() {
        let mut m = mpc();
        let target = MpcTarget {
            pos: [0.1, -0.05, 0.02],
            vel: [0.0; 3],
            rot_err: [0.0; 3],
            approach: None,
        };
        let p = closed_loop(&mut m, [0.0; 3], target, 40);
        for d in 0..3 {
            assert!((p[d] - target.pos[d]).abs() < 1e-3, "{p:?}");
        }
    }

    #[test]
    fn far_goals_saturate_the_action_bounds() {
        let mut m = mpc();
        let u = m.solve(
            [0.0; 3],
            &MpcTarget {
                pos: [1.0, 0.0, 0.0],
                vel: [0.0; 3],
                rot_err: [0.0; 3],
                approach: None,
            },
        );
        let u = u.expect("solved");
        assert!(u[0] > 0.99 && u[1].abs() < 1e-3, "{u:?}");
    }

    #[test]
    fn tracks_a_drifting_goal_and_matches_its_velocity() {
        let mut m = mpc();
        m.set_weights(MpcWeights {
            vel: 5.0,
            ..MpcWeights::default()
        })
        .expect("weights");
        let v = [0.02, -0.01, 0.0];
        let target = MpcTarget {
            pos: [0.05, 0.0, 0.0],
            vel: v,
            rot_err: [0.0; 3],
            approach: None,
        };
        let ap = m.cfg.track_pos * m.cfg.pos_scale;
        let p = closed_loop(&mut m, [0.0; 3], target, 60);
        let goal: Vec<f64> = (0..3).map(|d| target.pos[d] + v[d] * 60.0 * 0.05).collect();
        for d in 0..3 {
            assert!((p[d] - goal[d]).abs() < 3e-3, "{p:?} vs {goal:?}");
        }
        let u = m
            .solve(
                p,
                &MpcTarget {
                    pos: [goal[0], goal[1], goal[2]],
                    ..target
                },
            )
            .expect("solved");
        for d in 0..2 {
            let speed = ap * f64::from(u[d]) / 0.05;
            assert!(
                (speed - v[d]).abs() < 5e-3,
                "eef speed {speed} vs goal {}",
                v[d]
            );
        }
    }

    #[test]
    fn approach_half_space_is_respected() {
        let mut m = mpc();
        // Goal at x = 0.1 behind a plane x ≤ 0.05: the gripper may not cross it.
        let target = MpcTarget {
            pos: [0.1, 0.0, 0.0],
            vel: [0.0; 3],
            rot_err: [0.0; 3],
            approach: Some(([1.0, 0.0, 0.0], [0.05, 0.0, 0.0])),
        };
        let p = closed_loop(&mut m, [0.0, 0.03, 0.0], target, 40);
        assert!(p[0] <= 0.05 + 1e-6 && p[0] > 0.045, "{p:?}");
        assert!(p[1].abs() < 1e-3, "lateral error removed: {p:?}");
    }

    #[test]
    fn rotation_error_is_driven_to_zero() {
        let mut m = mpc();
        let ar = m.cfg.track_rot * m.cfg.rot_scale;
        let mut e = [0.4, -0.2, 0.1];
        for _ in 0..40 {
            let u = m
                .solve(
                    [0.0; 3],
                    &MpcTarget {
                        pos: [0.0; 3],
                        vel: [0.0; 3],
                        rot_err: e,
                        approach: None,
                    },
                )
                .expect("solved");
            for d in 0..3 {
                e[d] -= ar * f64::from(u[3 + d]);
            }
        }
        assert!(e.iter().all(|v| v.abs() < 1e-3), "{e:?}");
    }
}
