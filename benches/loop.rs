//! The control loop on the real clock at 1 kHz against the in-process simulator: wire-time model
//! off, then on at 4 Mbps (replies take their real wire time). Reports lateness and overruns.
//! Also times the tick alone (the pure `Controller::tick`, no bus).
//!
//! `cargo bench --bench loop` (FLINCH_BENCH_SECONDS sets each run's length, default 60).

use std::sync::Arc;
use std::time::Instant;

use flinch::behavior::MainMotion;
use flinch::config::scenario::Scenario;
use flinch::runtime::daemon::{Backend, DaemonOptions, run_daemon};
use flinch::servo::Reading;
use flinch::servo::sim::SimOptions;
use flinch::tick::{Controller, Measured};

fn tick_alone(scenario: &Scenario) {
    let config = Arc::new(scenario.puppet.clone());
    let mut c =
        Controller::new(config.clone(), &scenario.settings, MainMotion::new(&scenario.motion, &config));
    let readings: Vec<Reading> =
        config.servos.iter().map(|s| Reading { ticks: s.offset_ticks, alert: false }).collect();
    let dt = 0.001;
    for k in 0..1000 {
        c.tick(f64::from(k) * dt, Measured { readings: &readings, ok: true });
    }
    let n = 200_000;
    let start = Instant::now();
    for k in 0..n {
        let out = c.tick(1.0 + f64::from(k) * dt, Measured { readings: &readings, ok: true });
        std::hint::black_box(out.goals);
    }
    let ns = start.elapsed().as_secs_f64() * 1e9 / f64::from(n);
    println!("tick alone (walk, {} servos): {ns:.0} ns per tick", config.servos.len());
}

fn main() {
    let seconds: f64 =
        std::env::var("FLINCH_BENCH_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(60.0);
    let base = Scenario::default_scenario(None).expect("default scenario");
    tick_alone(&base);
    println!(
        "real-clock loop at 1 kHz for {seconds} s, in-process simulator, {} servos",
        base.puppet.servos.len()
    );
    println!(
        "{:<24} {:>8} {:>10} {:>10} {:>10} {:>9} {:>12} {:>12}",
        "case", "ticks", "p50 µs", "p99 µs", "max µs", "overruns", "failed reads", "read p50 µs"
    );
    for (label, wire, baud) in
        [("wire time off", false, 1_000_000), ("wire time on, 4 Mbps", true, 4_000_000)]
    {
        let mut scenario = base.clone();
        scenario.settings.rate_hz = 1000.0;
        scenario.settings.buses[0].baud_rate = baud;
        let dir = std::env::temp_dir().join(format!("flinch-bench-loop-{}-{}", std::process::id(), wire));
        let options = DaemonOptions {
            duration_s: Some(seconds),
            log_dir: Some(dir.clone()),
            socket: false,
            socket_dir: None,
            signals: false,
            force: false,
            foxglove: None,
        };
        let backend = Backend::Sim {
            fast: false,
            options: Box::new(SimOptions { wire_time: wire, ..SimOptions::default() }),
        };
        let report = run_daemon(&scenario, &backend, &options, &mut |_: &str| {}).expect("run");
        let s = &report.summary;
        println!(
            "{label:<24} {:>8} {:>10.1} {:>10.1} {:>10.1} {:>9} {:>12} {:>12.1}",
            report.ticks,
            s.lateness_us.p50,
            s.lateness_us.p99,
            s.lateness_us.max,
            report.overruns,
            s.failed_reads,
            s.phase_us.read.p50
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
