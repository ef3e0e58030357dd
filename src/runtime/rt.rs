//! Real-time setup of the control thread (SCHED_FIFO priority, CPU affinity, locked memory)
//! and absolute-deadline sleeping on the monotonic clock.
//!
//! Each setup step is optional and best-effort: one the system does not permit is reported
//! with the reason and a hint, and the run goes on without it.

use std::fmt;
use std::io;
use std::time::Duration;

/// What to ask of the system for the control thread.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RtOptions {
    /// SCHED_FIFO priority, 1–99.
    pub priority: Option<u8>,
    /// Pin the thread to this CPU.
    pub cpu: Option<usize>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page faults to disk in the loop.
    pub lock_memory: bool,
}

/// One setup step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtStep {
    /// SCHED_FIFO at this priority (1–99).
    Priority(u8),
    /// Affinity to this CPU.
    Cpu(usize),
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    LockMemory,
}

impl fmt::Display for RtStep {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RtStep::Priority(p) => write!(f, "SCHED_FIFO priority {p}"),
            RtStep::Cpu(cpu) => write!(f, "affinity to CPU {cpu}"),
            RtStep::LockMemory => f.write_str("mlockall"),
        }
    }
}

/// A step that did not happen, with the OS's reason and what would make it work.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtWarning {
    /// The step that failed.
    pub step: RtStep,
    /// The OS's error number (`errno`).
    pub errno: i32,
    /// What would make the step work, ending in "continuing without".
    pub hint: &'static str,
}

impl RtWarning {
    fn new(step: RtStep, errno: i32) -> RtWarning {
        RtWarning { step, errno, hint: hint(step, errno) }
    }

    /// The errno's text, e.g. "Operation not permitted (os error 1)".
    #[must_use]
    pub fn error_text(&self) -> String {
        io::Error::from_raw_os_error(self.errno).to_string()
    }

    /// Whether the step failed for lack of privilege or limits (EPERM, or ENOMEM/EAGAIN from
    /// mlockall under a memlock limit), as opposed to a bad value.
    #[must_use]
    pub fn is_permission(&self) -> bool {
        match self.step {
            RtStep::LockMemory => {
                matches!(self.errno, libc::EPERM | libc::ENOMEM | libc::EAGAIN)
            }
            RtStep::Priority(_) | RtStep::Cpu(_) => self.errno == libc::EPERM,
        }
    }
}

impl fmt::Display for RtWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}; {}", self.step, self.error_text(), self.hint)
    }
}

fn hint(step: RtStep, errno: i32) -> &'static str {
    match (step, errno) {
        (RtStep::Priority(_), libc::EPERM) => {
            "needs CAP_SYS_NICE or an rtprio limit in /etc/security/limits.conf \
             (LimitRTPRIO= under systemd); continuing without"
        }
        (RtStep::Priority(_), libc::EINVAL) => "SCHED_FIFO priorities are 1–99; continuing without",
        (RtStep::Cpu(_), libc::EINVAL) => {
            "no such CPU is available to this process (see nproc and the cgroup's cpuset); \
             continuing without"
        }
        (RtStep::LockMemory, libc::EPERM | libc::ENOMEM | libc::EAGAIN) => {
            "needs CAP_IPC_LOCK or a memlock limit (LimitMEMLOCK=infinity under systemd, \
             memlock in /etc/security/limits.conf); continuing without"
        }
        _ => "continuing without",
    }
}

/// What [`apply`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtReport {
    /// The steps that took effect.
    pub applied: Vec<RtStep>,
    /// The steps that did not, with why.
    pub warnings: Vec<RtWarning>,
}

impl RtReport {
    /// Nothing was asked for.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.applied.is_empty() && self.warnings.is_empty()
    }

    fn record(&mut self, step: RtStep, result: Result<(), i32>) {
        match result {
            Ok(()) => self.applied.push(step),
            Err(errno) => self.warnings.push(RtWarning::new(step, errno)),
        }
    }
}

/// Applies `opts` to the calling thread (memory locking applies to the whole process).
/// Never fails: a step that is not permitted is reported as a warning.
pub fn apply(opts: &RtOptions) -> RtReport {
    let mut report = RtReport::default();
    if opts.lock_memory {
        report.record(RtStep::LockMemory, lock_memory());
    }
    if let Some(cpu) = opts.cpu {
        report.record(RtStep::Cpu(cpu), pin_to_cpu(cpu));
    }
    if let Some(priority) = opts.priority {
        report.record(RtStep::Priority(priority), set_fifo_priority(priority));
    }
    report
}

fn errno() -> i32 {
    io::Error::last_os_error().raw_os_error().unwrap_or(libc::EIO)
}

fn lock_memory() -> Result<(), i32> {
    // SAFETY: mlockall takes flags only.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 { Ok(()) } else { Err(errno()) }
}

fn pin_to_cpu(cpu: usize) -> Result<(), i32> {
    // CPU_SET indexes a fixed-size bit array: refuse what it cannot hold.
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(libc::EINVAL);
    }
    // SAFETY: cpu_set_t is plain bits (all-zero is the empty set); CPU_SET is in bounds (checked
    // above); pid 0 is the calling thread.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 { Ok(()) } else { Err(errno()) }
}

/// Puts the calling thread under `SCHED_FIFO` at `priority`; the error number when refused.
pub(crate) fn set_fifo_priority(priority: u8) -> Result<(), i32> {
    // SAFETY: these take a policy and return a number.
    let (min, max) = unsafe {
        (libc::sched_get_priority_min(libc::SCHED_FIFO), libc::sched_get_priority_max(libc::SCHED_FIFO))
    };
    let priority = i32::from(priority);
    if priority < min.max(1) || priority > max {
        return Err(libc::EINVAL);
    }
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: `param` is a valid sched_param; pthread_self() is the calling thread. Returns the
    // error number rather than setting errno.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 { Ok(()) } else { Err(rc) }
}

/// Puts the calling thread back on the normal scheduler if it runs under a real-time policy.
///
/// New threads inherit their creator's policy and priority, so a helper thread spawned after
/// [`apply`] would compete with the control loop at its priority; helpers call this first.
/// Lowering needs no privilege.
pub fn demote_current_thread() {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: both out-pointers are valid; pthread_self() is the calling thread.
    unsafe {
        if libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) == 0
            && (policy == libc::SCHED_FIFO || policy == libc::SCHED_RR)
        {
            let normal = libc::sched_param { sched_priority: 0 };
            libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &normal);
        }
    }
}

/// The calling thread's scheduling policy and priority.
#[cfg(test)]
fn current_policy() -> (i32, i32) {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as in demote_current_thread.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    assert_eq!(rc, 0);
    (policy, param.sched_priority)
}

/// Now on CLOCK_MONOTONIC (the clock [`sleep_until_monotonic`] sleeps on).
#[must_use]
pub fn monotonic_now() -> Duration {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid timespec to write; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    Duration::new(u64::try_from(ts.tv_sec).unwrap_or(0), u32::try_from(ts.tv_nsec).unwrap_or(0))
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline` (as [`monotonic_now`] counts it). An absolute
/// deadline does not drift by the time spent computing between sleeps; a deadline already
/// passed returns at once. Interrupted sleeps resume.
pub fn sleep_until_monotonic(deadline: Duration) {
    let ts = libc::timespec {
        tv_sec: libc::time_t::try_from(deadline.as_secs()).unwrap_or(libc::time_t::MAX),
        // Below 10⁹, so it fits any c_long.
        tv_nsec: deadline.subsec_nanos() as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; with TIMER_ABSTIME no remainder is written.
        let rc = unsafe {
            libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut())
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_options_do_nothing() {
        let report = apply(&RtOptions::default());
        assert!(report.is_empty(), "{report:?}");
    }

    /// What the kernel says to SCHED_FIFO at `priority` for a fresh thread, asked with the
    /// system call itself (not through `apply`'s pthread path), and the policy it then reports.
    fn kernel_allows_fifo(priority: i32) -> Result<(i32, i32), i32> {
        std::thread::spawn(move || {
            let param = libc::sched_param { sched_priority: priority };
            // SAFETY: `param` is valid; pid 0 is the calling thread, which ends right after.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
                return Err(errno());
            }
            let mut got = libc::sched_param { sched_priority: 0 };
            // SAFETY: `got` is a valid out-pointer for the calling thread's parameters.
            let policy = unsafe { libc::sched_getscheduler(0) };
            assert_eq!(unsafe { libc::sched_getparam(0, &mut got) }, 0);
            Ok((policy, got.sched_priority))
        })
        .join()
        .unwrap()
    }

    #[test]
    fn fifo_priority_is_applied_exactly_when_the_kernel_allows_it() {
        // On a thread of its own, so no test thread is left running at SCHED_FIFO.
        let (report, policy) = std::thread::spawn(|| {
            let report = apply(&RtOptions { priority: Some(50), ..RtOptions::default() });
            (report, current_policy())
        })
        .join()
        .unwrap();
        match kernel_allows_fifo(50) {
            Ok(granted) => {
                assert_eq!(granted, (libc::SCHED_FIFO, 50));
                assert_eq!(report.applied, [RtStep::Priority(50)], "{report:?}");
                assert!(report.warnings.is_empty(), "{report:?}");
                assert_eq!(policy, (libc::SCHED_FIFO, 50), "the thread runs at what was applied");
            }
            Err(e) => {
                assert!(report.applied.is_empty(), "the kernel refused ({e}), yet {report:?}");
                assert_eq!(report.warnings, [RtWarning::new(RtStep::Priority(50), e)]);
                assert_eq!(policy.0, libc::SCHED_OTHER);
                let w = &report.warnings[0];
                assert_eq!(w.is_permission(), e == libc::EPERM, "{w}");
                let text = w.to_string();
                assert!(text.starts_with("SCHED_FIFO priority 50: "), "{text}");
                if e == libc::EPERM {
                    assert!(text.contains("CAP_SYS_NICE"), "{text}");
                }
            }
        }
    }

    #[test]
    fn helper_threads_leave_an_inherited_fifo_priority() {
        std::thread::spawn(|| {
            let report = apply(&RtOptions { priority: Some(10), ..RtOptions::default() });
            let inherited = report.applied == [RtStep::Priority(10)];
            assert_eq!(inherited, kernel_allows_fifo(10).is_ok(), "{report:?}");
            std::thread::spawn(move || {
                if inherited {
                    assert_eq!(current_policy(), (libc::SCHED_FIFO, 10));
                }
                demote_current_thread();
                assert_eq!(current_policy(), (libc::SCHED_OTHER, 0));
            })
            .join()
            .unwrap();
        })
        .join()
        .unwrap();
    }

    #[test]
    fn out_of_range_priority_and_cpu_are_warnings() {
        let report = std::thread::spawn(|| {
            apply(&RtOptions { priority: Some(0), cpu: Some(100_000), lock_memory: false })
        })
        .join()
        .unwrap();
        assert!(report.applied.is_empty(), "{report:?}");
        assert_eq!(
            report.warnings,
            vec![
                RtWarning::new(RtStep::Cpu(100_000), libc::EINVAL),
                RtWarning::new(RtStep::Priority(0), libc::EINVAL),
            ]
        );
        assert_eq!(
            report.warnings[1].to_string(),
            format!(
                "SCHED_FIFO priority 0: {}; SCHED_FIFO priorities are 1–99; continuing without",
                io::Error::from_raw_os_error(libc::EINVAL)
            )
        );
    }

    #[test]
    fn pinning_to_cpu_0_is_applied_exactly_when_the_kernel_allows_it() {
        let (report, on) = std::thread::spawn(|| {
            let report = apply(&RtOptions { cpu: Some(0), ..RtOptions::default() });
            // SAFETY: `set` is a valid cpu_set_t out-pointer of the size given.
            let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
            let rc = unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
            assert_eq!(rc, 0);
            let on: Vec<usize> =
                (0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect();
            (report, on)
        })
        .join()
        .unwrap();
        // The kernel allows CPU 0 when it is in the process's allowed set (cgroups may leave it out).
        let allowed = std::fs::read_to_string("/proc/self/status")
            .unwrap()
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .map(|list| list.trim().split(',').any(|r| r.split('-').next().unwrap().trim() == "0"))
            .unwrap();
        if allowed {
            assert_eq!(report.applied, [RtStep::Cpu(0)], "{report:?}");
            assert!(report.warnings.is_empty(), "{report:?}");
            assert_eq!(on, [0], "the thread runs on CPU 0 alone");
        } else {
            assert!(report.applied.is_empty(), "{report:?}");
            assert_eq!(report.warnings, [RtWarning::new(RtStep::Cpu(0), libc::EINVAL)]);
        }
    }

    #[test]
    fn memory_lock_warning_names_the_limit() {
        // mlockall itself is not called here: MCL_FUTURE would lock the whole test process.
        let w = RtWarning::new(RtStep::LockMemory, libc::ENOMEM);
        assert!(w.is_permission());
        let text = w.to_string();
        assert!(text.starts_with("mlockall: "), "{text}");
        assert!(text.contains("LimitMEMLOCK=infinity"), "{text}");
    }

    #[test]
    fn sleep_until_monotonic_never_wakes_early() {
        let deadline = monotonic_now() + Duration::from_millis(2);
        sleep_until_monotonic(deadline);
        assert!(monotonic_now() >= deadline);
        // A deadline in the past returns.
        sleep_until_monotonic(Duration::ZERO);
        let later = monotonic_now();
        assert!(later >= deadline);
    }
}
