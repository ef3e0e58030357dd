//! The default puppet on 1, 2 and 4 buses behind modelled USB adapters (`u2d2`: FT232H with the
//! 1 ms latency timer; `cdc`: a CDC-ACM board), at 4 Mbps and 1 Mbps.
//!
//! The model's ceiling: the adapter hands a reply to the host only on its grid G (the latency
//! timer's expiry; the next 1 ms USB frame), and a host write goes on the wire at the next
//! (micro)frame f after it is made (125 µs on the FT232H, 1 ms on a CDC board). A host that
//! takes any time at all between a reply and its goals misses the frame of the delivery, so a
//! cycle whose bytes take W on the slowest bus lasts G·⌈(W + f)/G⌉.
//!
//! 1. On the simulator's clock (exact and repeatable; the host takes no time there, so a cycle
//!    can beat the ceiling by the one frame): the highest rate of a sweep that runs with no
//!    overrun and no failed read.
//! 2. On the real clock (the simulator paced by it, the host's own time included), at the
//!    ceiling, under SCHED_FIFO as in 3: the rate reached (cycles run over the run's time),
//!    overruns, lateness, the read.
//! 3. The 1 kHz real-clock loop on one 4 Mbps bus with the ideal adapter under SCHED_FIFO (when
//!    permitted): lateness and overruns.
//!
//! `cargo bench --bench buses` (FLINCH_BENCH_SECONDS sets each real-clock run, default 10; the
//! SCHED_FIFO run is 6× as long).

use flinch::config::scenario::Scenario;
use flinch::runtime::daemon::{Backend, DaemonOptions, run_daemon};
use flinch::runtime::run::RunReport;
use flinch::runtime::wire::CycleWire;
use flinch::servo::sim::SimOptions;
use flinch_sim::Adapter;

/// Rates tried, highest first: every 1000/k Hz a grid of 1 ms allows, and some between.
const RATES: [f64; 16] = [
    2000.0,
    1500.0,
    1250.0,
    1100.0,
    1000.0,
    900.0,
    750.0,
    600.0,
    500.0,
    450.0,
    400.0,
    1000.0 / 3.0,
    300.0,
    250.0,
    225.0,
    200.0,
];

/// SCHED_FIFO at 80 for the loop (and the buses' I/O threads), pinned to CPU 1 when there is
/// one, memory locked: how a puppet at 1 kHz is run.
fn realtime(s: &mut Scenario) {
    s.settings.realtime.priority = Some(80);
    s.settings.realtime.lock_memory = true;
    s.settings.realtime.cpu = (std::thread::available_parallelism().map_or(1, usize::from) > 1).then_some(1);
}

fn scenario(base: &Scenario, baud: u32, buses: usize, rate_hz: f64) -> Scenario {
    let mut s = base.clone();
    s.settings.buses[0].baud_rate = baud;
    if buses > 1 {
        let puppet = s.puppet.clone();
        s.settings.split_buses(buses, |id| puppet.bus_group(id)).expect("split");
    }
    s.settings.rate_hz = rate_hz;
    s
}

fn run(scenario: &Scenario, adapter: Adapter, fast: bool, seconds: f64, tag: &str) -> RunReport {
    let dir = std::env::temp_dir().join(format!("flinch-bench-buses-{}-{tag}", std::process::id()));
    let options = DaemonOptions {
        duration_s: Some(seconds),
        log_dir: Some(dir.clone()),
        socket: false,
        signals: false,
        force: true,
        ..DaemonOptions::default()
    };
    let backend = Backend::Sim { fast, options: Box::new(SimOptions { adapter, ..SimOptions::default() }) };
    let report = run_daemon(scenario, &backend, &options, &mut |_: &str| {}).expect("run");
    let _ = std::fs::remove_dir_all(&dir);
    report
}

/// The adapter's delivery grid and the grid a host write waits for, seconds.
fn grids_s(adapter: Adapter) -> (f64, f64) {
    let frame = flinch_sim::adapter::FRAME_NS as f64 * 1e-9;
    match adapter {
        Adapter::Ftdi { latency_timer_ms, speed } => {
            (f64::from(latency_timer_ms) * 1e-3, speed.frame_ns() as f64 * 1e-9)
        }
        Adapter::Cdc => (frame, frame),
        Adapter::Ideal => (0.0, 0.0),
    }
}

fn main() {
    let seconds: f64 =
        std::env::var("FLINCH_BENCH_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(10.0);
    let base = Scenario::default_scenario(None).expect("default scenario");
    println!("default puppet ({} servos), default scenario", base.puppet.servos.len());
    println!(
        "{:<6} {:>8} {:>5} {:>8} {:>10} {:>10} | real clock at the ceiling, SCHED_FIFO, {seconds} s: {:>8} {:>9} {:>8} {:>8} {:>8}",
        "model",
        "baud",
        "buses",
        "wire ms",
        "ceiling Hz",
        "sim clock",
        "reached",
        "overruns",
        "late p50",
        "late p99",
        "read p50"
    );
    for (name, adapter) in [("u2d2", Adapter::u2d2(1)), ("cdc", Adapter::Cdc)] {
        for baud in [4_000_000, 1_000_000] {
            for buses in [1, 2, 4] {
                let probe = scenario(&base, baud, buses, 100.0);
                let wire = CycleWire::slowest(&probe.settings, true).1.total_s();
                let (grid, write_grid) = grids_s(adapter);
                let ceiling = 1.0 / (grid * ((wire + write_grid) / grid).ceil());
                // The highest rate that runs clean on the simulator's clock.
                let sim_clock = RATES.iter().copied().find(|&rate| {
                    let r = run(&scenario(&base, baud, buses, rate), adapter, true, 2.0, "sweep");
                    r.overruns == 0 && r.summary.failed_reads == 0
                });
                let mut at_ceiling = scenario(&base, baud, buses, ceiling);
                realtime(&mut at_ceiling);
                let real = run(&at_ceiling, adapter, false, seconds, "real");
                let s = &real.summary;
                let reached = ceiling * real.ticks as f64 / (real.ticks + real.overruns) as f64;
                println!(
                    "{name:<6} {baud:>8} {buses:>5} {:>8.3} {ceiling:>10.0} {:>10} | {:>8.0} {:>9} {:>8.0} {:>8.0} {:>8.0}",
                    wire * 1e3,
                    sim_clock.map_or("–".to_owned(), |r| format!("{r:.0}")),
                    reached,
                    real.overruns,
                    s.lateness_us.p50,
                    s.lateness_us.p99,
                    s.phase_us.read.p50
                );
            }
        }
    }

    // 1 kHz on one 4 Mbps bus under SCHED_FIFO, the ideal adapter (the wire alone).
    let mut fifo = scenario(&base, 4_000_000, 1, 1000.0);
    realtime(&mut fifo);
    let r = run(&fifo, Adapter::Ideal, false, 6.0 * seconds, "fifo");
    let s = &r.summary;
    println!(
        "1 kHz, one 4 Mbps bus, SCHED_FIFO 80, CPU 1, mlockall, {} s: {} ticks, {} overruns, lateness p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs, read p50 {:.0} µs",
        6.0 * seconds,
        r.ticks,
        r.overruns,
        s.lateness_us.p50,
        s.lateness_us.p99,
        s.lateness_us.p99_9,
        s.lateness_us.max,
        s.phase_us.read.p50
    );
}
