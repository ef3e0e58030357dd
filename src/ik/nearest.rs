//! When no swivel keeps every servo within its limits: the nearest pose within limits.
//!
//! Sweeps of the swivel circles of ten middle angles (angles clamped into limits) give one start
//! per middle angle; from each, damped least squares over the root and middle servos, with every
//! step clamped into limits and joints held at a limit they push against, walks to a local
//! optimum of the distance, and the nearest of them is the answer.

use std::f64::consts::TAU;

use glam::{DMat3, DQuat, DVec3};

use super::angle::Turn;
use super::family::Family;
use super::limb::{CurrentAngles, LimbSolver};

/// Swivel samples of the starting sweep.
const SWEEP: usize = 24;
const MAX_ITERATIONS: usize = 60;

/// Which joint centre is placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Effector {
    End,
    Middle,
}

/// Root and middle angles within limits, and their swivel.
#[derive(Debug, Clone, Copy)]
pub(super) struct Near {
    pub root: [f64; 3],
    pub mid: f64,
    pub swivel: f64,
}

/// The servo angles within limits that bring the effector nearest `goal` (root's parent frame,
/// relative to the root). `family` is the swivel circle for the middle angle `mid`; in
/// middle-joint mode only the root moves.
pub(super) fn within_limits(
    solver: &LimbSolver,
    effector: Effector,
    goal: DVec3,
    mid: f64,
    family: &Family,
    hint: &CurrentAngles,
) -> Near {
    let n_root = solver.root_axes.count;
    let n = match effector {
        Effector::End => n_root + 1,
        Effector::Middle => n_root,
    };
    // Starts: the swivel circle for the middle angle that matches the distance, and for
    // middle angles across its range (the nearest pose within limits often bends the limb
    // otherwise); both decomposition branches of each sample, clamped, judged by where they put
    // the effector. The best start of each middle angle descends; the best result counts.
    // (A single start, the matching middle angle's, can end in a local optimum far from the
    // nearest pose.)
    let (lo_m, hi_m) = (solver.mid_lo, solver.mid_hi.min(solver.mid_lo + TAU));
    let mut mids = [mid; 1 + MID_STARTS];
    for (k, m) in mids.iter_mut().skip(1).enumerate() {
        *m = lo_m + (hi_m - lo_m) * k as f64 / (MID_STARTS - 1) as f64;
    }
    let n_mids = if effector == Effector::End { mids.len() } else { 1 };
    let mut starts = [([0.0; 4], f64::INFINITY); 1 + MID_STARTS];
    for (k, &m) in mids[..n_mids].iter().enumerate() {
        let v = match effector {
            Effector::End => solver.v(m),
            Effector::Middle => solver.d1,
        };
        let other;
        let fam = if k == 0 {
            family
        } else {
            other = solver.root_family(family.n, v);
            &other
        };
        for i in 0..SWEEP {
            let r = fam.matrix(Turn::from_angle(i as f64 * TAU / SWEEP as f64));
            for root in solver.root_axes.clamped_branches(&r, &hint.root) {
                let err = (solver.root_axes.rotation(&root) * v - goal).length();
                if err < starts[k].1 {
                    let mut x = [0.0; 4];
                    x[..n_root].copy_from_slice(&root[..n_root]);
                    x[n_root] = m;
                    starts[k] = (x, err);
                }
            }
        }
    }
    let starts = &mut starts[..n_mids];
    starts.sort_unstable_by(|a, b| a.1.total_cmp(&b.1));
    let (mut x, mut err) = starts[0];
    for &(x0, e0) in starts.iter().take(DESCENTS) {
        let (xd, ed) = descend(solver, effector, goal, n, x0, e0);
        if ed < err {
            (x, err) = (xd, ed);
        }
    }
    let mut best = Near { root: hint.root, mid, swivel: 0.0 };
    best.root[..n_root].copy_from_slice(&x[..n_root]);
    if effector == Effector::End {
        best.mid = x[n_root];
    }
    best.swivel = solver.swivel_for(&best.root, best.mid);
    best
}

/// Middle angles, evenly over the middle servo's range, whose swivel circles give starts.
const MID_STARTS: usize = 9;
/// Starts that descend: all of them (fewer can end in local optima millimetres behind a random
/// search).
const DESCENTS: usize = 1 + MID_STARTS;

/// Damped least squares from `x` (error `err`), every step clamped into limits and joints held
/// at a limit they push against, to a local optimum of the distance.
fn descend(
    solver: &LimbSolver,
    effector: Effector,
    goal: DVec3,
    n: usize,
    mut x: [f64; 4],
    mut err: f64,
) -> ([f64; 4], f64) {
    let (lo, hi) = bounds(solver);
    let damping = 1e-3 * solver.reach_max;
    // Done when a step gains less than this: far below a servo tick at the effector, and it
    // spares the creeping steps along a limit that otherwise run to the iteration cap.
    let converged = 1e-9 * solver.reach_max;
    for _ in 0..MAX_ITERATIONS {
        let (p, cols) = jacobian(solver, effector, &x);
        let e = goal - p;
        let mut frozen = [false; 4];
        let mut step = [0.0; 4];
        // Solve, then hold joints that sit on a limit and push past it, and solve again.
        for _ in 0..2 {
            let mut m = DMat3::from_diagonal(DVec3::splat(damping * damping));
            for k in 0..n {
                if !frozen[k] {
                    m += outer(cols[k]);
                }
            }
            let y = m.inverse() * e;
            let mut again = false;
            for k in 0..n {
                step[k] = if frozen[k] { 0.0 } else { cols[k].dot(y) };
                let pushes_out = (x[k] <= lo[k] && step[k] < 0.0) || (x[k] >= hi[k] && step[k] > 0.0);
                if pushes_out && !frozen[k] {
                    frozen[k] = true;
                    again = true;
                }
            }
            if !again {
                break;
            }
        }
        let mut alpha = 1.0;
        let mut improved = false;
        for _ in 0..12 {
            let mut trial = x;
            for k in 0..n {
                trial[k] = (x[k] + alpha * step[k]).clamp(lo[k], hi[k]);
            }
            let trial_err = (goal - position_at(solver, effector, &trial)).length();
            if trial_err < err {
                x = trial;
                improved = err - trial_err > converged;
                err = trial_err;
                break;
            }
            alpha *= 0.5;
        }
        if !improved {
            break;
        }
    }
    (x, err)
}

fn bounds(solver: &LimbSolver) -> ([f64; 4], [f64; 4]) {
    let mut lo = [0.0; 4];
    let mut hi = [0.0; 4];
    let r = &solver.root_axes;
    lo[..r.count].copy_from_slice(&r.lo[..r.count]);
    hi[..r.count].copy_from_slice(&r.hi[..r.count]);
    lo[r.count] = solver.mid_lo;
    hi[r.count] = solver.mid_hi;
    (lo, hi)
}

fn outer(c: DVec3) -> DMat3 {
    DMat3::from_cols(c * c.x, c * c.y, c * c.z)
}

fn position(solver: &LimbSolver, effector: Effector, root: &[f64; 3], mid: f64) -> DVec3 {
    let q = solver.root_axes.rotation(root);
    match effector {
        Effector::End => q * solver.v(mid),
        Effector::Middle => q * solver.d1,
    }
}

/// The effector position for root and middle angles `x`.
fn position_at(solver: &LimbSolver, effector: Effector, x: &[f64; 4]) -> DVec3 {
    let n = solver.root_axes.count;
    let root = [x[0], x[1], if n == 3 { x[2] } else { 0.0 }];
    position(solver, effector, &root, x[n])
}

/// The effector position and the columns `ωₖ × (p − oₖ)` for the root servos and the middle one.
fn jacobian(solver: &LimbSolver, effector: Effector, x: &[f64; 4]) -> (DVec3, [DVec3; 4]) {
    let r = &solver.root_axes;
    let mut q = DQuat::IDENTITY;
    let mut axes = [DVec3::ZERO; 4];
    for k in 0..r.count {
        axes[k] = q * r.axes[k];
        q *= DQuat::from_axis_angle(r.axes[k], x[k]);
    }
    let elbow = q * solver.d1;
    let p = match effector {
        Effector::End => elbow + q * (DQuat::from_axis_angle(solver.mid_axis, x[r.count]) * solver.d2),
        Effector::Middle => elbow,
    };
    let mut cols = [DVec3::ZERO; 4];
    for k in 0..r.count {
        cols[k] = axes[k].cross(p);
    }
    cols[r.count] = (q * solver.mid_axis).cross(p - elbow);
    (p, cols)
}
