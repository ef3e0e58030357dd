//! Guard: from target angles to goals the servos may be given — every angle within its
//! limits, every step within its velocity limit (a fraction of it on the start ramp), the ramp
//! to rest on shutdown, nothing while e-stopped, held or limp; then goal ticks.

use super::Controller;
use super::supervisor::Mode;

/// How near rest, in ticks, every servo must stand before the shutdown turns torque off.
pub(super) const SETTLED_TICKS: f64 = 2.0;

impl Controller {
    /// Limits, velocity limits, start ramp, e-stop and shutdown: from targets to commanded angles.
    pub(super) fn guard(&mut self, now_s: f64, dt: f64) {
        let servos = &self.config.servos;
        match self.mode {
            Mode::WaitingForFirstRead | Mode::FaultHold | Mode::EStop | Mode::Finished => {}
            Mode::Startup | Mode::Running => {
                let fraction = if self.mode == Mode::Startup { self.safety.start_speed } else { 1.0 };
                let mut converged = true;
                for ((c, &t), s) in self.commanded.iter_mut().zip(&self.target).zip(servos) {
                    let goal = if t.is_finite() { s.clamp_angle(t) } else { *c };
                    let step = s.velocity_limit_rad_s * fraction * dt;
                    let delta = (goal - *c).clamp(-step, step);
                    if (goal - *c).abs() > step {
                        converged = false;
                    }
                    *c = s.clamp_angle(*c + delta);
                }
                if self.mode == Mode::Startup && converged {
                    self.set_mode(Mode::Running);
                }
            }
            Mode::Shutdown { deadline_s } => {
                // Torque goes off once rest has been commanded (by an earlier cycle's goals) and
                // every servo stands within SETTLED_TICKS of it, so the puppet is not dropped
                // mid-motion; or at the deadline, whatever it is doing.
                let commanded_rest =
                    self.commanded.iter().zip(&self.rest).all(|(c, r)| (r - c).abs() <= 1e-12);
                // A limp servo cannot get there: it does not hold the others up.
                let settled =
                    self.commanded.iter().zip(&self.measured).zip(servos).zip(&self.limp).all(
                        |(((c, m), s), &limp)| limp || (c - m).abs() <= SETTLED_TICKS * s.rad_per_tick(),
                    );
                if (commanded_rest && settled) || now_s >= deadline_s {
                    self.finish();
                    return;
                }
                for (((c, &r), &v), s) in
                    self.commanded.iter_mut().zip(&self.rest).zip(&self.shutdown_speed).zip(servos)
                {
                    let step = v * dt;
                    let delta = (r - *c).clamp(-step, step);
                    *c = s.clamp_angle(*c + delta);
                }
            }
        }
    }

    /// Goal ticks of the commanded angles, `None` for servos that get nothing this cycle.
    pub(super) fn write_goals(&mut self) {
        let send = self.mode != Mode::WaitingForFirstRead && self.mode != Mode::Finished;
        for (i, (g, s)) in self.goals.iter_mut().zip(&self.config.servos).enumerate() {
            *g = if send && !self.limp[i] {
                let (low, high) = s.limit_ticks();
                Some(s.ticks_from_angle(self.commanded[i]).clamp(low, high) as i32)
            } else {
                None
            };
        }
    }
}
