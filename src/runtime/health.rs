//! Noticing servos that stopped obeying: the signs the loop watches for, and when to look.
//!
//! A servo whose Bus Watchdog expired holds where it is and refuses every goal; one that
//! rebooted (a brown-out) has torque off. Neither says so in its position replies. The loop
//! checks them — reads Torque Enable, Hardware Error Status and Bus Watchdog — when:
//!
//! - the time since the last good read (the servos' last sure contact) reached half the
//!   watchdog period: a stall of the host, a long tick, an outage ([`gap_needs_check`]);
//! - a servo with torque on stayed farther than `tracking_error` from its last delivered goal
//!   for `tracking_time` ([`Tracking`]);
//! - a periodic poll of Torque Enable disagrees with what flinch set (when the bus has time).

use std::time::Duration;

/// Whether the time since the servos' last sure contact may have let their Bus Watchdog expire.
#[must_use]
pub fn gap_needs_check(gap: Duration, watchdog_ms: u32) -> bool {
    watchdog_ms > 0 && gap.as_secs_f64() * 1000.0 >= 0.5 * f64::from(watchdog_ms)
}

/// The tracking monitor: per servo, how long it has been too far from its goal.
#[derive(Debug, Clone)]
pub struct Tracking {
    /// Bound per servo, ticks.
    bound_ticks: Vec<f64>,
    dwell: Duration,
    /// Since when each servo has been beyond its bound.
    off_since: Vec<Option<Duration>>,
    /// Reported in this episode already: quiet until it is back within half the bound.
    reported: Vec<bool>,
}

impl Tracking {
    /// A monitor for servos with `ticks_per_rad` each, `bound_rad` and `dwell`.
    #[must_use]
    pub fn new(ticks_per_rad: &[f64], bound_rad: f64, dwell: Duration) -> Tracking {
        let n = ticks_per_rad.len();
        Tracking {
            bound_ticks: ticks_per_rad.iter().map(|k| k * bound_rad).collect(),
            dwell,
            off_since: vec![None; n],
            reported: vec![false; n],
        }
    }

    /// Forgets every servo's history (after a recovery: goals start afresh where the servos are).
    pub fn reset(&mut self) {
        self.off_since.fill(None);
        self.reported.fill(false);
    }

    /// One good reading at `now`: `present` ticks against the last delivered `goal` of each
    /// servo (`None`: no goal, or torque off: not watched). Sets `due[i]` for each servo that
    /// just stayed off long enough; returns whether any did.
    pub fn update(&mut self, now: Duration, present: &[i32], goal: &[Option<i32>], due: &mut [bool]) -> bool {
        let mut any = false;
        for i in 0..self.bound_ticks.len() {
            due[i] = false;
            let Some(g) = goal[i] else {
                self.off_since[i] = None;
                self.reported[i] = false;
                continue;
            };
            let error = f64::from((present[i] - g).abs());
            if error <= 0.5 * self.bound_ticks[i] {
                self.reported[i] = false;
            }
            if error <= self.bound_ticks[i] {
                self.off_since[i] = None;
                continue;
            }
            let since = *self.off_since[i].get_or_insert(now);
            if !self.reported[i] && now.saturating_sub(since) >= self.dwell {
                self.reported[i] = true;
                due[i] = true;
                any = true;
            }
        }
        any
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn gaps_from_half_the_watchdog_need_a_check() {
        assert!(!gap_needs_check(ms(99), 200));
        assert!(gap_needs_check(ms(100), 200));
        assert!(gap_needs_check(ms(500), 200));
        assert!(!gap_needs_check(ms(5000), 0), "no watchdog, nothing to check");
    }

    #[test]
    fn a_servo_off_its_goal_for_the_dwell_is_reported_once_per_episode() {
        // 651.9 ticks/rad: 20° ≈ 227.6 ticks.
        let mut t = Tracking::new(&[651.9, 651.9], 20f64.to_radians(), ms(300));
        let mut due = [false; 2];
        let goal = [Some(3000), Some(2048)];
        // Servo 0 holds at 2048 while its goal is 3000; servo 1 follows.
        for k in 0..30 {
            assert!(!t.update(ms(10 * k), &[2048, 2048], &goal, &mut due), "too early at {} ms", 10 * k);
        }
        let fired = t.update(ms(300), &[2048, 2048], &goal, &mut due);
        assert!(fired && due[0] && !due[1]);
        assert!(!t.update(ms(400), &[2048, 2048], &goal, &mut due), "once per episode");
        // Back within half the bound ends the episode; off again is a new one.
        t.update(ms(500), &[2950, 2048], &goal, &mut due);
        t.update(ms(600), &[2048, 2048], &goal, &mut due);
        assert!(!due[0]);
        assert!(t.update(ms(900), &[2048, 2048], &goal, &mut due) && due[0]);
        // A servo without a goal (limp) is not watched.
        let mut u = Tracking::new(&[651.9], 0.1, ms(0));
        let mut d = [false];
        assert!(!u.update(ms(0), &[0], &[None], &mut d));
    }
}
