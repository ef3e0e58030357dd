//! Servo limits as intervals of the swivel angle (Tolani, Goswami & Badler 2000, §3.4–3.5).
//!
//! The rotations IK leaves free form a one-parameter family `q(φ) = a·R(n, φ)·b`. Any element
//! `p·q(φ)·q'` of such a rotation is a sinusoid `c + α cos φ + β sin φ`, and every Davenport angle
//! of a joint (consecutive axes perpendicular) reaches a value `L` only where one such sinusoid
//! takes a fixed value:
//!
//! - θ₁ = L ⇒ `(R(a₁, L)·a₂) · q(φ)·a₃ = 0` (since `R₂·a₃ ⟂ a₂`);
//! - θ₂ = L ⇒ `a₁ · q(φ)·a₃ = (a₁·a₃) cos L + (a₁·(a₂×a₃)) sin L`;
//! - θ₃ = L ⇒ `a₁ · q(φ)·(R(a₃, −L)·a₂) = 0`;
//! - a single axis: the twist `θ = 2 atan2(q⃗·a, q_w)` is `L` where a sinusoid in φ/2 vanishes.
//!
//! Each gives at most two φ (a superset of the true boundaries: the other Euler branch's
//! crossings come too). They cut the circle into arcs on which feasibility cannot change, so
//! testing an arc's midpoint decides the whole arc — the equivalent of IKAN's analytic intervals,
//! with the branch bookkeeping left to the midpoint test. Arcs are tested nearest the wanted φ
//! first, and the first feasible one gives the answer.
//!
//! The hot path carries φ as a unit vector ([`Turn`]) and tests limits without trigonometry:
//! for orthogonal axes (every shipped puppet) a rotation's Tait–Bryan angles come as vectors
//! `(cos θ, sin θ)·r` straight from the rotation matrix, and a limit is an arc they must lie in.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use glam::{DMat3, DQuat, DVec3};

use super::basis::BasisFamily;
use crate::puppet::Puppet;
use crate::puppet::decompose::{decompose, rotation_angle, twist_angle, wrap};
use crate::skeleton::Joint;
use crate::trig::{angle_of_unit, atan2, atan2x2};

/// Angles this far outside a limit count as on it (boundary roots are exact to ~1e-12).
pub const LIMIT_TOLERANCE_RAD: f64 = 1e-9;

/// Below this `cos θ₂` a three-axis joint is in gimbal lock.
const GIMBAL_COS: f64 = 1e-7;

/// An angle carried as its unit vector `(cos φ, sin φ)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Turn {
    pub c: f64,
    pub s: f64,
}

impl Turn {
    pub const ZERO: Turn = Turn { c: 1.0, s: 0.0 };

    #[must_use]
    pub fn from_angle(phi: f64) -> Turn {
        let (s, c) = phi.sin_cos();
        Turn { c, s }
    }

    /// The angle, in (−π, π].
    #[must_use]
    pub fn angle(self) -> f64 {
        atan2(self.s, self.c)
    }

    /// The unit vector of `(c, s)`, or [`Turn::ZERO`] when it has no direction.
    #[must_use]
    pub fn normalized(c: f64, s: f64) -> Turn {
        let r = (c * c + s * s).sqrt();
        if r > 1e-300 {
            let inv = 1.0 / r;
            Turn { c: c * inv, s: s * inv }
        } else {
            Turn::ZERO
        }
    }

    /// The cosine of the angle between: 1 when equal, −1 when opposite.
    #[must_use]
    pub fn closeness(self, o: Turn) -> f64 {
        self.c * o.c + self.s * o.s
    }

    #[must_use]
    pub fn plus(self, o: Turn) -> Turn {
        Turn { c: self.c * o.c - self.s * o.s, s: self.s * o.c + self.c * o.s }
    }

    #[must_use]
    pub fn minus(self, o: Turn) -> Turn {
        Turn { c: self.c * o.c + self.s * o.s, s: self.s * o.c - self.c * o.s }
    }

    /// Turned by a small angle `eps` (radians).
    fn nudged(self, eps: f64) -> Turn {
        Turn::normalized(self.c - self.s * eps, self.s + self.c * eps)
    }

    /// A number in [0, 4) increasing with the angle over [0, 2π) (the "diamond angle").
    fn pseudo_angle(self) -> f64 {
        let (x, y) = (self.c, self.s);
        if y >= 0.0 {
            if x >= 0.0 { y / (x + y) } else { 1.0 - x / (-x + y) }
        } else if x < 0.0 {
            2.0 - y / (-x - y)
        } else {
            3.0 + x / (x - y)
        }
    }
}

/// The entries `Mᵣ꜀` of a rotation matrix that its Tait–Bryan angles need (row r, column c),
/// in a joint's servo basis ([`JointAxes::basis`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entries {
    pub m00: f64,
    pub m01: f64,
    pub m02: f64,
    /// Only read in gimbal lock.
    pub m10: f64,
    pub m11: f64,
    pub m12: f64,
    pub m22: f64,
    /// `√(M₁₂² + M₂₂²)`, |cos θ₂|: the limits test and the angles both need it.
    pub cb: f64,
}

impl Entries {
    /// From the entries `[M₀₀, M₀₁, M₀₂, M₁₀, M₁₁, M₁₂, M₂₂]`.
    #[must_use]
    pub fn new([m00, m01, m02, m10, m11, m12, m22]: [f64; 7]) -> Entries {
        Entries { m00, m01, m02, m10, m11, m12, m22, cb: (m12 * m12 + m22 * m22).sqrt() }
    }

    #[must_use]
    pub fn of(m: &DMat3) -> Entries {
        let (x, y, z) = (m.x_axis, m.y_axis, m.z_axis);
        Entries::new([x.x, y.x, z.x, x.y, y.y, z.y, z.z])
    }
}

/// `c + a·cos φ + b·sin φ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sinusoid {
    pub c: f64,
    pub a: f64,
    pub b: f64,
}

impl Sinusoid {
    #[must_use]
    pub fn at(&self, phi: f64) -> f64 {
        self.c + self.a * phi.cos() + self.b * phi.sin()
    }

    /// The amplitude `√(a² + b²)`.
    #[must_use]
    pub fn amplitude(&self) -> f64 {
        (self.a * self.a + self.b * self.b).sqrt()
    }

    /// The φ where the value is `k`, written to `out`; returns how many (0–2).
    pub fn solve(&self, k: f64, out: &mut [Turn; 2]) -> usize {
        let m2 = self.a * self.a + self.b * self.b;
        if m2 < 1e-28 {
            return 0;
        }
        let r = k - self.c;
        let disc = m2 - r * r;
        if disc < -1e-12 * m2 {
            return 0;
        }
        // (cos φ, sin φ) = (a·r ∓ b·q, b·r ± a·q) / m² with q = √(m² − r²): both have length
        // m²·√(r² + q²)/m = m² exactly when |r| ≤ m, so one reciprocal serves.
        if disc <= 0.0 {
            out[0] = Turn::normalized(self.a * r, self.b * r);
            return 1;
        }
        let q = disc.sqrt();
        let inv = 1.0 / m2;
        out[0] = Turn { c: (self.a * r - self.b * q) * inv, s: (self.b * r + self.a * q) * inv };
        out[1] = Turn { c: (self.a * r + self.b * q) * inv, s: (self.b * r - self.a * q) * inv };
        2
    }

    /// The φ of the maximum and of the minimum.
    #[must_use]
    pub fn extrema(&self) -> [Turn; 2] {
        let t = Turn::normalized(self.a, self.b);
        [t, Turn { c: -t.c, s: -t.s }]
    }
}

/// The rotations `a · R(n, φ) · b`, φ free (as matrices).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Family {
    pub a: DMat3,
    /// Unit axis.
    pub n: DVec3,
    pub b: DMat3,
    /// `a` is the identity (the root's families), saving a product.
    a_is_identity: bool,
}

impl Family {
    #[must_use]
    pub fn new(a: DMat3, n: DVec3, b: DMat3) -> Family {
        Family { a, n, b, a_is_identity: a == DMat3::IDENTITY }
    }

    #[must_use]
    pub fn from_quats(a: DQuat, n: DVec3, b: DQuat) -> Family {
        Family::new(DMat3::from_quat(a), n, DMat3::from_quat(b))
    }

    /// The rotation at angle `phi`, as a quaternion.
    #[must_use]
    pub fn at(&self, phi: f64) -> DQuat {
        DQuat::from_mat3(&self.matrix(Turn::from_angle(phi))).normalize()
    }

    /// The rotation matrix at `t`, without trigonometry.
    #[must_use]
    pub fn matrix(&self, t: Turn) -> DMat3 {
        let r = rodrigues(self.n, t) * self.b;
        if self.a_is_identity { r } else { self.a * r }
    }

    /// `p · q(φ)·q` as a sinusoid in φ.
    #[must_use]
    pub fn bilinear(&self, p: DVec3, q: DVec3) -> Sinusoid {
        let p = self.a.transpose() * p;
        let q = self.b * q;
        let pn = p.dot(self.n);
        let qn = q.dot(self.n);
        Sinusoid { c: pn * qn, a: p.dot(q) - pn * qn, b: p.dot(self.n.cross(q)) }
    }

    /// The φ where the twist of `q(φ)` about `axis` is `angle`.
    fn twist_root(&self, axis: DVec3, angle: f64) -> Turn {
        // q(φ) = cos(φ/2)·Q₀ + sin(φ/2)·Q₁; the twist is `angle` where
        // (Q⃗·axis)·cos(angle/2) − Q_w·sin(angle/2) vanishes: φ/2 along (f₁, −f₀), φ its double.
        let (a, b) = (DQuat::from_mat3(&self.a), DQuat::from_mat3(&self.b));
        let q0 = a * b;
        let q1 = a * DQuat::from_xyzw(self.n.x, self.n.y, self.n.z, 0.0) * b;
        let (s, c) = (0.5 * angle).sin_cos();
        let f = |q: DQuat| q.xyz().dot(axis) * c - q.w * s;
        let half = Turn::normalized(f(q1), -f(q0));
        Turn { c: half.c * half.c - half.s * half.s, s: 2.0 * half.c * half.s }
    }
}

/// `R(n, φ)` for unit `n` from `(cos φ, sin φ)`.
#[must_use]
pub fn rodrigues(n: DVec3, t: Turn) -> DMat3 {
    let k = 1.0 - t.c;
    let (x, y, z) = (n.x, n.y, n.z);
    DMat3::from_cols(
        DVec3::new(t.c + k * x * x, k * x * y + t.s * z, k * x * z - t.s * y),
        DVec3::new(k * x * y - t.s * z, t.c + k * y * y, k * y * z + t.s * x),
        DVec3::new(k * x * z + t.s * y, k * y * z - t.s * x, t.c + k * z * z),
    )
}

/// Shifts `theta` by whole turns into `[lo, hi]`, accepting [`LIMIT_TOLERANCE_RAD`] outside and
/// clamping that part; `None` when no turn of it fits.
#[must_use]
pub fn fit(theta: f64, lo: f64, hi: f64) -> Option<f64> {
    let t = into_turn_from(theta, lo); // lo <= t < lo + 2π (to rounding)
    if t <= hi + LIMIT_TOLERANCE_RAD {
        return Some(t.clamp(lo, hi));
    }
    let below = t - TAU;
    (below >= lo - LIMIT_TOLERANCE_RAD).then_some(below.max(lo))
}

/// The turn of `theta` nearest `[lo, hi]`, clamped into it.
#[must_use]
pub fn clamp_wrapped(theta: f64, lo: f64, hi: f64) -> f64 {
    if let Some(t) = fit(theta, lo, hi) {
        return t;
    }
    let t = into_turn_from(theta, lo); // hi < t < lo + 2π
    if t - hi <= lo + TAU - t { hi } else { lo }
}

/// A servo's limits as an arc of the circle, for trig-free tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Arc {
    mid: Turn,
    /// Cosine of half the arc plus the tolerance.
    cos_half: f64,
    full: bool,
    lo: f64,
    hi: f64,
    /// The middle of the limits, radians.
    mid_rad: f64,
    /// Whether [`Arc::angle`] may take the turn nearest the middle in one step: a partial arc
    /// whose middle is within π of zero.
    near_zero: bool,
}

impl Arc {
    pub(super) fn new(lo: f64, hi: f64) -> Arc {
        let half = 0.5 * (hi - lo);
        let mid_rad = 0.5 * (lo + hi);
        let full = hi - lo >= TAU;
        Arc {
            mid: Turn::from_angle(mid_rad),
            cos_half: (half + LIMIT_TOLERANCE_RAD).min(PI).cos(),
            full,
            lo,
            hi,
            mid_rad,
            near_zero: !full && mid_rad.abs() <= PI,
        }
    }

    /// Whether the direction of `(x, y)`, a vector of length `r`, lies in the arc.
    pub(super) fn contains(&self, x: f64, y: f64, r: f64) -> bool {
        self.full || x * self.mid.c + y * self.mid.s >= self.cos_half * r
    }

    /// The turn of `theta` in the limits, for an angle within 2π of zero whose direction
    /// [`Arc::contains`] (the tolerance's part clamped): [`fit`] without its search, since of a
    /// partial arc only the turn nearest the middle can fit. Else the nearest turn, clamped.
    #[inline]
    pub(super) fn angle(&self, theta: f64) -> f64 {
        if !self.near_zero {
            return clamp_wrapped(theta, self.lo, self.hi);
        }
        let d = theta - self.mid_rad;
        let t = if d < -PI {
            theta + TAU
        } else if d >= PI {
            theta - TAU
        } else {
            theta
        };
        // Comparisons, not f64::clamp and its assertion: the config has checked lo ≤ hi.
        let t = if t < self.lo { self.lo } else { t };
        if t > self.hi { self.hi } else { t }
    }
}

/// A joint's servos: up to three axes (consecutive ones perpendicular), proximal-first, with
/// their limits. Two axes are completed by `a₁ × a₂` for the decomposition, whose third angle is
/// what they cannot make.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointAxes {
    pub count: usize,
    /// Indices into `config.servos`.
    pub servo: [usize; 3],
    pub axes: [DVec3; 3],
    /// Angle of the third axis from the first, in the plane of `a₁` and `a₁ × a₂`.
    lambda: f64,
    pub lo: [f64; 3],
    pub hi: [f64; 3],
    /// `a₃ = ±a₁ × a₂`: the angles are Tait–Bryan angles in the basis `basis`.
    ortho: bool,
    /// The second Tait–Bryan branch (θ₂ → π − θ₂) can fit θ₂'s limits: not when they lie
    /// within ±90° (every shipped hip), so that branch is never tried there.
    branch_b: bool,
    basis: DMat3,
    /// The sign in `a₃ = s₃·(a₁ × a₂)`.
    s3: f64,
    arcs: [Arc; 3],
    /// Per servo and limit, the equation `p · q(φ)·q = k` where its angle reaches the limit.
    crossings: [[Crossing; 2]; 3],
    /// Per servo, its limits as turns.
    limit_turns: [[Turn; 2]; 3],
}

/// `p · R·q = k`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Crossing {
    p: DVec3,
    q: DVec3,
    k: f64,
}

impl JointAxes {
    #[must_use]
    pub fn new(config: &Puppet, joint: Joint) -> JointAxes {
        let idx = config.joint_servos[joint.index()].as_slice();
        let mut axes = [DVec3::X, DVec3::Y, DVec3::Z];
        let mut servo = [0; 3];
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        for (k, &i) in idx.iter().enumerate() {
            let s = &config.servos[i];
            servo[k] = i;
            axes[k] = s.axis;
            lo[k] = s.min_rad;
            hi[k] = s.max_rad;
        }
        JointAxes::from_axes(idx.len(), servo, axes, lo, hi)
    }

    /// From axes (the first `count` used) and limits.
    #[must_use]
    pub fn from_axes(
        count: usize,
        servo: [usize; 3],
        mut axes: [DVec3; 3],
        lo: [f64; 3],
        hi: [f64; 3],
    ) -> JointAxes {
        if count == 2 {
            axes[2] = axes[0].cross(axes[1]).normalize();
        }
        let e3 = axes[0].cross(axes[1]);
        let lambda = if count >= 2 { axes[2].dot(e3).atan2(axes[2].dot(axes[0])) } else { FRAC_PI_2 };
        let ortho = count == 2 || (count == 3 && axes[0].dot(axes[2]).abs() < 1e-12);
        let [a1, a2, a3] = axes;
        let crossing = |k: usize, limit: f64| match k {
            0 => Crossing { p: DQuat::from_axis_angle(a1, limit) * a2, q: a3, k: 0.0 },
            1 => Crossing { p: a1, q: a3, k: a1.dot(a3) * limit.cos() + a1.dot(a2.cross(a3)) * limit.sin() },
            _ => Crossing { p: a1, q: DQuat::from_axis_angle(a3, -limit) * a2, k: 0.0 },
        };
        JointAxes {
            count,
            servo,
            axes,
            lambda,
            lo,
            hi,
            crossings: [0, 1, 2].map(|k| [crossing(k, lo[k]), crossing(k, hi[k])]),
            limit_turns: [0, 1, 2].map(|k| [Turn::from_angle(lo[k]), Turn::from_angle(hi[k])]),
            ortho,
            branch_b: count < 2
                || !ortho
                || lo[1] <= -FRAC_PI_2 + LIMIT_TOLERANCE_RAD
                || hi[1] >= FRAC_PI_2 - LIMIT_TOLERANCE_RAD,
            basis: DMat3::from_cols(axes[0], axes[1], e3),
            s3: if axes[2].dot(e3) < 0.0 { -1.0 } else { 1.0 },
            arcs: [0, 1, 2].map(|k| if k < count { Arc::new(lo[k], hi[k]) } else { Arc::new(-PI, PI) }),
        }
    }

    /// The rotation the servos make at `angles` (the first `count` are used).
    #[must_use]
    pub fn rotation(&self, angles: &[f64; 3]) -> DQuat {
        (0..self.count).fold(DQuat::IDENTITY, |q, k| q * DQuat::from_axis_angle(self.axes[k], angles[k]))
    }

    /// The servo angles making the rotation `m` within the limits, of the decomposition branch
    /// nearest `hint`, written to `out`; `false` (and `out` untouched) when no branch fits.
    /// Two servos make the branch whose missing third angle is the smaller.
    pub fn fit_matrix(&self, m: &DMat3, hint: &[f64; 3], out: &mut [f64; 3]) -> bool {
        match self.count {
            0 => true,
            1 => match fit(twist_angle(DQuat::from_mat3(m), self.axes[0]), self.lo[0], self.hi[0]) {
                Some(t) => {
                    out[0] = t;
                    true
                }
                None => false,
            },
            _ if self.ortho => self.fit_entries(&self.entries(m), hint, out),
            _ => {
                let q = DQuat::from_mat3(m);
                let h = [hint[0], hint[1], if self.count == 3 { hint[2] } else { 0.0 }];
                let mut a = [0.0; 3];
                decompose(q, &self.axes, &h, &mut a);
                let b = [a[0] + PI, 2.0 * self.lambda - a[1], a[2] + PI];
                let two = self.count == 2;
                let branches = [
                    (!two || wrap(a[2]).abs() <= FRAC_PI_2 + 1e-12, a),
                    (!two || wrap(b[2]).abs() <= FRAC_PI_2 + 1e-12, b),
                ];
                self.pick(&branches, hint, out)
            }
        }
    }

    /// The entries of `m` (parent frame) the Tait–Bryan angles need, in the servo basis.
    /// Orthogonal axes only.
    fn entries(&self, m: &DMat3) -> Entries {
        Entries::of(&(self.basis.transpose() * *m * self.basis))
    }

    /// Whether the angle of the turn `t` is within servo `k`'s limits: a test without
    /// trigonometry.
    #[must_use]
    pub fn within(&self, k: usize, t: Turn) -> bool {
        self.arcs[k].contains(t.c, t.s, 1.0)
    }

    /// [`JointAxes::within`] for the direction of `(x, y)`, a vector of length `r`.
    #[must_use]
    pub fn within_direction(&self, k: usize, x: f64, y: f64, r: f64) -> bool {
        self.arcs[k].contains(x, y, r)
    }

    /// Servo `k`'s angle for `theta` (within 2π of zero) whose direction
    /// [`JointAxes::within_direction`] found within its limits: see [`Arc::angle`].
    #[must_use]
    #[inline]
    pub(super) fn angle_within(&self, k: usize, theta: f64) -> f64 {
        self.arcs[k].angle(theta)
    }

    /// The basis `(a₁, a₂, a₁ × a₂)` in which orthogonal axes' angles are Tait–Bryan angles, as
    /// the columns of a rotation; `None` for fewer than two or non-orthogonal axes.
    #[must_use]
    pub fn basis(&self) -> Option<DMat3> {
        (self.count >= 2 && self.ortho).then_some(self.basis)
    }

    /// [`JointAxes::fit_matrix`] for orthogonal axes, from the rotation's entries in the servo
    /// basis ([`JointAxes::basis`]).
    pub fn fit_entries(&self, e: &Entries, hint: &[f64; 3], out: &mut [f64; 3]) -> bool {
        self.fit_branches(e, [true; 2], hint, out)
    }

    /// [`JointAxes::fit_entries`] trying only the branches marked in `tried` (e.g. those
    /// [`JointAxes::branches_within`] found within the limits).
    pub fn fit_branches(&self, e: &Entries, tried: [bool; 2], hint: &[f64; 3], out: &mut [f64; 3]) -> bool {
        let ([a, b], locked) = self.ortho_branches(e, hint);
        // Gimbal lock: `branches_within` reports any fit as A.
        let tried = if locked { [true; 2] } else { tried };
        // For two servos the branch must leave the smaller third angle: cos θ₃ ≥ 0, i.e.
        // M₀₀ ≥ 0 on branch A.
        let a_ok = tried[0] && (self.count == 3 || e.m00 >= 0.0 || locked);
        let b_ok = tried[1] && self.branch_b && (self.count == 3 || e.m00 <= 0.0 || locked);
        self.pick(&[(a_ok, a), (b_ok, b)], hint, out)
    }

    /// Both Tait–Bryan branches for orthogonal axes — A, and B = (θ₁ + π, π − θ₂, θ₃ + π) —
    /// from the rotation's entries in the servo basis; and whether it is in gimbal lock.
    fn ortho_branches(&self, e: &Entries, hint: &[f64; 3]) -> ([[f64; 3]; 2], bool) {
        let Entries { m00, m01, m02, m10, m11, m12, m22, cb } = *e;
        // (cb, M₀₂) is the third column's unit vector turned into a plane: its angle needs no
        // division (cb itself came from a square root).
        let b = angle_of_unit(cb, m02);
        let locked = cb <= GIMBAL_COS;
        let (a, c) = if !locked && self.count == 3 {
            let [a, c] = atan2x2([-m12, -m01], [m22, m00]);
            (a, c)
        } else if !locked {
            (atan2(-m12, m22), 0.0)
        } else {
            // Gimbal lock: θ₁ and θ₃ turn about one axis; θ₁ keeps its hint.
            let a = hint[0];
            (a, m10.atan2(m11) - m02.signum() * a)
        };
        ([[a, b, self.s3 * c], [a + PI, PI - b, self.s3 * (c + PI)]], locked)
    }

    /// Both decomposition branches of `m`, each clamped into the limits (the first `count`
    /// angles are meaningful): candidates for the nearest pose within limits.
    #[must_use]
    pub fn clamped_branches(&self, m: &DMat3, hint: &[f64; 3]) -> [[f64; 3]; 2] {
        let mut raw = match self.count {
            0 => [[0.0; 3]; 2],
            1 => [[twist_angle(DQuat::from_mat3(m), self.axes[0]), 0.0, 0.0]; 2],
            _ if self.ortho => self.ortho_branches(&self.entries(m), hint).0,
            _ => self.branches(DQuat::from_mat3(m), hint),
        };
        for b in &mut raw {
            for (k, x) in b.iter_mut().enumerate().take(self.count) {
                *x = clamp_wrapped(*x, self.lo[k], self.hi[k]);
            }
        }
        raw
    }

    /// Of the branches marked true, the one within limits nearest `hint` (shifted into the
    /// limits by whole turns), into `out`; `false` when none is within them.
    #[inline]
    fn pick(&self, branches: &[(bool, [f64; 3]); 2], hint: &[f64; 3], out: &mut [f64; 3]) -> bool {
        let fitted = |b: &[f64; 3]| -> Option<[f64; 3]> {
            let mut f = [0.0; 3];
            for k in 0..self.count {
                f[k] = fit(b[k], self.lo[k], self.hi[k])?;
            }
            Some(f)
        };
        let [(a_ok, a), (b_ok, b)] = branches;
        let chosen = match (*a_ok, *b_ok) {
            (true, false) => fitted(a),
            (false, true) => fitted(b),
            (false, false) => None,
            (true, true) => match (fitted(a), fitted(b)) {
                (Some(fa), Some(fb)) => {
                    let nearer_b = hint_cost(&fb, hint, self.count) < hint_cost(&fa, hint, self.count);
                    Some(if nearer_b { fb } else { fa })
                }
                (fa, fb) => fa.or(fb),
            },
        };
        chosen.map(|f| *out = f).is_some()
    }

    /// Whether some branch of `m`'s decomposition fits the limits; trigonometry-free for
    /// orthogonal axes.
    #[must_use]
    pub fn fits(&self, m: &DMat3) -> bool {
        if self.count < 2 || !self.ortho {
            let mut out = [0.0; 3];
            return self.fit_matrix(m, &[0.0; 3], &mut out);
        }
        self.fits_entries(&self.entries(m))
    }

    /// [`JointAxes::fits`] from the rotation's entries in the servo basis (orthogonal axes).
    #[must_use]
    pub fn fits_entries(&self, e: &Entries) -> bool {
        let [a, b] = self.branches_within(e);
        a || b
    }

    /// Which Tait–Bryan branches (A, B) of the rotation with entries `e` fit the limits, tested
    /// without trigonometry (in gimbal lock: whether any does, as A).
    #[must_use]
    pub fn branches_within(&self, e: &Entries) -> [bool; 2] {
        let Entries { m00, m01, m02, m12, m22, cb, .. } = *e;
        if cb <= GIMBAL_COS {
            let mut out = [0.0; 3];
            return [self.fit_entries(e, &[0.0; 3], &mut out), false];
        }
        // Branch A: θ₁ along (M₂₂, −M₁₂), θ₂ along (cb, M₀₂), θ₃ along s₃·(M₀₀, −M₀₁);
        // branch B turns θ₁ and θ₃ by π and mirrors θ₂.
        let mut within = [false; 2];
        for (branch, sign) in [1.0, -1.0].into_iter().enumerate() {
            if (self.count == 2 && sign * m00 < 0.0) || (sign < 0.0 && !self.branch_b) {
                continue;
            }
            // The vectors' lengths are known: cb, 1 (the third column is a unit vector) and cb
            // (the first row is too, and M₀₂² = 1 − cb²).
            let ok = self.arcs[0].contains(sign * m22, -sign * m12, cb)
                && self.arcs[1].contains(sign * cb, m02, 1.0)
                && (self.count == 2 || self.arcs[2].contains(sign * m00, -sign * m01 * self.s3, cb));
            within[branch] = ok;
        }
        within
    }

    /// Like [`JointAxes::fit_matrix`] but clamping instead of failing: the branch whose clamped
    /// angles make the rotation nearest `q`.
    pub fn clamped(&self, q: DQuat, hint: &[f64; 3], out: &mut [f64; 3]) {
        match self.count {
            0 => {}
            1 => out[0] = clamp_wrapped(twist_angle(q, self.axes[0]), self.lo[0], self.hi[0]),
            _ => {
                let mut best_err = f64::INFINITY;
                for b in &self.branches(q, hint) {
                    let mut c = [0.0; 3];
                    for k in 0..self.count {
                        c[k] = clamp_wrapped(b[k], self.lo[k], self.hi[k]);
                    }
                    let err = rotation_angle(self.rotation(&c).inverse() * q);
                    if err < best_err {
                        best_err = err;
                        *out = c;
                    }
                }
            }
        }
    }

    /// Both Davenport branches of `q` (two or three axes): `(θ₁, θ₂, θ₃)` nearest `hint` and
    /// `(θ₁ + π, 2λ − θ₂, θ₃ + π)`.
    fn branches(&self, q: DQuat, hint: &[f64; 3]) -> [[f64; 3]; 2] {
        let h = [hint[0], hint[1], if self.count == 3 { hint[2] } else { 0.0 }];
        let mut a = [0.0; 3];
        decompose(q, &self.axes, &h, &mut a);
        let b = [wrap(a[0] + PI), wrap(2.0 * self.lambda - a[1]), wrap(a[2] + PI)];
        [a, b]
    }

    /// Appends the φ where any of this joint's servo angles, for the rotations `family`, may
    /// reach a limit or change Euler branch.
    pub fn boundaries(&self, family: &Family, out: &mut Boundaries) {
        let [a1, _, a3] = self.axes;
        let mut roots = [Turn::ZERO; 2];
        if self.count == 1 {
            if self.hi[0] - self.lo[0] < TAU {
                for limit in [self.lo[0], self.hi[0]] {
                    out.push(family.twist_root(a1, limit));
                }
            }
            return;
        }
        if self.count == 0 {
            return;
        }
        let tilt = family.bilinear(a1, a3);
        for k in 0..self.count {
            if self.hi[k] - self.lo[k] >= TAU {
                continue;
            }
            for x in &self.crossings[k] {
                let equation = if k == 1 { tilt } else { family.bilinear(x.p, x.q) };
                let n = equation.solve(x.k, &mut roots);
                out.extend(&roots[..n]);
            }
        }
        // Gimbal lock (θ₁ and θ₃ jump) sits at the extrema of a₁·q·a₃.
        out.extend(&tilt.extrema());
        if self.count == 2 {
            // The dropped third angle passing ±90° switches the branch that is used.
            // θ₃ = ±90° where a₁·q·(R(a₃, ∓90°)·a₂) = a₁·q·(±a₁) vanishes.
            let n = family.bilinear(a1, a1).solve(0.0, &mut roots);
            out.extend(&roots[..n]);
        }
    }

    /// [`JointAxes::boundaries`] for a family given in the servo basis (orthogonal axes): each
    /// crossing is a combination of the entries' sinusoids.
    pub(super) fn boundaries_in_basis(&self, family: &BasisFamily, out: &mut Boundaries<BASIS_BOUNDARIES>) {
        let mut roots = [Turn::ZERO; 2];
        let s = |r, c| family.sinusoid(r, c);
        let (s00, s01, s02, s12, s22) = (s(0, 0), s(0, 1), s(0, 2), s(1, 2), s(2, 2));
        let mix = |p: Sinusoid, x: f64, q: Sinusoid, y: f64| Sinusoid {
            c: p.c * x + q.c * y,
            a: p.a * x + q.a * y,
            b: p.b * x + q.b * y,
        };
        for k in 0..self.count {
            if self.hi[k] - self.lo[k] >= TAU {
                continue;
            }
            for limit in &self.limit_turns[k] {
                let (equation, value) = match k {
                    // θ₁ = L: cos L·M₁₂ + sin L·M₂₂ = 0.
                    0 => (mix(s12, limit.c, s22, limit.s), 0.0),
                    // θ₂ = L: M₀₂ = sin L.
                    1 => (s02, limit.s),
                    // θ₃ = L: s₃ sin L·M₀₀ + cos L·M₀₁ = 0.
                    _ => (mix(s00, self.s3 * limit.s, s01, limit.c), 0.0),
                };
                let n = equation.solve(value, &mut roots);
                out.extend(&roots[..n]);
            }
        }
        // Gimbal lock sits at the extrema of M₀₂; for two servos the third angle passes ±90°
        // where M₀₀ vanishes.
        out.extend(&s02.extrema());
        if self.count == 2 {
            let n = s00.solve(0.0, &mut roots);
            out.extend(&roots[..n]);
        }
    }

    /// The φ where the rotation of `family` is made by the two servos exactly (the completing
    /// third angle is 0 or π, i.e. 0 in one branch). Only for two-servo joints.
    pub fn exact_roots(&self, family: &Family, out: &mut [Turn; 2]) -> usize {
        debug_assert_eq!(self.count, 2);
        family.bilinear(self.axes[0], self.axes[1]).solve(0.0, out)
    }
}

/// Σ |wrap(θₖ − hintₖ)| over the first `count` angles.
#[must_use]
pub fn hint_cost(angles: &[f64; 3], hint: &[f64; 3], count: usize) -> f64 {
    (0..count).map(|k| wrap(angles[k] - hint[k]).abs()).sum()
}

/// `theta` shifted by whole turns into `[lo, lo + 2π)` (to rounding); the usual cases by
/// comparison (as in [`wrap`]): without SSE4.1, the x86-64 baseline, `ceil` is a call.
fn into_turn_from(theta: f64, lo: f64) -> f64 {
    let hi = lo + TAU;
    if theta >= lo && theta < hi {
        theta
    } else if theta >= hi && theta - TAU < hi {
        theta - TAU
    } else if theta < lo && theta + TAU >= lo {
        theta + TAU
    } else {
        theta + ((lo - theta) * INV_TAU).ceil() * TAU
    }
}

const INV_TAU: f64 = 1.0 / TAU;

/// Candidate boundaries on the swivel circle, fixed capacity `N` (no allocation).
#[derive(Debug, Clone, Copy)]
pub struct Boundaries<const N: usize = 64> {
    len: usize,
    turn: [Turn; N],
}

impl<const N: usize> Default for Boundaries<N> {
    fn default() -> Self {
        Boundaries { len: 0, turn: [Turn::ZERO; N] }
    }
}

/// What one orthogonal joint's boundaries in its servo basis can number: two roots per limit of
/// three servos and two extrema (two servos: eight roots, two extrema and two more).
const BASIS_BOUNDARIES: usize = 14;

impl<const N: usize> Boundaries<N> {
    pub fn push(&mut self, t: Turn) {
        if self.len < self.turn.len() && t.c.is_finite() && t.s.is_finite() {
            self.turn[self.len] = t;
            self.len += 1;
        }
    }

    pub fn extend(&mut self, turns: &[Turn]) {
        for &t in turns {
            self.push(t);
        }
    }

    #[must_use]
    pub fn as_slice(&self) -> &[Turn] {
        &self.turn[..self.len]
    }
}

/// One joint whose servos must stay within limits for the rotations of a family.
#[derive(Debug, Clone, Copy)]
pub struct Constraint<'a> {
    pub family: &'a Family,
    pub axes: &'a JointAxes,
    pub hint: [f64; 3],
}

/// True when every constrained joint can make its rotation at `t` within limits.
#[must_use]
pub fn feasible(t: Turn, constraints: &[Constraint<'_>]) -> bool {
    constraints.iter().all(|c| c.axes.fits(&c.family.matrix(t)))
}

/// The feasible φ nearest `want` on the circle (`want` itself when feasible), or `None` when no
/// φ keeps every constrained servo within its limits.
#[must_use]
pub fn nearest_feasible(want: Turn, constraints: &[Constraint<'_>]) -> Option<Turn> {
    if feasible(want, constraints) {
        return Some(want);
    }
    nearest_feasible_other(want, constraints)
}

/// [`nearest_feasible`] for a `want` already known to be infeasible.
#[must_use]
pub fn nearest_feasible_other(want: Turn, constraints: &[Constraint<'_>]) -> Option<Turn> {
    let mut cuts = Boundaries::default();
    for c in constraints {
        c.axes.boundaries(c.family, &mut cuts);
    }
    search_arcs(want, &cuts, |t| feasible(t, constraints))
}

/// [`nearest_feasible_other`] for one orthogonal joint whose family is given in its servo basis.
#[must_use]
#[inline(never)]
pub(super) fn nearest_feasible_in_basis(want: Turn, family: &BasisFamily, axes: &JointAxes) -> Option<Turn> {
    let mut cuts = Boundaries::<BASIS_BOUNDARIES>::default();
    axes.boundaries_in_basis(family, &mut cuts);
    search_arcs(want, &cuts, |t| axes.fits_entries(&family.entries(t)))
}

/// The feasible φ nearest an infeasible `want`, given every φ where feasibility may change.
fn search_arcs<const N: usize>(
    want: Turn,
    cuts: &Boundaries<N>,
    feasible: impl Fn(Turn) -> bool,
) -> Option<Turn> {
    // Relative to `want`, ordered counter-clockwise from it.
    let mut rel = [(0.0, Turn::ZERO); N];
    let n = cuts.len;
    for (r, t) in rel.iter_mut().zip(cuts.as_slice()) {
        let d = t.minus(want);
        *r = (d.pseudo_angle(), d);
    }
    let rel = &mut rel[..n];
    rel.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    // Arcs between consecutive boundaries (the last one, through `want`, is infeasible), tried
    // in order of their nearer end's distance from `want`: counter-clockwise from the first
    // boundary and clockwise from the last, two ordered runs merged.
    if n < 2 {
        return None;
    }
    let (mut ccw, mut cw) = (0, n - 2);
    for _ in 0..n - 1 {
        let i = if rel[ccw].1.c >= rel[cw + 1].1.c {
            ccw += 1;
            ccw - 1
        } else {
            cw = cw.wrapping_sub(1);
            cw.wrapping_add(1)
        };
        let ((p0, e0), (p1, e1)) = (rel[i], rel[i + 1]);
        if p1 - p0 < 1e-15 {
            continue;
        }
        let mid = bisector(e0, e1, p1 - p0 > 2.0);
        if !feasible(mid.plus(want)) {
            continue;
        }
        // The arc is feasible inside; its ends are limit crossings, feasible up to rounding.
        // Step inward a hair if the rounding fell the wrong way.
        let (end, inward) = if e0.c >= e1.c { (e0, 1.0) } else { (e1, -1.0) };
        for candidate in [end, end.nudged(inward * 1e-9), mid] {
            let t = candidate.plus(want);
            if feasible(t) {
                return Some(t);
            }
        }
    }
    None
}

/// The direction halfway along the counter-clockwise arc from `a` to `b`.
fn bisector(a: Turn, b: Turn, longer_than_half: bool) -> Turn {
    let (c, s) = (a.c + b.c, a.s + b.s);
    if c * c + s * s < 1e-24 {
        return Turn { c: -a.s, s: a.c };
    }
    if longer_than_half { Turn::normalized(-c, -s) } else { Turn::normalized(c, s) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::XorShift;

    fn unit(s: &mut XorShift) -> DVec3 {
        loop {
            let v = DVec3::new(s.unit() * 2.0 - 1.0, s.unit() * 2.0 - 1.0, s.unit() * 2.0 - 1.0);
            if v.length() > 0.1 && v.length() < 1.0 {
                return v.normalize();
            }
        }
    }

    fn quat(s: &mut XorShift) -> DQuat {
        DQuat::from_axis_angle(unit(s), s.unit() * TAU)
    }

    #[test]
    fn families_sinusoids_and_roots_agree_with_the_rotations() {
        let mut s = XorShift::new(7);
        for _ in 0..200 {
            let (a, n, b) = (quat(&mut s), unit(&mut s), quat(&mut s));
            let f = Family::from_quats(a, n, b);
            let (p, q) = (unit(&mut s), unit(&mut s));
            let sin = f.bilinear(p, q);
            for k in 0..8 {
                let phi = k as f64 * 0.8 - 3.0;
                assert!((sin.at(phi) - p.dot(f.at(phi) * q)).abs() < 1e-12);
                let direct = DMat3::from_quat(a * DQuat::from_axis_angle(f.n, phi) * b);
                assert!(f.matrix(Turn::from_angle(phi)).abs_diff_eq(direct, 1e-12));
                assert!(rotation_angle(f.at(phi).inverse() * DQuat::from_mat3(&direct)) < 1e-9);
            }
            let mut r = [Turn::ZERO; 2];
            let target = sin.c + 0.5 * sin.amplitude();
            assert_eq!(sin.solve(target, &mut r), 2);
            for t in r {
                assert!((sin.at(t.angle()) - target).abs() < 1e-12);
            }
            let [hi, lo] = sin.extrema();
            assert!((sin.at(hi.angle()) - (sin.c + sin.amplitude())).abs() < 1e-12);
            assert!((sin.at(lo.angle()) - (sin.c - sin.amplitude())).abs() < 1e-12);
            // Twist roots.
            let axis = unit(&mut s);
            let angle = s.unit() * 2.0 - 1.0;
            let t = f.twist_root(axis, angle);
            assert!(wrap(twist_angle(f.at(t.angle()), axis) - angle).abs() < 1e-9);
        }
    }

    #[test]
    fn turns_order_and_combine_like_angles() {
        let mut last = -1.0;
        for i in 0..360 {
            let t = Turn::from_angle(f64::from(i).to_radians());
            let p = t.pseudo_angle();
            assert!(p > last && (0.0..4.0).contains(&p), "{i}°");
            last = p;
        }
        let (a, b) = (Turn::from_angle(2.5), Turn::from_angle(-2.9));
        assert!((a.plus(b).angle() - wrap(2.5 - 2.9)).abs() < 1e-12);
        assert!((a.minus(b).angle() - wrap(2.5 + 2.9)).abs() < 1e-12);
        // Bisectors of short and long arcs.
        let m = bisector(Turn::from_angle(0.2), Turn::from_angle(1.0), false);
        assert!((m.angle() - 0.6).abs() < 1e-12);
        let m = bisector(Turn::from_angle(0.2), Turn::from_angle(-0.4), true);
        assert!((wrap(m.angle() - (0.2 + (TAU - 0.6) / 2.0))).abs() < 1e-12);
    }

    #[test]
    fn decompositions_fast_and_general_agree_and_both_branches_make_the_rotation() {
        // Orthogonal sets (the fast Tait–Bryan path), a proper-Euler set (λ = 0) and a skewed
        // one (λ = 60°), three and two axes.
        let sets = [
            [DVec3::NEG_X, DVec3::Z, DVec3::NEG_Y],
            [DVec3::Y, DVec3::Z, DVec3::NEG_X],
            [DVec3::NEG_X, DVec3::NEG_Z, DVec3::Y],
            [DVec3::Z, DVec3::X, DVec3::Z],
            [DVec3::X, DVec3::Y, DVec3::new(0.5, 0.0, -(0.75f64).sqrt())],
        ];
        let mut s = XorShift::new(11);
        for axes in sets {
            for count in [3, 2] {
                let j = JointAxes::from_axes(count, [0; 3], axes, [-PI; 3], [PI; 3]);
                let narrow = JointAxes::from_axes(count, [0; 3], axes, [-1.0, -0.5, -2.0], [1.5, 1.2, 0.3]);
                for _ in 0..300 {
                    let mut angles = [0.0; 3];
                    for a in angles.iter_mut().take(count) {
                        *a = s.unit() * TAU - PI;
                    }
                    let q = j.rotation(&angles);
                    let m = DMat3::from_quat(q);
                    let mut out = [0.0; 3];
                    assert!(j.fit_matrix(&m, &angles, &mut out));
                    let made = j.rotation(&out);
                    assert!(rotation_angle(made.inverse() * q) < 1e-9, "{axes:?} {count}: {out:?}");
                    for b in j.branches(q, &[0.0; 3]) {
                        if count == 3 {
                            assert!(rotation_angle(j.rotation(&b).inverse() * q) < 1e-9);
                        }
                    }
                    // The trig-free test agrees with fitting.
                    let mut o = [0.0; 3];
                    assert_eq!(narrow.fits(&m), narrow.fit_matrix(&m, &[0.0; 3], &mut o), "{axes:?} {count}");
                }
            }
        }
    }

    #[test]
    fn fit_shifts_by_whole_turns_and_tolerates_rounding() {
        assert_eq!(fit(0.5, 0.0, 1.0), Some(0.5));
        assert!((fit(0.5 - TAU, 0.0, 1.0).unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(fit(1.0 + 1e-10, 0.0, 1.0), Some(1.0));
        assert_eq!(fit(-1e-10, 0.0, 1.0), Some(0.0));
        assert_eq!(fit(1.5, 0.0, 1.0), None);
        // A range past ±180° (offset 0, limits 10°..350°): 200° is −160° wrapped.
        let t = fit(-160f64.to_radians(), 10f64.to_radians(), 350f64.to_radians()).unwrap();
        assert!((t - 200f64.to_radians()).abs() < 1e-12);
        let arc = Arc::new(10f64.to_radians(), 350f64.to_radians());
        assert!(arc.contains(-2.0, 0.0, 2.0) && !arc.contains(1.0, 0.0, 1.0));
        assert_eq!(clamp_wrapped(1.2, 0.0, 1.0), 1.0);
        assert_eq!(clamp_wrapped(-0.2, 0.0, 1.0), 0.0);
        assert_eq!(clamp_wrapped(TAU - 0.2, 0.0, 1.0), 0.0);
    }

    #[test]
    fn arc_angles_are_fit_where_the_arc_holds_the_direction() {
        let mut s = XorShift::new(11);
        let mut held = 0;
        for _ in 0..200_000 {
            // Limits of every width and centre a servo may have, angles within 2π of zero.
            let lo = (s.unit() * 2.0 - 1.0) * 1.2 * PI;
            let hi = lo + s.unit() * 2.2 * PI;
            let theta = (s.unit() * 2.0 - 1.0) * TAU;
            let arc = Arc::new(lo, hi);
            let t = arc.angle(theta);
            assert!((lo..=hi).contains(&t), "{t} outside [{lo}, {hi}]");
            if arc.contains(theta.cos(), theta.sin(), 1.0) {
                held += 1;
                // The same turn as fit's (the tolerance's rounding aside: both clamp it).
                let f = fit(theta, lo, hi).unwrap_or_else(|| clamp_wrapped(theta, lo, hi));
                assert!((t - f).abs() < 1e-9, "angle {t} fit {f} for θ {theta} in [{lo}, {hi}]");
            }
        }
        assert!(held > 50_000, "{held}");
    }

    #[test]
    fn nearest_feasible_agrees_with_a_dense_sweep() {
        // Random families against the default shoulder's axes and limits: the analytic boundary
        // search and a 0.05° sweep must pick the same φ (to the sweep's step).
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let axes = JointAxes::new(&config, Joint::LShoulder);
        let mut s = XorShift::new(99);
        let mut compared = 0;
        for _ in 0..60 {
            let family = Family::from_quats(DQuat::IDENTITY, unit(&mut s), quat(&mut s));
            let c = [Constraint { family: &family, axes: &axes, hint: [0.0; 3] }];
            let want = s.unit() * TAU - PI;
            let got = nearest_feasible(Turn::from_angle(want), &c).map(Turn::angle);
            let step = 0.05f64.to_radians();
            let mut sweep: Option<f64> = None;
            for i in 0..7200 {
                let phi = -PI + f64::from(i) * step;
                if feasible(Turn::from_angle(phi), &c)
                    && sweep.is_none_or(|b| wrap(phi - want).abs() < wrap(b - want).abs())
                {
                    sweep = Some(phi);
                }
            }
            match (got, sweep) {
                (Some(g), Some(w)) => {
                    assert!(feasible(Turn::from_angle(g), &c));
                    assert!(
                        wrap(g - want).abs() <= wrap(w - want).abs() + 1e-9,
                        "analytic {g} is farther from {want} than the sweep's {w}"
                    );
                    assert!(wrap(g - w).abs() < 2.0 * step || wrap(g - want).abs() < 1e-12);
                    compared += 1;
                }
                (None, Some(w)) => panic!("missed the feasible φ {w}"),
                (Some(g), None) => assert!(feasible(Turn::from_angle(g), &c)),
                (None, None) => {}
            }
        }
        assert!(compared > 20, "only {compared} families had a feasible swivel");
    }
}
