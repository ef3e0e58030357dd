//! The in-process simulated bus: flinch-sim's servos behind its `SimPort`, driven by the same
//! Dynamixel backend as hardware, in lock-step with a simulated clock.

use flinch_sim::port::Pacer;
use flinch_sim::{
    Adapter, FaultSpec, Model as SimModel, ServoSetup, SharedSim, Sim, SimClock, SimConfig, SimPort,
};

use super::bus::{Bus, BusError, ErrorKind};
use super::dynamixel::DynamixelBus;
use super::multi::MultiBus;
use crate::puppet::ServoModel;
use crate::puppet::ServoSpec;
use crate::settings::BusSettings;

/// Options of the simulated bus.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// Model wire time (bytes at the baud rate, Return Delay Time).
    pub wire_time: bool,
    /// The USB adapter between the bus and flinch (`--adapter`; default the wire alone).
    pub adapter: Adapter,
    /// Faults to inject (dropped and corrupted replies, alerts, disconnects, reboots, stalls), on
    /// every bus (a servo's own faults on the bus it is on).
    pub faults: FaultSpec,
    /// Faults of one bus only, by bus index (`--bus-faults 1:unplug=2s..3s`).
    pub bus_faults: Vec<(usize, FaultSpec)>,
    /// Seed of the fault injector's random numbers (a run is reproducible from it).
    pub seed: u64,
    /// Firmware every simulated servo reports (below 45/46 there is no Fast Sync Read).
    pub firmware: u8,
    /// Present Position each servo starts at, by config index; default 2048 (centre), or the
    /// true rest pose of a servo given a truth.
    pub initial_ticks: Option<Vec<i32>>,
    /// How the simulated puppet is really assembled, by servo id, unknown to flinch's config
    /// (e.g. [`flinch_sim::truth::random_truths`] of [`sim_nominal`]); servos not listed have no
    /// truth.
    pub truths: Vec<(u8, flinch_sim::Truth)>,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            wire_time: true,
            adapter: Adapter::Ideal,
            faults: FaultSpec::none(),
            bus_faults: Vec::new(),
            seed: 1,
            firmware: 52,
            initial_ticks: None,
            truths: Vec::new(),
        }
    }
}

/// A simulated puppet: the bus flinch talks to, the servos tests inspect, the shared clock.
pub(crate) struct SimBackend {
    pub bus: DynamixelBus,
    pub sim: SharedSim,
    pub clock: SimClock,
}

fn sim_model(m: ServoModel) -> SimModel {
    match m {
        ServoModel::Xm430W350 => SimModel::Xm430W350,
        ServoModel::Xl430W250 => SimModel::Xl430W250,
        ServoModel::Xl330M288 => SimModel::Xl330M288,
    }
}

/// The simulator configuration for `servos` at the bus's baud rate.
#[must_use]
pub fn sim_config(servos: &[ServoSpec], bus: &BusSettings, options: &SimOptions) -> SimConfig {
    let servos = servos
        .iter()
        .enumerate()
        .map(|(i, s)| ServoSetup {
            id: s.id,
            model: sim_model(s.model),
            initial_position_ticks: options.initial_ticks.as_ref().and_then(|t| t.get(i).copied()),
            firmware: options.firmware,
            joint: Some(s.joint.name().to_string()),
            truth: options.truths.iter().find(|(id, _)| *id == s.id).map(|&(_, truth)| truth),
            ..ServoSetup::default()
        })
        .collect();
    SimConfig {
        servos,
        baud_rate: bus.baud_rate,
        wire_time: options.wire_time,
        adapter: options.adapter,
        faults: options.faults.clone(),
        seed: options.seed,
    }
}

/// What flinch's config says of each servo, for a random true assembly to start from
/// ([`flinch_sim::truth::random_truths`]).
#[must_use]
pub fn sim_nominal(servos: &[ServoSpec]) -> Vec<flinch_sim::Nominal> {
    servos
        .iter()
        .map(|s| flinch_sim::Nominal {
            id: s.id,
            offset_ticks: s.offset_ticks,
            min_deg: s.min_rad.to_degrees(),
            max_deg: s.max_rad.to_degrees(),
        })
        .collect()
}

/// A simulated puppet on one or several buses: one simulator and virtual clock per bus.
pub(crate) struct SimBuses {
    pub bus: Box<dyn Bus + Send>,
    pub sims: Vec<(SharedSim, SimClock)>,
}

/// Builds the simulated `servos` on their `buses`, each bus its own simulator in lock-step with
/// its own virtual clock (several buses work at once; before each transaction the clocks are
/// brought to the latest of them, so one phase's transactions start together). `options`'
/// faults apply to every bus (servo faults to their servo's bus), its `bus_faults` to theirs;
/// bus `i` draws its random faults from seed + `i`.
pub(crate) fn sim_buses(
    servos: &[ServoSpec],
    buses: &[BusSettings],
    options: &SimOptions,
    pacer: Option<Pacer>,
) -> Result<SimBuses, SimBusesError> {
    let mut ports: Vec<(Box<dyn Bus + Send>, Vec<u8>)> = Vec::with_capacity(buses.len());
    let mut sims = Vec::with_capacity(buses.len());
    for (i, bus) in buses.iter().enumerate() {
        let index: Vec<usize> =
            servos.iter().enumerate().filter(|(_, s)| bus.servos.contains(&s.id)).map(|(k, _)| k).collect();
        let subset: Vec<ServoSpec> = index.iter().map(|&k| servos[k].clone()).collect();
        let ids: Vec<u8> = subset.iter().map(|s| s.id).collect();
        let mut faults = options.faults.clone();
        for (_, extra) in options.bus_faults.iter().filter(|(b, _)| *b == i) {
            faults = merged(&faults, extra);
        }
        if buses.len() > 1 {
            // Each bus's simulator gets the servo faults of its own servos.
            faults.alerts.retain(|a| ids.contains(&a.id));
            faults.reboots.retain(|a| ids.contains(&a.id));
        }
        let part = SimOptions {
            faults,
            bus_faults: Vec::new(),
            seed: options.seed.wrapping_add(i as u64),
            initial_ticks: options.initial_ticks.as_ref().map(|t| index.iter().map(|&k| t[k]).collect()),
            ..options.clone()
        };
        let b = sim_backend_paced(&subset, bus, &part, pacer.clone())?;
        ports.push((Box::new(b.bus), ids));
        sims.push((b.sim, b.clock));
    }
    if ports.len() == 1 {
        return Ok(SimBuses { bus: ports.remove(0).0, sims });
    }
    let clocks: Vec<SimClock> = sims.iter().map(|(_, c)| c.clone()).collect();
    let together = Box::new(move || {
        let latest = clocks.iter().map(SimClock::now).max().unwrap_or_default();
        for c in &clocks {
            c.advance_to(latest);
        }
    });
    let bus = MultiBus::new(ports)?.with_before_each(together);
    Ok(SimBuses { bus: Box::new(bus), sims })
}

/// Why the simulated buses could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SimBusesError {
    /// A simulator refused its configuration.
    #[error("simulator")]
    Sim(#[from] flinch_sim::SimError),
    /// The buses could not be driven together (their I/O threads).
    #[error(transparent)]
    Bus(#[from] BusError),
}

/// `a` with `b`'s faults added (`b`'s probabilities where it sets them).
fn merged(a: &FaultSpec, b: &FaultSpec) -> FaultSpec {
    let pick = |x: f64, y: f64| if y > 0.0 { y } else { x };
    let mut m = a.clone();
    m.timeout = pick(a.timeout, b.timeout);
    m.crc = pick(a.crc, b.crc);
    m.garbage = pick(a.garbage, b.garbage);
    m.alerts.extend_from_slice(&b.alerts);
    m.disconnects.extend_from_slice(&b.disconnects);
    m.reboots.extend_from_slice(&b.reboots);
    m.unplugs.extend_from_slice(&b.unplugs);
    m.stalls.extend_from_slice(&b.stalls);
    m
}

/// Builds the simulated `servos` at the bus's baud rate, in lock-step with a virtual clock.
#[cfg(test)]
pub(crate) fn sim_backend(
    servos: &[ServoSpec],
    bus: &BusSettings,
    options: &SimOptions,
) -> Result<SimBackend, flinch_sim::SimError> {
    sim_backend_paced(servos, bus, options, None)
}

/// Like [`sim_backend`], with a pacer that makes waiting for replies take real time (for
/// real-clock runs against the in-process simulator).
pub(crate) fn sim_backend_paced(
    servos: &[ServoSpec],
    bus: &BusSettings,
    options: &SimOptions,
    pacer: Option<Pacer>,
) -> Result<SimBackend, flinch_sim::SimError> {
    let sim = Sim::new(sim_config(servos, bus, options))?;
    let shared = SharedSim::new(sim);
    let clock = SimClock::new();
    let paced = move |port: SimPort| match &pacer {
        Some(p) => port.with_pacer(p.clone()),
        None => port,
    };
    let port = paced(SimPort::new(shared.clone(), clock.clone()));
    // As a host reopens its device path: refused while the adapter is unplugged.
    let reopen = {
        let (shared, clock) = (shared.clone(), clock.clone());
        let paced = paced.clone();
        move || match SimPort::open(shared.clone(), clock.clone()) {
            Ok(port) => Ok(Box::new(paced(port)) as Box<dyn serialport::SerialPort>),
            Err(e) => {
                Err(BusError::new(ErrorKind::Disconnected, "reopen the simulated port", None, e.to_string()))
            }
        }
    };
    let dynamixel = DynamixelBus::new(Box::new(port)).with_reopen(Box::new(reopen));
    let mut dynamixel = dynamixel;
    for s in servos {
        let (low, high) = s.limit_ticks();
        dynamixel.set_limits(s.id, low as i32, high as i32);
    }
    Ok(SimBackend { bus: dynamixel, sim: shared, clock })
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::servo::bus::{Bus, Reading};
    use crate::servo::reg;
    use crate::servo::startup::{StartupError, StartupOptions, prepare};

    #[test]
    fn a_true_assembly_stands_at_its_own_rest_pose() {
        let crate::config::PuppetFile { puppet: config, settings } =
            crate::config::PuppetFile::default_puppet(None).unwrap();
        let truths = flinch_sim::truth::random_truths(3, &sim_nominal(&config.servos));
        let options = SimOptions { truths: truths.clone(), ..SimOptions::default() };
        let b = sim_backend(&config.servos, &settings.buses[0], &options).unwrap();
        let mut sim = b.sim.lock();
        for (id, truth) in &truths {
            let servo = sim.servo(*id).unwrap();
            assert_eq!(servo.truth(), Some(truth));
            assert_eq!(servo.present_position(), truth.offset_ticks, "servo {id}");
        }
        // The elbow's joint name comes from the config, for a pose by hand.
        let elbow = truths.iter().find(|(id, _)| *id == 4).unwrap().1;
        let moved = sim.pose_by_hand([("l_elbow", vec![60.0])]).unwrap();
        assert_eq!(moved[0].ticks, elbow.ticks_at(60.0).round() as i32);
    }

    #[test]
    fn startup_programs_every_servo_and_holds_it() {
        let crate::config::PuppetFile { puppet: config, settings } =
            crate::config::PuppetFile::default_puppet(None).unwrap();
        let elbow = config.servos.iter().position(|s| s.id == 4).unwrap();
        let mut initial = vec![2048; config.servos.len()];
        initial[elbow] = 1500; // outside the elbow's 2048..=3755
        let options = SimOptions { initial_ticks: Some(initial), ..SimOptions::default() };
        let mut b = sim_backend(&config.servos, &settings.buses[0], &options).unwrap();
        let prepared =
            prepare(&mut b.bus, &config.servos, &settings.buses, StartupOptions::default()).unwrap();
        assert!(prepared.fast_sync_read);
        assert_eq!(prepared.outside_limits, [(4, 1500, 2048)]);
        let sim = b.sim.lock();
        let reg_of = |id: u8, addr: u8| sim.servo(id).unwrap().register(u16::from(addr)).unwrap();
        for s in &config.servos {
            let servo = sim.servo(s.id).unwrap();
            let (low, high) = s.limit_ticks();
            assert!(servo.torque_enabled(), "servo {}", s.id);
            assert_eq!(reg_of(s.id, reg::MIN_POSITION_LIMIT.addr), low, "servo {}", s.id);
            assert_eq!(reg_of(s.id, reg::MAX_POSITION_LIMIT.addr), high);
            assert_eq!(reg_of(s.id, reg::RETURN_DELAY_TIME.addr), 0);
            assert_eq!(reg_of(s.id, reg::OPERATING_MODE.addr), 3);
            assert_eq!(reg_of(s.id, reg::STATUS_RETURN_LEVEL.addr), 2);
            // Every servo holds where it stood (the elbow: at its nearest limit).
            assert_eq!(i64::from(servo.goal_position()), 2048, "servo {}", s.id);
        }
        drop(sim);
        // The out-of-limits elbow walks slowly to its limit.
        b.clock.advance(Duration::from_secs(3));
        b.sim.lock().advance_to(b.clock.now());
        let mut out = vec![Reading::default(); config.servos.len()];
        let ids: Vec<u8> = config.servos.iter().map(|s| s.id).collect();
        b.bus.read_positions(&ids, &mut out).unwrap();
        assert!((out[elbow].ticks - 2048).abs() <= 2, "{}", out[elbow].ticks);
    }

    /// One position read of the default puppet (23 servos, 1 Mbps, Return Delay Time 0) through
    /// `adapter`, started 40.3 ms into the simulation with nothing on the bus before: its
    /// duration on the virtual clock, µs.
    fn read_cycle_us(adapter: Adapter, fast_sync_read: bool) -> u128 {
        let crate::config::PuppetFile { puppet: config, settings } =
            crate::config::PuppetFile::default_puppet(None).unwrap();
        assert_eq!((config.servos.len(), settings.buses[0].baud_rate), (23, 1_000_000));
        let options = SimOptions { adapter, ..SimOptions::default() };
        let mut b = sim_backend(&config.servos, &settings.buses[0], &options).unwrap();
        b.bus.set_fast_sync_read(fast_sync_read);
        {
            let mut sim = b.sim.lock();
            for s in &config.servos {
                sim.servo_mut(s.id).unwrap().poke(u16::from(reg::RETURN_DELAY_TIME.addr), &[0]);
            }
        }
        let start = Duration::from_micros(40_300);
        b.clock.advance_to(start);
        b.sim.lock().advance_to(start);
        let ids: Vec<u8> = config.servos.iter().map(|s| s.id).collect();
        let mut out = vec![Reading::default(); ids.len()];
        b.bus.read_positions(&ids, &mut out).unwrap();
        assert!(out.iter().all(|r| r.ticks == 2048));
        (b.clock.now() - start).as_micros()
    }

    #[test]
    fn a_read_cycle_takes_what_the_adapter_adds() {
        // Fast Sync Read: a 14 + 23 = 37-byte request (370 µs at 1 Mbps), one 8 + 8·23 = 192-byte
        // reply (1920 µs). Sync Read: 23 replies of 15 bytes (3450 µs).
        assert_eq!(read_cycle_us(Adapter::Ideal, true), 370 + 1920);
        assert_eq!(read_cycle_us(Adapter::Ideal, false), 370 + 3450);
        // U2D2, 1 ms timer: the request waits for the microframe at 40.375 ms, the reply's last
        // byte is off the wire at 42.665 ms and goes with the timer expiry at 43 ms.
        assert_eq!(read_cycle_us(Adapter::u2d2(1), true), 2700);
        // Sync Read: off the wire at 44.195 ms, delivered at 45 ms.
        assert_eq!(read_cycle_us(Adapter::u2d2(1), false), 4700);
        // The kernel's default 16 ms: the expiry at 48 ms.
        assert_eq!(read_cycle_us(Adapter::u2d2(16), true), 7700);
        // CDC-ACM: the request waits for the frame at 41 ms, the reply is off the wire at
        // 43.29 ms and read at the frame at 44 ms; Sync Read: 44.82 ms, read at 45 ms.
        assert_eq!(read_cycle_us(Adapter::Cdc, true), 3700);
        assert_eq!(read_cycle_us(Adapter::Cdc, false), 4700);
    }

    #[test]
    fn a_wrong_model_is_named() {
        let crate::config::PuppetFile { puppet: config, settings } =
            crate::config::PuppetFile::default_puppet(None).unwrap();
        let mut b = sim_backend(&config.servos, &settings.buses[0], &SimOptions::default()).unwrap();
        // Pretend servo 4 is an XL330 by rewriting its model number in the sim.
        b.sim.lock().servo_mut(4).unwrap().poke(u16::from(reg::MODEL_NUMBER.addr), &1200u16.to_le_bytes());
        match prepare(&mut b.bus, &config.servos, &settings.buses, StartupOptions::default()) {
            Err(e @ StartupError::ModelMismatch { id: 4, found: 1200, .. }) => {
                assert!(e.to_string().contains("servo id 4 is model number 1200 (XL330-M288)"), "{e}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn missing_servos_are_listed() {
        let crate::config::PuppetFile { puppet: mut config, settings } =
            crate::config::PuppetFile::default_puppet(None).unwrap();
        let sim_config = config.clone();
        let mut b = sim_backend(&sim_config.servos, &settings.buses[0], &SimOptions::default()).unwrap();
        config.servos[0].id = 40;
        config.servos[1].id = 41;
        match prepare(&mut b.bus, &config.servos, &settings.buses, StartupOptions::default()) {
            Err(e @ StartupError::Missing { .. }) => {
                assert!(e.to_string().starts_with("servo id 40, 41 did not answer"), "{e}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn old_firmware_reads_with_sync_read() {
        let crate::config::PuppetFile { puppet: config, settings } =
            crate::config::PuppetFile::default_puppet(None).unwrap();
        let options = SimOptions { firmware: 44, ..SimOptions::default() };
        let mut b = sim_backend(&config.servos, &settings.buses[0], &options).unwrap();
        let prepared =
            prepare(&mut b.bus, &config.servos, &settings.buses, StartupOptions::default()).unwrap();
        assert!(!prepared.fast_sync_read);
        assert!(!b.bus.fast_sync_read());
        assert_eq!(b.sim.lock().instruction_count(flinch_sim::Instruction::FastSyncRead), 0);
    }
}
