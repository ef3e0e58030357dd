//! The control loop on the real clock at 1 kHz against the in-process simulator: wire-time model
//! off, then on at 4 Mbps (replies take their real wire time). Reports lateness and overruns.
//! Also times the tick alone (the pure `Controller::tick`, no bus), and the ticks in which a
//! reflex triggers and plans its withdrawal, at 1 kHz on perfect servos.
//!
//! `cargo bench --bench loop` (FLINCH_BENCH_SECONDS sets each real-clock run's length, default
//! 60; 0 skips them; FLINCH_BENCH_RUNS the repeats of each trigger-tick run, default 5).

use std::sync::Arc;
use std::time::Instant;

use flinch::behavior::reflex::ReflexSettings;
use flinch::behavior::{MainMotion, MotionSpec};
use flinch::config::scenario::Scenario;
use flinch::proximity::{ProximityModel, ProximitySettings};
use flinch::runtime::daemon::{Backend, DaemonOptions, run_daemon};
use flinch::runtime::run::controller_for;
use flinch::servo::Reading;
use flinch::servo::sim::SimOptions;
use flinch::tick::{Controller, Measured};

#[path = "../tests/hazard_scene.rs"]
#[allow(dead_code, reason = "the scene is shared; its walk sampler is not needed here")]
mod hazard_scene;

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

/// Each tick's compute, best of `runs` identical runs (the clock is simulated, so tick `k` does
/// the same work every run), with the ticks in which a reflex triggered, planned or started
/// withdrawing.
fn tick_times(
    mut build: impl FnMut() -> Controller,
    rest: &[Reading],
    dt: f64,
    ticks: u32,
    runs: usize,
) -> (Vec<u64>, Vec<usize>) {
    let mut best = vec![u64::MAX; ticks as usize];
    let mut planned = Vec::new();
    for run in 0..runs {
        let mut c = build();
        let mut r = rest.to_vec();
        let (mut records, mut active) = (0, false);
        for k in 0..ticks {
            // A plan that did not fit its tick goes on in this one.
            let planning = c.reflexes().is_planning();
            let start = Instant::now();
            let out = c.tick(f64::from(k) * dt, Measured { readings: &r, ok: true });
            let ns = start.elapsed().as_nanos() as u64;
            for (reading, g) in r.iter_mut().zip(out.goals) {
                if let Some(g) = g {
                    reading.ticks = *g;
                }
            }
            best[k as usize] = best[k as usize].min(ns);
            let (n, a) = (c.reflexes().records().len(), c.reflexes().is_active());
            if run == 0 && (n > records || (a && !active) || planning) {
                planned.push(k as usize);
            }
            (records, active) = (n, a);
        }
    }
    (best, planned)
}

/// The ticks in which reflexes trigger and plan, at 1 kHz: reflex scenarios, and the proximity
/// benchmark's scene (a 5,000-triangle torus around the right wrist) under the walk with
/// zero-latency reflexes.
fn trigger_ticks() {
    let runs: usize = std::env::var("FLINCH_BENCH_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
    println!("reflex trigger ticks at 1 kHz, perfect servos, best of {runs} runs per tick");
    println!(
        "{:<24} {:>6} {:>8} {:>10} {:>14} {:>14} {:>12}",
        "scenario", "ticks", "plans", "p50 µs", "plan p50 µs", "plan max µs", "max µs"
    );
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenarios");
    let rest = |p: &flinch::puppet::Puppet| -> Vec<Reading> {
        p.servos.iter().map(|s| Reading { ticks: s.offset_ticks, alert: false }).collect()
    };
    type Build = Box<dyn FnMut() -> Controller>;
    let mut cases: Vec<(String, Build, Vec<Reading>, u32)> = Vec::new();
    for name in
        ["touch-heat-static", "walk-into-heat", "walk-into-heat-midline", "knee-bump", "moving-hazard"]
    {
        let mut scenario = Scenario::load(&dir.join(format!("{name}.toml")), None).expect("scenario");
        scenario.settings.rate_hz = 1000.0;
        let ticks = (scenario.duration_s * 1000.0) as u32;
        let r = rest(&scenario.puppet);
        cases.push((name.into(), Box::new(move || controller_for(&scenario).expect("controller")), r, ticks));
    }
    let base = Scenario::default_scenario(None).expect("default scenario");
    let mut settings = base.settings.clone();
    settings.rate_hz = 1000.0;
    let config = Arc::new(base.puppet.clone());
    let r = rest(&config);
    let walk = MotionSpec::Walk { period_s: 1.1, stride: 1.0, arm_swing: 1.5, phase_deg: 0.0 };
    cases.push((
        "torus scene, walk".into(),
        Box::new(move || {
            let proximity =
                ProximityModel::new(&config, hazard_scene::scene(&config), ProximitySettings::default())
                    .expect("the model");
            Controller::with_layers(
                config.clone(),
                &settings,
                MainMotion::new(&walk, &config),
                proximity,
                ReflexSettings::defaults(config.body.scale()),
                None,
            )
        }),
        r,
        4000,
    ));
    for (label, build, rest, ticks) in &mut cases {
        let (best, planned) = tick_times(build, rest, 0.001, *ticks, runs);
        let us = |ns: u64| ns as f64 / 1e3;
        let p50 = |mut v: Vec<u64>| {
            v.sort_unstable();
            v.get(v.len() / 2).copied().unwrap_or(0)
        };
        let plan: Vec<u64> = planned.iter().map(|&k| best[k]).collect();
        println!(
            "{label:<24} {:>6} {:>8} {:>10.1} {:>14.1} {:>14.1} {:>12.1}",
            best.len(),
            planned.len(),
            us(p50(best.clone())),
            us(p50(plan.clone())),
            us(plan.iter().copied().max().unwrap_or(0)),
            us(best.iter().copied().max().unwrap_or(0)),
        );
    }
}

fn main() {
    let seconds: f64 =
        std::env::var("FLINCH_BENCH_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(60.0);
    let base = Scenario::default_scenario(None).expect("default scenario");
    tick_alone(&base);
    trigger_ticks();
    if seconds <= 0.0 {
        return;
    }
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
            signals: false,
            ..DaemonOptions::default()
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
