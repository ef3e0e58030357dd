//! The tick allocates nothing, and faults on the bus are tolerated without a goal from a failed
//! read; the servos' Bus Watchdog stops them when flinch dies.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::alloc_count::allocations_during;
use crate::runs::{Run, shipped};
use crate::support::{Csv, SimServer, root, run_fast, summary, temp_dir};
use flinch::behavior::MainMotion;
use flinch::behavior::{Interpolation, KeyframeSpec, MotionSpec};
use flinch::config::PuppetFile;
use flinch::puppet::Puppet;
use flinch::runtime::run::controller_for;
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

/// A 6 s `--fast` run of the default scenario with `faults`: its summary and trajectory.
fn default_run(name: &str, faults: &str) -> (serde_json::Value, Csv) {
    let dir = temp_dir(name);
    let mut args = vec!["--duration", "6"];
    if !faults.is_empty() {
        args.extend(["--faults", faults]);
    }
    let out = run_fast(&dir, &args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    (summary(&dir), Csv::read(&dir.join("trajectory.csv")))
}

/// A failed read keeps the last estimate, and goals come from the behaviours, so every goal of
/// a run with failed and corrupted reads is the goal of the same tick without them: compared
/// tick by tick with a fault-free run, except servo 5, limp from its overload alert on (the
/// alert policy), and any fault hold (the read-failure policy; its goals hold still).
#[test]
fn bus_faults_are_tolerated_and_never_become_goals() {
    let (clean_summary, clean) = default_run("faults-none", "");
    let (summary, faulty) = default_run("faults", "timeout=0.03,crc=0.02,garbage=0.02,alert=5@3s");
    let (header, rows, clean_header, clean) = (&faulty.header, &faulty.rows, &clean.header, &clean.rows);
    assert_eq!(clean_summary["failed_reads"], 0);
    let failed = summary["failed_reads"].as_u64().unwrap();
    assert!(failed > 20, "faults were injected: {summary}");
    assert!(summary["faults"]["alert"].as_u64().unwrap() >= 1, "{}", summary["faults"]);
    assert_eq!(summary["shutdown"]["reason"], "completed");
    assert_eq!(header, clean_header);
    assert_eq!(rows.len(), clean.len(), "both runs last the same ticks");
    let col = |name: &str| faulty.col(name);
    let (tick, behaviors, read_ok) = (col("tick"), col("behaviors"), col("read_ok"));
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let goal_cols: Vec<(u8, usize)> =
        config.servos.iter().map(|s| (s.id, col(&format!("goal_{}", s.id)))).collect();
    let alert_tick = summary["fault_events"]["events"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["kind"] == "alert")
        .and_then(|e| e["tick"].as_u64())
        .expect("the alert is in the fault log") as usize;
    let (mut failed_rows, mut compared, mut held) = (0, 0, 0);
    let mut hold_goals: Option<Vec<String>> = None;
    for (k, (row, want)) in rows.iter().zip(clean).enumerate() {
        assert_eq!(row[tick].parse::<usize>().unwrap(), k);
        if row[read_ok] == "0" {
            failed_rows += 1;
        }
        let goals: Vec<String> = goal_cols.iter().map(|&(_, c)| row[c].clone()).collect();
        if row[behaviors].contains("fault_hold") {
            // Holding: the goals of the tick before the hold, unchanged.
            let first = hold_goals
                .get_or_insert_with(|| goal_cols.iter().map(|&(_, c)| rows[k - 1][c].clone()).collect());
            assert_eq!(&goals, first, "tick {k}: goals moved in a fault hold");
            held += 1;
            continue;
        }
        assert!(hold_goals.is_none(), "tick {k}: after a fault hold the run is no longer comparable");
        for &(id, c) in &goal_cols {
            if id == 5 && k >= alert_tick {
                assert_eq!(row[c], "", "tick {k}: servo 5 got a goal after its alert (tick {alert_tick})");
            } else {
                assert_eq!(
                    row[c], want[c],
                    "tick {k} (read_ok {}): servo {id}'s goal differs from the fault-free run's",
                    row[read_ok]
                );
                compared += 1;
            }
        }
    }
    // The failed reads were in the compared ticks, not only in a hold.
    assert!(failed_rows > 20, "{failed_rows} ticks with a failed read");
    // And inside the limits, every one of them.
    for (s, &(_, c)) in config.servos.iter().zip(&goal_cols) {
        let (low, high) = s.limit_ticks();
        for row in rows.iter().filter(|r| !r[c].is_empty()) {
            let goal: i64 = row[c].parse().unwrap();
            assert!((low..=high).contains(&goal), "servo {} goal {goal} outside {low}..={high}", s.id);
        }
    }
    assert!(rows.iter().any(|r| r[behaviors].contains("walk")));
    eprintln!("{compared} goals equal the fault-free run's; {failed_rows} ticks read nothing; {held} held");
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
    let mut bus = flinch::runtime::daemon::open_port(&sim.path, &config.servos, &settings.buses[0]).unwrap();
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

/// Goals of a controller for `run`'s scenario fed its recorded readings at its recorded times
/// until the shutdown, with the ticks in `failed` marked as failed reads whose buffer holds
/// `garbage(k)` (`None`: those ticks get the last good reading again, marked good).
fn replay(
    run: &Run,
    failed: &dyn Fn(usize) -> bool,
    garbage: Option<&dyn Fn(usize) -> Vec<Reading>>,
) -> Vec<Vec<Option<i32>>> {
    let mut c = controller_for(&run.scenario).unwrap();
    let as_readings = |p: &[i32]| p.iter().map(|&ticks| Reading { ticks, alert: false }).collect::<Vec<_>>();
    let mut last_good = as_readings(&run.rows[0].present);
    let mut goals = Vec::new();
    for (k, row) in run.rows.iter().enumerate().take_while(|(_, r)| !r.behaviors.contains("shutdown")) {
        let (readings, ok) = match (failed(k), garbage) {
            (true, Some(g)) => (g(k), false),
            (true, None) => (last_good.clone(), true),
            (false, _) => {
                last_good = as_readings(&row.present);
                (last_good.clone(), true)
            }
        };
        let out = c.tick(row.t_s, Measured { readings: &readings, ok });
        goals.push(out.goals.to_vec());
    }
    goals
}

/// A failed read is as if the servos had not moved since the last good one, whatever its buffer
/// holds: a controller fed a reflex run's readings with garbage in some ticks marked failed
/// commands, tick by tick, exactly what one fed the last good reading again in those ticks does.
#[test]
fn a_failed_read_never_reaches_a_goal() {
    let run = shipped("touch-heat-static");
    // The replay is the run: the controller is a function of its readings and clock.
    let fault_free = replay(&run, &|_| false, None);
    assert!(fault_free.len() > 300, "{} ticks before the shutdown", fault_free.len());
    for (k, (goals, row)) in fault_free.iter().zip(&run.rows).enumerate() {
        let logged: Vec<Option<i32>> = row.goals.iter().map(|g| g.map(|g| g as i32)).collect();
        assert_eq!(goals, &logged, "tick {k}: the replay commands what the run logged");
    }
    // Isolated and paired failures after the first reading (which starts the run), never
    // max_failed_reads in a row (no fault hold).
    // Among them the tick each reflex's contact was seen and the one before: where a held
    // reading changes what the tick does.
    let contacts: Vec<usize> = run.summary["reflexes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| run.row_at(r["t_s"].as_f64().unwrap()))
        .collect();
    assert!(contacts.len() >= 2, "{}", run.summary["reflexes"]);
    let failed = |k: usize| k > 0 && (k % 7 == 3 || contacts.iter().any(|&c| k + 1 == c || k == c));
    let max_run = (0..fault_free.len()).scan(0, |n, k| {
        *n = if failed(k) { *n + 1 } else { 0 };
        Some(*n)
    });
    assert!(max_run.max().unwrap() < run.scenario.settings.safety.max_failed_reads);
    let n = run.scenario.puppet.servos.len();
    let mut rng = crate::support::Rng::new(17);
    let noise: Vec<Vec<Reading>> = (0..fault_free.len())
        .map(|_| {
            (0..n)
                .map(|_| Reading { ticks: rng.range(0.0, 4095.0) as i32, alert: rng.range(0.0, 1.0) < 0.1 })
                .collect()
        })
        .collect();
    let garbage = |k: usize| noise[k].clone();
    let with_garbage = replay(&run, &failed, Some(&garbage));
    let held = replay(&run, &failed, None);
    assert_eq!(with_garbage.len(), held.len());
    for (k, (g, h)) in with_garbage.iter().zip(&held).enumerate() {
        assert_eq!(g, h, "tick {k} (failed read: {}): a goal differs from the held reading's", failed(k));
    }
    // The failed ticks fell where readings matter: holding a reading changed the reflexes' goals.
    let changed = held.iter().zip(&fault_free).filter(|(h, f)| h != f).count();
    assert!(changed > 0, "no goal depended on the failed ticks' readings");
    eprintln!("{} ticks replayed; {changed} ticks' goals changed by the held readings", held.len());
}
