//! The tick allocates nothing, and faults on the bus are tolerated without a goal from a failed
//! read; the servos' Bus Watchdog stops them when flinch dies.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::alloc_count::allocations_during;
use crate::support::{SimServer, root, temp_dir};
use flinch::behavior::MainMotion;
use flinch::behavior::{Interpolation, KeyframeSpec, MotionSpec};
use flinch::config::PuppetFile;
use flinch::puppet::Puppet;
use flinch::servo::Reading;
use flinch::tick::{Controller, Measured};

fn readings(config: &Puppet) -> Vec<Reading> {
    config.servos.iter().map(|s| Reading { ticks: s.offset_ticks + 37, alert: false }).collect()
}

#[test]
fn the_tick_allocates_nothing() {
    let PuppetFile { puppet, settings } = PuppetFile::default_puppet(None).unwrap();
    let config = Arc::new(puppet);
    let clip = MotionSpec::Clip {
        interpolation: Interpolation::Cubic,
        looping: true,
        keyframe: (0..4)
            .map(|k| KeyframeSpec {
                t_s: f64::from(k) * 0.5,
                joints_deg: [
                    ("l_elbow".to_owned(), vec![f64::from(k) * 20.0]),
                    ("r_knee".to_owned(), vec![30.0]),
                ]
                .into(),
            })
            .collect(),
    };
    for spec in [
        MotionSpec::Walk { period_s: 1.0, stride: 1.0, arm_swing: 1.0, phase_deg: 0.0 },
        clip,
        MotionSpec::Rest {},
    ] {
        let mut c = Controller::new(config.clone(), &settings, MainMotion::new(&spec, &config));
        let r = readings(&config);
        let dt = settings.period_s();
        // Warm up (the first good read starts the ramp).
        for k in 0..10 {
            c.tick(f64::from(k) * dt, Measured { readings: &r, ok: true });
        }
        let n = allocations_during(|| {
            for k in 10..2000 {
                let ok = k % 97 != 0; // an occasional failed read too
                let out = c.tick(f64::from(k) * dt, Measured { readings: &r, ok });
                std::hint::black_box(out.goals);
            }
            c.estop();
            c.tick(20.0, Measured { readings: &r, ok: true });
            c.reset();
            c.begin_shutdown(20.01, flinch::tick::ShutdownReason::Signal);
            for k in 0..300 {
                c.tick(20.02 + f64::from(k) * dt, Measured { readings: &r, ok: true });
            }
        });
        assert_eq!(n, 0, "{spec:?}: the tick allocated {n} times");
    }
    // The counter works.
    assert!(allocations_during(|| drop(std::hint::black_box(vec![1u8; 16]))) > 0);
}

fn csv_rows(path: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(str::to_owned).collect();
    (header, lines.map(|l| l.split(',').map(str::to_owned).collect()).collect())
}

#[test]
fn bus_faults_are_tolerated_and_never_become_goals() {
    let dir = temp_dir("faults");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_flinch"))
        .args([
            "run",
            "--fast",
            "--no-socket",
            "--duration",
            "6",
            "--faults",
            "timeout=0.03,crc=0.02,garbage=0.02,alert=5@3s",
            "--log",
        ])
        .arg(&dir)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let faults = &summary["faults"];
    let failed = summary["failed_reads"].as_u64().unwrap();
    assert!(failed > 5, "faults were injected: {summary}");
    assert!(faults["alert"].as_u64().unwrap() >= 1, "{faults}");
    assert_eq!(summary["shutdown"]["reason"], "completed");
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let (header, rows) = csv_rows(&dir.join("trajectory.csv"));
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (tick, behaviors) = (col("tick"), col("behaviors"));
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row[tick].parse::<usize>().unwrap(), k);
    }
    // Goals stay in the limits through every fault.
    for s in &config.servos {
        let (low, high) = s.limit_ticks();
        let g = col(&format!("goal_{}", s.id));
        for row in &rows {
            if let Ok(goal) = row[g].parse::<i64>() {
                assert!((low..=high).contains(&goal), "servo {} goal {goal}", s.id);
            }
        }
    }
    // Servo 5's overload alert at 3 s made it limp (no goals), while the others carried on.
    let g5 = col("goal_5");
    let g6 = col("goal_6");
    let t_col = col("t_s");
    let after: Vec<&Vec<String>> = rows
        .iter()
        .filter(|r| r[t_col].parse::<f64>().unwrap() > 3.2 && !r[behaviors].contains("shutdown"))
        .collect();
    assert!(!after.is_empty());
    assert!(after.iter().all(|r| r[g5].is_empty()), "servo 5 got goals after its alert");
    assert!(after.iter().all(|r| !r[g6].is_empty()), "servo 6 lost its goals");
    assert!(rows.iter().any(|r| r[behaviors].contains("walk")));
}

#[test]
fn the_bus_watchdog_stops_the_servos_when_flinch_dies() {
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let sim = SimServer::start(&[]);
    let dir = temp_dir("watchdog");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_flinch"))
        .args(["run", "--sim-pty", sim.path.to_str().unwrap(), "--duration", "60", "--no-socket", "--log"])
        .arg(&dir)
        .current_dir(root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::fs::read_to_string(dir.join("trajectory.csv")).map(|t| t.lines().count()).unwrap_or(0) < 100 {
        assert!(Instant::now() < deadline, "the run did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().unwrap(); // SIGKILL: no shutdown ramp, no torque off
    child.wait().unwrap();
    // The default Bus Watchdog is 200 ms; give it time to expire.
    std::thread::sleep(Duration::from_millis(600));
    let settings = PuppetFile::default_puppet(None).unwrap().settings;
    let mut bus = flinch::runtime::daemon::open_port(&sim.path, &config.servos, &settings.bus).unwrap();
    bus.set_read_timeout(Duration::from_millis(50)).unwrap();
    use flinch::servo::bus::{Bus, Registers};
    for s in &config.servos {
        let wd = bus.read(s.id, flinch::servo::reg::BUS_WATCHDOG).unwrap();
        assert_eq!(wd, 0xFF, "servo {}'s watchdog has expired (it stopped by itself)", s.id);
        let torque = bus.read(s.id, flinch::servo::reg::TORQUE_ENABLE).unwrap();
        assert_eq!(torque, 1, "a watchdog stop holds position with torque on");
    }
    let moving = bus.read(1, flinch::servo::reg::MOVING).unwrap();
    assert_eq!(moving, 0);
}

#[test]
fn reflexes_plan_and_run_without_allocating() {
    use flinch::config::scenario::Scenario;
    use flinch::proximity::ProximitySettings;
    let mut scenario = Scenario::load(&root().join("config/scenarios/touch-heat-static.toml"), None).unwrap();
    scenario.reflex.latency = None;
    scenario.reflex.latency_ms = Some(0.0);
    let config = Arc::new(scenario.puppet.clone());
    let proximity = scenario.proximity_model(ProximitySettings::default()).unwrap();
    let mut c = Controller::with_layers(
        config.clone(),
        &scenario.settings,
        MainMotion::new(&scenario.motion, &config),
        proximity,
        scenario.reflex_settings(),
        None,
    );
    let n = run_perfect(&mut c, &config, scenario.settings.period_s(), 10, 500, |_, _| {});
    assert!(!c.reflexes().records().is_empty(), "the hand reached the kettle and withdrew");
    assert_eq!(n, 0, "the tick allocated {n} times while reflexes triggered, planned and ran");
}

/// Runs `ticks` ticks of a controller on perfect servos (each reading is the previous goal),
/// counting allocations after the first `warmup`.
fn run_perfect(
    c: &mut Controller,
    config: &Puppet,
    dt: f64,
    warmup: u32,
    ticks: u32,
    mut between: impl FnMut(&mut Controller, u32),
) -> u64 {
    let mut r: Vec<Reading> =
        config.servos.iter().map(|s| Reading { ticks: s.offset_ticks, alert: false }).collect();
    let step = |c: &mut Controller, k: u32, r: &mut Vec<Reading>| {
        let out = c.tick(f64::from(k) * dt, Measured { readings: r, ok: true });
        for (reading, g) in r.iter_mut().zip(out.goals) {
            if let Some(g) = g {
                reading.ticks = *g;
            }
        }
    };
    for k in 0..warmup {
        step(c, k, &mut r);
    }
    allocations_during(|| {
        for k in warmup..ticks {
            between(c, k);
            step(c, k, &mut r);
        }
    })
}

#[test]
fn idle_behaviours_plan_and_run_without_allocating_and_start_on_demand() {
    use flinch::behavior::idle::{IdleKind, IdleSettings, Side};

    use flinch::config::scenario::Scenario;
    use flinch::proximity::ProximitySettings;
    let scenario = Scenario::load(&root().join("config/scenarios/idle-nervous.toml"), None).unwrap();
    let config = Arc::new(scenario.puppet.clone());
    let proximity = scenario.proximity_model(ProximitySettings::default()).unwrap();
    let settings = IdleSettings::from_personality(scenario.personality.as_ref().unwrap(), scenario.seed);
    let mut c = Controller::with_layers(
        config.clone(),
        &scenario.settings,
        MainMotion::new(&scenario.motion, &config),
        proximity,
        scenario.reflex_settings(),
        Some(settings),
    );
    let mut triggered = None;
    let dt = scenario.settings.period_s();
    let n = run_perfect(&mut c, &config, dt, 50, 6000, |c, k| {
        // Ask for a scratch with the left hand once nothing runs.
        if triggered.is_none()
            && k > 100
            && c.behaviors() == flinch::tick::Behaviors::REST
            && c.trigger_idle(IdleKind::Scratch, Some(Side::Left)).is_ok()
        {
            triggered = Some(k);
        }
    });
    let records = c.idle().unwrap().records();
    assert!(records.len() >= 5, "{records:?}");
    assert!(
        records.iter().any(|r| r.kind == IdleKind::Scratch)
            && records.iter().any(|r| r.kind == IdleKind::WeightShift),
        "{records:?}"
    );
    assert_eq!(n, 0, "the tick allocated {n} times while idle behaviours planned and ran");
    let k = triggered.expect("a moment with nothing running came");
    let asked = records.iter().find(|r| r.on_demand).expect("the triggered scratch ran");
    assert_eq!(asked.kind, IdleKind::Scratch);
    assert_eq!(asked.side, Side::Left);
    assert!((asked.t_s - f64::from(k) * dt).abs() < 0.5, "{asked:?} asked at tick {k}");
    // A second request while one runs is refused, with the reason.
    let running = c.idle().unwrap().running().is_some();
    assert!(!running || c.trigger_idle(IdleKind::WeightShift, None).is_err());
}

#[test]
fn a_hazard_set_built_elsewhere_swaps_in_without_allocating() {
    use flinch::proximity::HazardKind;
    use flinch::proximity::{Hazard, HazardId, HazardSet, HazardShape, distance::Sphere};
    let PuppetFile { puppet, settings } = PuppetFile::default_puppet(None).unwrap();
    let config = Arc::new(puppet);
    let mut c = Controller::new(config.clone(), &settings, MainMotion::new(&MotionSpec::Rest {}, &config));
    // 200 hazards around the right hand, built off the loop (as the control socket does).
    let set = |offset: f64| {
        let hazards = (0..200u32)
            .map(|k| {
                let center = glam::DVec3::new(-0.3 + 0.002 * f64::from(k), 1.0, 0.2 + offset);
                let shape = HazardShape::Sphere(Sphere { center, radius_m: 0.03 });
                (HazardId(k), Hazard::new(format!("h{k}"), HazardKind::Heat, 0.5, 0.02, shape))
            })
            .collect();
        Box::new(HazardSet::build(hazards, 0))
    };
    let (first, second) = (set(0.0), set(0.05));
    let r = readings(&config);
    for k in 0..20 {
        c.tick(f64::from(k) * 0.01, Measured { readings: &r, ok: true });
    }
    let mut old = Vec::with_capacity(2);
    let n = allocations_during(|| {
        old.push(c.swap_hazards(first));
        for k in 20..40 {
            c.tick(f64::from(k) * 0.01, Measured { readings: &r, ok: true });
        }
        old.push(c.swap_hazards(second));
        for k in 40..60 {
            c.tick(f64::from(k) * 0.01, Measured { readings: &r, ok: true });
        }
    });
    assert_eq!(n, 0, "swapping in and ticking with 200 hazards allocated {n} times");
    assert_eq!(c.proximity().hazards().count(), 200);
    assert!(c.proximity().min_distance_m().is_some(), "the hazards are in sensing range");
}
