//! The supervisor: the tick's modes (waiting for a first reading, the start ramp, running,
//! fault hold, e-stop, shutdown) and what moves it between them — readings that fail or
//! recover, and requests from outside the tick (the control socket, signals, the runner's bus
//! fault handling).

use super::{Behaviors, Controller, Event, ShutdownReason};
use crate::settings::{AlertPolicy, EstopMode, ReadFailurePolicy};

/// Where the tick is in a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Mode {
    /// No good reading yet: nothing is commanded.
    WaitingForFirstRead,
    /// Ramping from the measured pose toward the behaviour targets at reduced speed.
    Startup,
    Running,
    /// Reads keep failing: holding (or limp) until they recover.
    FaultHold,
    EStop,
    /// Ramping to rest; torque off at `deadline_s`.
    Shutdown {
        deadline_s: f64,
    },
    Finished,
}

/// Consecutive good reads after a fault hold before the puppet ramps on again.
pub(super) const RECOVER_READS: u32 = 10;

impl Controller {
    /// Counts a reading: failed ones up to the read-failure policy, good ones out of a fault
    /// hold (the puppet ramps on again after [`RECOVER_READS`] in a row).
    pub(super) fn count_read(&mut self, good: bool) {
        if good {
            self.failed_reads = 0;
            if self.mode == Mode::FaultHold {
                self.good_reads_since_fault += 1;
                if self.good_reads_since_fault >= RECOVER_READS {
                    self.release_limp_all();
                    self.restart_from_measured();
                }
            }
        } else {
            self.failed_reads = self.failed_reads.saturating_add(1);
            self.total_failed_reads += 1;
            self.good_reads_since_fault = 0;
            let max = self.safety.max_failed_reads;
            // Each failed read is already a fault of its own kind (the runner's); what happens
            // here shows as the fault_hold or shutdown it starts.
            if self.failed_reads == max && self.is_active() {
                match self.safety.on_read_failure {
                    ReadFailurePolicy::Hold => self.set_mode(Mode::FaultHold),
                    ReadFailurePolicy::TorqueOff => {
                        self.limp.fill(true);
                        self.set_mode(Mode::FaultHold);
                    }
                    ReadFailurePolicy::Stop => {
                        self.begin_shutdown(self.last_t.unwrap_or(0.0), ShutdownReason::Fault)
                    }
                }
            }
        }
    }

    /// After a reading: a requested resync takes the measured pose, and the first good reading
    /// starts the ramp from where the puppet is.
    pub(super) fn start_or_resync(&mut self, now_s: f64, read_ok: bool) {
        if self.resync && read_ok && self.have_measurement {
            self.resync = false;
            self.take_measured_pose();
        }
        if self.mode == Mode::WaitingForFirstRead && self.have_measurement {
            // Start from where the puppet is, clamped into its limits.
            for (c, (m, s)) in self.commanded.iter_mut().zip(self.measured.iter().zip(&self.config.servos)) {
                *c = s.clamp_angle(*m);
            }
            self.set_mode(Mode::Startup);
            self.motion_t0 = now_s;
        }
    }

    pub(super) fn is_active(&self) -> bool {
        matches!(self.mode, Mode::Startup | Mode::Running)
    }
    pub(super) fn set_mode(&mut self, mode: Mode) {
        let flag = |m: Mode| match m {
            Mode::Startup => Behaviors::STARTUP,
            Mode::FaultHold => Behaviors::FAULT_HOLD,
            Mode::EStop => Behaviors::ESTOP,
            Mode::Shutdown { .. } | Mode::Finished => Behaviors::SHUTDOWN,
            Mode::WaitingForFirstRead | Mode::Running => Behaviors::default(),
        };
        let (old, new) = (flag(self.mode), flag(mode));
        if old != new {
            if old != Behaviors::default() {
                self.behaviors.remove(old);
                self.push(Event::BehaviorStop(old));
            }
            if new != Behaviors::default() {
                self.behaviors.insert(new);
                self.push(Event::BehaviorStart(new));
            }
        }
        if !matches!(mode, Mode::Running | Mode::Startup) {
            // Reflexes live only while running (or ramping on); an e-stop, fault hold or shutdown
            // drops them.
            self.reflex.cancel(&mut self.proximity);
            if let Some(idle) = self.idle.as_mut() {
                idle.cancel(self.last_t.unwrap_or(0.0));
            }
        }
        self.mode = mode;
    }
    pub(super) fn restart_from_measured(&mut self) {
        for (c, (m, s)) in self.commanded.iter_mut().zip(self.measured.iter().zip(&self.config.servos)) {
            *c = s.clamp_angle(*m);
        }
        self.set_mode(Mode::Startup);
    }
    /// Torque back on everywhere but on servos limp for an Alert (those wait for `reset`).
    pub(super) fn release_limp_all(&mut self) {
        for (l, &a) in self.limp.iter_mut().zip(&self.alert_limp) {
            *l = a;
        }
    }
    /// Commanded := measured (clamped into the limits): goals start where the puppet is. While
    /// running, ramps on from there (the main motion's clock waits), as after `reset`.
    pub(super) fn take_measured_pose(&mut self) {
        for (c, (m, s)) in self.commanded.iter_mut().zip(self.measured.iter().zip(&self.config.servos)) {
            *c = s.clamp_angle(*m);
        }
        if self.mode == Mode::Running {
            self.set_mode(Mode::Startup);
        }
    }
    pub(super) fn finish(&mut self) {
        self.limp.fill(true);
        self.set_mode(Mode::Finished);
        self.push(Event::TorqueOff);
    }
    /// Latches the e-stop.
    pub fn estop(&mut self) {
        if matches!(self.mode, Mode::EStop | Mode::Shutdown { .. } | Mode::Finished) {
            return;
        }
        let torque_off = self.safety.estop == EstopMode::TorqueOff;
        if torque_off {
            self.limp.fill(true);
        }
        self.push(Event::EStop { torque_off });
        self.set_mode(Mode::EStop);
    }
    /// Clears a latched e-stop or a limp servo: ramps on from the measured pose. Returns false
    /// when there was nothing to reset or the run is shutting down.
    pub fn reset(&mut self) -> bool {
        if matches!(self.mode, Mode::Shutdown { .. } | Mode::Finished | Mode::WaitingForFirstRead) {
            return false;
        }
        let had_limp = self.limp.iter().any(|&l| l);
        if self.mode != Mode::EStop && !had_limp {
            return false;
        }
        self.alert_limp.fill(false);
        self.release_limp_all();
        self.push(Event::Reset);
        self.restart_from_measured();
        true
    }
    /// Starts the ramp to rest; torque goes off when it ends or after the configured time.
    pub fn begin_shutdown(&mut self, now_s: f64, reason: ShutdownReason) {
        if matches!(self.mode, Mode::Shutdown { .. } | Mode::Finished) {
            return;
        }
        self.shutdown_reason = Some(reason);
        self.push(Event::ShutdownStart { reason });
        if self.mode == Mode::WaitingForFirstRead || self.limp.iter().all(|&l| l) {
            self.finish();
            return;
        }
        let t = self.safety.shutdown_time_s;
        for (((v, &c), &r), s) in
            self.shutdown_speed.iter_mut().zip(&self.commanded).zip(&self.rest).zip(&self.config.servos)
        {
            // Cover the distance in ~80 % of the time allowed, never faster than the limit.
            let needed = if t > 0.0 { (r - c).abs() / (0.8 * t) } else { f64::INFINITY };
            *v = needed.max(0.05 * s.velocity_limit_rad_s).min(s.velocity_limit_rad_s);
        }
        self.set_mode(Mode::Shutdown { deadline_s: now_s + t });
    }
    /// Ends at once: torque off (a second signal).
    pub(crate) fn stop_now(&mut self, reason: ShutdownReason) {
        self.shutdown_reason = Some(reason);
        if self.mode != Mode::Finished {
            self.finish();
        }
    }
    /// A servo reported a latched hardware error (read after its Alert bit); applies the policy.
    /// Returns true when the servo was made limp. Under `reboot` nothing happens here: the runner
    /// reboots the servo, or calls [`Controller::limp_for_alert`] once the reboots are used up.
    pub(crate) fn on_hardware_error(&mut self, now_s: f64, index: usize, status: u8) -> bool {
        let id = self.config.servos[index].id;
        let limp = match self.safety.on_alert {
            AlertPolicy::ServoLimp => {
                self.limp_for_alert(index);
                true
            }
            AlertPolicy::AllLimp => {
                self.limp.fill(true);
                self.alert_limp.fill(true);
                true
            }
            AlertPolicy::Stop => {
                self.begin_shutdown(now_s, ShutdownReason::Fault);
                false
            }
            AlertPolicy::Reboot { .. } => false,
        };
        self.push(Event::HardwareError { id, status, limp });
        limp
    }
    /// Servo `index` goes limp for an Alert and stays limp until `reset`.
    pub(crate) fn limp_for_alert(&mut self, index: usize) {
        self.limp[index] = true;
        self.alert_limp[index] = true;
    }
    /// The next tick with a good reading starts from the measured pose (after a bus recovery:
    /// a cleared Bus Watchdog, a rebooted servo, a reconnected port), ramping on when running.
    pub(crate) fn resync_to_measured(&mut self) {
        self.resync = true;
    }
}
