//! Sync Write + Fast Sync Read round trips per second for the 23-servo default puppet over a
//! pseudo-terminal served by flinch-sim, with the wire-time model off, and on at 1 and 4 Mbps,
//! beside the wire-only ceiling from the bus-timing table (14 + 5N bytes for the Sync Write,
//! (14 + N) + 8N + 8 for the Fast Sync Read, 10 bits a byte).
//!
//! `cargo bench --bench bus` (FLINCH_BENCH_ROUNDS sets the round trips per case, default 2000).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use flinch::config::PuppetFile;
use flinch::puppet::Puppet;
use flinch::runtime::daemon::open_port;
use flinch::servo::bus::{Bus, Reading};
use flinch::servo::sim::{SimOptions, sim_config};
use flinch::servo::startup::{StartupOptions, prepare};
use flinch::settings::BusSettings;
use flinch_sim::pty::{PtyOptions, PtyServer};

fn ceiling_hz(n: usize, baud: u32) -> f64 {
    let n = n as f64;
    let bytes = (14.0 + 5.0 * n) + (14.0 + n) + 8.0 * n + 8.0;
    f64::from(baud) / (10.0 * bytes)
}

fn case(config: &Puppet, bus_settings: &BusSettings, wire_time: bool, rounds: usize) -> (f64, u64) {
    let sim = sim_config(&config.servos, bus_settings, &SimOptions { wire_time, ..SimOptions::default() });
    let server =
        Arc::new(PtyServer::open(sim, PtyOptions { wire_time, ..PtyOptions::default() }).expect("open pty"));
    let stop = Arc::new(AtomicBool::new(false));
    let thread = {
        let (server, stop) = (server.clone(), stop.clone());
        std::thread::spawn(move || server.run(&stop))
    };
    let mut bus = open_port(server.slave_path(), &config.servos, bus_settings).expect("open the pty");
    prepare(&mut bus, &config.servos, std::slice::from_ref(bus_settings), StartupOptions::default())
        .expect("start-up");
    bus.set_read_timeout(Duration::from_millis(50)).unwrap();
    let ids: Vec<u8> = config.servos.iter().map(|s| s.id).collect();
    let goals: Vec<i32> = config.servos.iter().map(|s| s.limit_ticks().0 as i32 + 10).collect();
    let mut out = vec![Reading::default(); ids.len()];
    let mut failures = 0;
    for _ in 0..50 {
        let _ = bus.write_goals(&ids, &goals);
        let _ = bus.read_positions(&ids, &mut out);
    }
    let start = Instant::now();
    for _ in 0..rounds {
        bus.write_goals(&ids, &goals).expect("sync write");
        if bus.read_positions(&ids, &mut out).is_err() {
            failures += 1;
        }
    }
    let per_s = rounds as f64 / start.elapsed().as_secs_f64();
    stop.store(true, Ordering::SeqCst);
    drop(bus);
    let _ = thread.join();
    (per_s, failures)
}

fn main() {
    let rounds: usize =
        std::env::var("FLINCH_BENCH_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(2000);
    let PuppetFile { puppet: base, settings } = PuppetFile::default_puppet(None).expect("default puppet");
    let n = base.servos.len();
    println!("Sync Write + Fast Sync Read round trips, {n} servos, over a pty ({rounds} per case)");
    println!("{:<28} {:>14} {:>16} {:>9}", "case", "round trips/s", "wire ceiling/s", "failures");
    for (label, wire, baud) in [
        ("wire time off", false, 1_000_000),
        ("wire time on, 1 Mbps", true, 1_000_000),
        ("wire time on, 4 Mbps", true, 4_000_000),
    ] {
        let bus = BusSettings { baud_rate: baud, ..settings.buses[0].clone() };
        let (per_s, failures) = case(&base, &bus, wire, rounds);
        let ceiling = if wire { format!("{:.0}", ceiling_hz(n, baud)) } else { "-".into() };
        println!("{label:<28} {per_s:>14.0} {ceiling:>16} {failures:>9}");
    }
}
