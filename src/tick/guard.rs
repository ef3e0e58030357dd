//! Guard: from target angles to goals the servos may be given — every angle within its
//! limits, every step within its velocity limit (a fraction of it on the start ramp), the ramp
//! to rest on shutdown, nothing while e-stopped, held or limp; then goal ticks.

use super::Controller;
use super::supervisor::Mode;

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
                let mut done = true;
                for (((c, &r), &v), s) in
                    self.commanded.iter_mut().zip(&self.rest).zip(&self.shutdown_speed).zip(servos)
                {
                    let step = v * dt;
                    let delta = (r - *c).clamp(-step, step);
                    *c = s.clamp_angle(*c + delta);
                    if (r - *c).abs() > 1e-12 {
                        done = false;
                    }
                }
                if done || now_s >= deadline_s {
                    self.finish();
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
