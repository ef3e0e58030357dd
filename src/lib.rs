//! flinch: a real-time controller that gives servo-driven humanoid puppets human reflexes and
//! subconscious motions (after Hsu & Li, "Procedural Animation for Human Subconscious Motions").
//!
//! # Conventions (stated once, used everywhere)
//!
//! - **Frames.** The humanoid frame of ISO/IEC 19774 (H-Anim): right-handed, **+Y up**, **+X to
//!   the humanoid's left**, **+Z to its front**. At rest every joint frame is aligned with the
//!   humanoid frame, so a joint's axes are given in humanoid coordinates of the rest pose.
//! - **Units.** Metres, radians, seconds, unless a name says otherwise (`_deg`, `_ms`, `_ticks`).
//!   Kinematics use `f64` (`glam::DVec3`, `DQuat`).
//! - **Pose.** A rotation per joint, about the joint centre, expressed in the parent joint's frame,
//!   plus a translation of the root. Forward kinematics: `p_j = p_parent + R_parent · (c_j −
//!   c_parent)` and `R_j = R_parent · q_j`, where `c` are rest centres and `q_j` the joint's local
//!   rotation; the root is at `c_root + translation` with `R_root = q_root`.
//! - **Servo angles.** A servo's joint angle is `sign × (ticks − offset_ticks) × 2π /
//!   ticks_per_rev`. A joint driven by servos `1..k` (listed proximal-first) has the local
//!   rotation `R(axis₁, θ₁) · R(axis₂, θ₂) · … · R(axisₖ, θₖ)`, axes in the joint's rest frame.
//! - **Names.** Joints are known by their canonical HAnim 2.0 names (`l_talocrural`, not
//!   `l_ankle`); 1.x/200x aliases are accepted on input everywhere. Servo models are spelled as
//!   ROBOTIS does (`XM430-W350`).
//!
//! # What flinch does not do
//!
//! It does not plan whole-body motion or balance dynamically: main motions are given (rest, a
//! keyframed clip, a walk cycle, mocap), and behaviours layer on top of them kinematically.

#![warn(missing_docs)]

#[cfg(test)]
mod alloc_count;
pub mod behavior;
pub mod bringup;
pub mod config;
pub mod files;
pub mod ik;
pub mod inspect;
pub mod mocap;
pub mod number;
pub mod proximity;
pub mod puppet;
pub mod record;
pub mod report;
pub mod ros;
pub mod runtime;
pub mod servo;
pub mod settings;
pub mod skeleton;
#[cfg(test)]
mod test_rng;
pub mod tick;
pub mod urdf;
