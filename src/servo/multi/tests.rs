use std::time::Duration;

use super::*;
use crate::config::PuppetFile;
use crate::servo::sim::{SimBuses, SimOptions, sim_buses};
use crate::servo::startup::{StartupOptions, prepare};
use crate::settings::RunSettings;

/// The default puppet split over `n` buses, simulated, started up.
fn puppet_on(n: usize, options: &SimOptions) -> (PuppetFile, SimBuses) {
    let mut file = PuppetFile::default_puppet(None).unwrap();
    let puppet = file.puppet.clone();
    file.settings.split_buses(n, |id| puppet.bus_group(id)).unwrap();
    let mut b = sim_buses(&file.puppet.servos, &file.settings.buses, options, None).unwrap();
    prepare(b.bus.as_mut(), &file.puppet.servos, &file.settings.buses, StartupOptions::default()).unwrap();
    b.bus.set_read_timeout(Duration::from_millis(5)).unwrap();
    (file, b)
}

fn now(b: &SimBuses) -> Duration {
    b.sims.iter().map(|(_, c)| c.now()).max().unwrap()
}

/// Moves every bus's clock (and servos) to `t`.
fn advance(b: &SimBuses, t: Duration) {
    for (sim, clock) in &b.sims {
        clock.advance_to(t);
        sim.lock().advance_to(clock.now());
    }
}

fn ids(file: &PuppetFile) -> Vec<u8> {
    file.puppet.servos.iter().map(|s| s.id).collect()
}

#[test]
fn the_split_deals_limbs_to_the_emptiest_bus() {
    let file = PuppetFile::default_puppet(None).unwrap();
    let split = |n: usize| {
        let mut s: RunSettings = file.settings.clone();
        s.split_buses(n, |id| file.puppet.bus_group(id)).map(|()| s)
    };
    let joints = |s: &RunSettings, b: usize| -> Vec<&'static str> {
        let mut j: Vec<&str> = s.buses[b]
            .servos
            .iter()
            .map(|id| file.puppet.servos.iter().find(|s| s.id == *id).unwrap().joint.name())
            .collect();
        j.dedup();
        j
    };
    let two = split(2).unwrap();
    // Legs (6 each) first, then the arms (4 each), then the trunk (3) to the emptier bus 0.
    assert_eq!(two.buses.iter().map(|b| b.servos.len()).collect::<Vec<_>>(), [13, 10]);
    assert_eq!(joints(&two, 1), ["r_shoulder", "r_elbow", "r_hip", "r_knee", "r_talocrural"]);
    let four = split(4).unwrap();
    assert_eq!(joints(&four, 0), ["l_hip", "l_knee", "l_talocrural"]);
    assert_eq!(joints(&four, 2), ["l_shoulder", "l_elbow", "vl5", "skullbase"]);
    assert_eq!(four.buses[3].port, "/dev/ttyUSB0.3");
    // Every servo on exactly one bus, in the puppet's order within each.
    let mut all: Vec<u8> = four.buses.iter().flat_map(|b| b.servos.clone()).collect();
    for b in &four.buses {
        assert!(b.servos.windows(2).all(|w| {
            let at = |id| file.puppet.servos.iter().position(|s| s.id == id);
            at(w[0]) < at(w[1])
        }));
    }
    all.sort_unstable();
    let mut expected = ids(&file);
    expected.sort_unstable();
    assert_eq!(all, expected);
    assert!(split(6).unwrap_err().contains("only 5 limb groups"));
    assert!(split(0).is_err());
    assert!(four.clone().split_buses(2, |_| 0).unwrap_err().contains("has 4 buses"));
}

#[test]
fn several_buses_read_and_write_at_once_as_one() {
    let (file, mut one) = puppet_on(1, &SimOptions::default());
    let (_, mut four) = puppet_on(4, &SimOptions::default());
    // Out of the puppet's order, to see readings come back in the order asked.
    let mut ids = ids(&file);
    ids.reverse();
    let n = ids.len();
    let (mut a, mut b) = (vec![Reading::default(); n], vec![Reading::default(); n]);
    let t0 = (now(&one), now(&four));
    one.bus.read_positions(&ids, &mut a).unwrap();
    four.bus.read_positions(&ids, &mut b).unwrap();
    assert_eq!(a, b);
    for (r, &id) in b.iter().zip(&ids) {
        let sim = four.sims.iter().find(|(s, _)| s.lock().servo(id).is_some()).unwrap();
        assert_eq!(r.ticks, sim.0.lock().servo(id).unwrap().present_position(), "servo {id}");
    }
    // The four reads overlap: the time is the slowest bus's (7 servos at 1 Mbps: (14 + 7) +
    // 8·7 + 8 = 85 bytes, 0.85 ms), not the sum; one bus of 23 takes 2.29 ms.
    let took = (now(&one) - t0.0, now(&four) - t0.1);
    assert_eq!(took.0, Duration::from_micros(2290));
    assert_eq!(took.1, Duration::from_micros(850));

    // Goals land on the servos of every bus.
    let goals: Vec<i32> = ids.iter().enumerate().map(|(i, _)| 2048 + i as i32).collect();
    let limited: Vec<i32> = ids
        .iter()
        .zip(&goals)
        .map(|(id, &g)| {
            let (low, high) = file.puppet.servos.iter().find(|s| s.id == *id).unwrap().limit_ticks();
            i64::from(g).clamp(low, high) as i32
        })
        .collect();
    four.bus.write_goals(&ids, &goals).unwrap();
    advance(&four, now(&four) + Duration::from_millis(1));
    for (&id, &g) in ids.iter().zip(&limited) {
        let sim = four.sims.iter().find(|(s, _)| s.lock().servo(id).is_some()).unwrap();
        assert_eq!(sim.0.lock().servo(id).unwrap().goal_position(), g, "servo {id}");
    }
    // The hand-over to the I/O threads allocates nothing on the calling thread (once the
    // channels' waiting has been set up, on the first cycles).
    for _ in 0..10 {
        four.bus.read_positions(&ids, &mut b).unwrap();
        four.bus.write_goals(&ids, &goals).unwrap();
    }
    let allocations = crate::alloc_count::allocations_during(|| {
        for _ in 0..100 {
            four.bus.read_positions(&ids, &mut b).unwrap();
            four.bus.write_goals(&ids, &goals).unwrap();
        }
    });
    assert_eq!(allocations, 0);
    // A servo on no bus is refused, not guessed.
    let e = four.bus.read_positions(&[200], &mut b[..1]).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Invalid);
    assert_eq!(four.bus.port_count(), 4);
}

#[test]
fn a_failing_bus_fails_alone() {
    // Bus 1 (the right leg) is unplugged from 1 s to 2 s; the others carry on.
    let options =
        SimOptions { bus_faults: vec![(1, "unplug=1s..2s".parse().unwrap())], ..SimOptions::default() };
    let (file, mut b) = puppet_on(4, &options);
    let ids = ids(&file);
    let on = |bus: usize| file.settings.buses[bus].servos.clone();
    let mut readings = vec![Reading::default(); ids.len()];
    b.bus.read_positions(&ids, &mut readings).unwrap();
    advance(&b, Duration::from_millis(1100));
    let e = b.bus.read_positions(&ids, &mut readings).unwrap_err();
    assert_eq!((e.kind(), e.bus), (ErrorKind::Disconnected, Some(1)), "{e}");
    assert!(e.to_string().starts_with("bus 1: "), "{e}");
    let mut more = Vec::new();
    b.bus.drain_more_errors(&mut |e| more.push(e));
    assert!(more.is_empty(), "{more:?}");
    assert!(b.bus.port_gone(1) && !b.bus.port_gone(0) && !b.bus.port_gone(2));
    // The other buses' readings are there, fresh.
    for (r, id) in readings.iter().zip(&ids) {
        if let Some((sim, _)) = b.sims.iter().find(|(s, _)| s.lock().servo(*id).is_some())
            && !on(1).contains(id)
        {
            assert_eq!(r.ticks, sim.lock().servo(*id).unwrap().present_position());
        }
    }
    // Goals still reach the buses that are there.
    let goals: Vec<i32> = ids.iter().map(|_| 2100).collect();
    let e = b.bus.write_goals(&ids, &goals).unwrap_err();
    assert_eq!(e.bus, Some(1));
    advance(&b, now(&b) + Duration::from_millis(1));
    let elbow = 4;
    assert!(!on(1).contains(&elbow));
    let sim = b.sims.iter().find(|(s, _)| s.lock().servo(elbow).is_some()).unwrap();
    assert_eq!(sim.0.lock().servo(elbow).unwrap().goal_position(), 2100);
    // Only the vanished port is opened again, once it can be.
    assert!(b.bus.reopen().is_err());
    advance(&b, Duration::from_millis(2100));
    b.bus.reopen().unwrap();
    assert!(!b.bus.port_gone(1));
    b.bus.read_positions(&ids, &mut readings).unwrap();
}

/// The scheduling policy of this process's threads named `name` (field 41 of their stat).
fn policies_of(name: &str) -> Vec<u32> {
    let mut out = Vec::new();
    for task in std::fs::read_dir("/proc/self/task").unwrap().flatten() {
        let comm = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
        if comm.trim() != name {
            continue;
        }
        let stat = std::fs::read_to_string(task.path().join("stat")).unwrap();
        // Fields after the parenthesised name, which may hold spaces.
        let rest = &stat[stat.rfind(')').unwrap() + 2..];
        out.push(rest.split(' ').nth(38).unwrap().parse().unwrap());
    }
    out
}

#[test]
fn the_io_threads_follow_the_loop_to_sched_fifo_or_say_why_not() {
    let (_, mut three) = puppet_on(3, &SimOptions::default());
    // Other tests' buses have threads of these names too; this bus's are among them.
    assert!(!policies_of("flinch-bus2").is_empty());
    match three.bus.set_io_priority(1) {
        Ok(()) => assert!(policies_of("flinch-bus2").contains(&(libc::SCHED_FIFO as u32))),
        Err(e) => {
            let text = e.to_string();
            assert!(text.starts_with("bus 0: ") && text.contains("SCHED_FIFO priority 1: "), "{text}");
        }
    }
    // Out of range is refused by the kernel, on each port; the first is reported.
    let e = three.bus.set_io_priority(0).unwrap_err();
    assert!(e.to_string().contains("SCHED_FIFO priority 0: Invalid argument"), "{e}");
}
