//! Conformance: the reference's vectors (ROBOTIS e-manual, Protocol 2.0) against what the
//! backend sends and accepts, over a scripted port that plays canned replies.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits};

use super::*;
use crate::servo::bus::Registers;

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()).collect()
}

use crate::servo::port::crc16;

/// A status packet from `id` with `err` and `params` (no stuffing needed for these tests).
fn status(id: u8, err: u8, params: &[u8]) -> Vec<u8> {
    let len = (params.len() + 4) as u16;
    let mut p = vec![0xFF, 0xFF, 0xFD, 0x00, id, len as u8, (len >> 8) as u8, 0x55, err];
    p.extend_from_slice(params);
    let c = crc16(&p);
    p.extend_from_slice(&c.to_le_bytes());
    p
}

#[derive(Default)]
struct Script {
    written: Vec<Vec<u8>>,
    /// One reply per write, in order; `None` answers nothing.
    replies: VecDeque<Option<Vec<u8>>>,
    rx: VecDeque<u8>,
}

/// A port that records every write and answers each with the next scripted reply.
#[derive(Clone)]
struct ScriptedPort {
    script: Arc<Mutex<Script>>,
    timeout: Duration,
}

impl ScriptedPort {
    fn new(replies: Vec<Option<Vec<u8>>>) -> (ScriptedPort, Arc<Mutex<Script>>) {
        let script = Arc::new(Mutex::new(Script { replies: replies.into(), ..Script::default() }));
        (ScriptedPort { script: script.clone(), timeout: Duration::from_millis(5) }, script)
    }
}

impl Read for ScriptedPort {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let mut s = self.script.lock().unwrap();
        if s.rx.is_empty() {
            return Err(io::Error::new(io::ErrorKind::TimedOut, "scripted timeout"));
        }
        let n = buf.len().min(s.rx.len());
        for b in buf.iter_mut().take(n) {
            *b = s.rx.pop_front().unwrap();
        }
        Ok(n)
    }
}

impl Write for ScriptedPort {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut s = self.script.lock().unwrap();
        s.written.push(buf.to_vec());
        if let Some(Some(reply)) = s.replies.pop_front() {
            s.rx.extend(reply);
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl SerialPort for ScriptedPort {
    fn name(&self) -> Option<String> {
        Some("scripted".into())
    }
    fn baud_rate(&self) -> serialport::Result<u32> {
        Ok(1_000_000)
    }
    fn data_bits(&self) -> serialport::Result<DataBits> {
        Ok(DataBits::Eight)
    }
    fn flow_control(&self) -> serialport::Result<FlowControl> {
        Ok(FlowControl::None)
    }
    fn parity(&self) -> serialport::Result<Parity> {
        Ok(Parity::None)
    }
    fn stop_bits(&self) -> serialport::Result<StopBits> {
        Ok(StopBits::One)
    }
    fn timeout(&self) -> Duration {
        self.timeout
    }
    fn set_baud_rate(&mut self, _: u32) -> serialport::Result<()> {
        Ok(())
    }
    fn set_data_bits(&mut self, _: DataBits) -> serialport::Result<()> {
        Ok(())
    }
    fn set_flow_control(&mut self, _: FlowControl) -> serialport::Result<()> {
        Ok(())
    }
    fn set_parity(&mut self, _: Parity) -> serialport::Result<()> {
        Ok(())
    }
    fn set_stop_bits(&mut self, _: StopBits) -> serialport::Result<()> {
        Ok(())
    }
    fn set_timeout(&mut self, timeout: Duration) -> serialport::Result<()> {
        self.timeout = timeout;
        Ok(())
    }
    fn write_request_to_send(&mut self, _: bool) -> serialport::Result<()> {
        Ok(())
    }
    fn write_data_terminal_ready(&mut self, _: bool) -> serialport::Result<()> {
        Ok(())
    }
    fn read_clear_to_send(&mut self) -> serialport::Result<bool> {
        Ok(true)
    }
    fn read_data_set_ready(&mut self) -> serialport::Result<bool> {
        Ok(true)
    }
    fn read_ring_indicator(&mut self) -> serialport::Result<bool> {
        Ok(false)
    }
    fn read_carrier_detect(&mut self) -> serialport::Result<bool> {
        Ok(true)
    }
    fn bytes_to_read(&self) -> serialport::Result<u32> {
        Ok(self.script.lock().unwrap().rx.len() as u32)
    }
    fn bytes_to_write(&self) -> serialport::Result<u32> {
        Ok(0)
    }
    fn clear(&self, _: ClearBuffer) -> serialport::Result<()> {
        self.script.lock().unwrap().rx.clear();
        Ok(())
    }
    fn try_clone(&self) -> serialport::Result<Box<dyn SerialPort>> {
        Ok(Box::new(self.clone()))
    }
    fn set_break(&self) -> serialport::Result<()> {
        Ok(())
    }
    fn clear_break(&self) -> serialport::Result<()> {
        Ok(())
    }
}

fn scripted(replies: Vec<Option<Vec<u8>>>) -> (DynamixelBus, Arc<Mutex<Script>>) {
    let (port, script) = ScriptedPort::new(replies);
    let mut bus = DynamixelBus::new(Box::new(port));
    for id in 0..=252 {
        bus.set_limits(id, 0, 4095);
    }
    (bus, script)
}

fn written(script: &Arc<Mutex<Script>>) -> Vec<Vec<u8>> {
    script.lock().unwrap().written.clone()
}

#[test]
fn crc_of_the_reference_check_value() {
    // The helper reproduces a vector: the Write goal status.
    assert_eq!(status(1, 0, &[]), hex("FF FF FD 00 01 04 00 55 00 A1 0C"));
}

#[test]
fn ping_sends_the_vector_and_accepts_its_status() {
    let model_read = status(1, 0, &[0x06, 0x04, 0, 0, 0, 0, 52]);
    let (mut bus, script) =
        scripted(vec![Some(hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")), Some(model_read)]);
    let info = bus.ping(1).unwrap().unwrap();
    assert_eq!(info, ServoInfo { id: 1, model_number: 1030, firmware: 52 });
    assert_eq!(written(&script)[0], hex("FF FF FD 00 01 03 00 01 19 4E"));
    // The follow-up read of addresses 0-6.
    assert_eq!(written(&script)[1][..12], hex("FF FF FD 00 01 07 00 02 00 00 07 00")[..]);
}

#[test]
fn ping_without_reply_is_none() {
    let (mut bus, _) = scripted(vec![None]);
    assert_eq!(bus.ping(9).unwrap(), None);
}

#[test]
fn a_garbled_ping_reply_is_its_fault_not_silence() {
    // The Ping vector's status with its last CRC byte flipped, and junk.
    let mut bad_crc = hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D");
    bad_crc[13] ^= 0x5A;
    let (mut bus, _) = scripted(vec![Some(bad_crc)]);
    assert_eq!(bus.ping(1).unwrap_err().kind(), ErrorKind::Checksum);
    let (mut bus, _) = scripted(vec![Some(hex("00 13 37 FF 42 42 42 42 42 42 42 42 42 42"))]);
    assert_eq!(bus.ping(1).unwrap_err().kind(), ErrorKind::Malformed);
    let mut bad_reboot = status(3, 0, &[]);
    bad_reboot[10] ^= 0x5A;
    let (mut bus, _) = scripted(vec![Some(bad_reboot)]);
    assert_eq!(bus.reboot(3).unwrap_err().kind(), ErrorKind::Checksum);
}

#[test]
fn broadcast_ping_sends_the_vector_and_finds_id_2() {
    let model_read = status(2, 0, &[0x06, 0x04, 0, 0, 0, 0, 46]);
    let (mut bus, script) =
        scripted(vec![Some(hex("FF FF FD 00 02 07 00 55 00 06 04 26 6F 6D")), Some(model_read)]);
    bus.port_mut().set_timeout(Duration::from_millis(1)).unwrap();
    let found = bus.scan().unwrap();
    assert_eq!(found, [ServoInfo { id: 2, model_number: 1030, firmware: 46 }]);
    assert_eq!(written(&script)[0], hex("FF FF FD 00 FE 03 00 01 31 42"));
}

#[test]
fn read_present_position_vector() {
    let (mut bus, script) = scripted(vec![Some(hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0"))]);
    assert_eq!(bus.read(1, reg::PRESENT_POSITION).unwrap(), 166);
    assert_eq!(written(&script)[0], hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"));
}

#[test]
fn write_goal_vector() {
    let (mut bus, script) = scripted(vec![Some(hex("FF FF FD 00 01 04 00 55 00 A1 0C"))]);
    bus.write(1, reg::GOAL_POSITION, 512).unwrap();
    assert_eq!(written(&script)[0], hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"));
}

#[test]
fn stuffed_write_vector() {
    let (mut bus, script) = scripted(vec![Some(hex("FF FF FD 00 01 04 00 55 00 A1 0C"))]);
    bus.write(1, reg::GOAL_POSITION, i32::from_le_bytes([0xFF, 0xFF, 0xFD, 0x00])).unwrap();
    assert_eq!(written(&script)[0], hex("FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD 00 21 E7"));
}

#[test]
fn sync_write_goals_vector() {
    let (mut bus, script) = scripted(vec![None]);
    bus.write_goals(&[1, 2], &[150, 170]).unwrap();
    assert_eq!(
        written(&script)[0],
        hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87")
    );
}

#[test]
fn goals_are_clamped_to_the_configured_limits() {
    let (mut bus, script) = scripted(vec![None, None]);
    bus.set_limits(1, 1000, 3000);
    bus.set_limits(2, 3000, 1000); // order does not matter
    bus.write_goals(&[1, 2], &[-5, 9999]).unwrap();
    let w = &written(&script)[0];
    // params: addr(2) len(2) then id + 4 bytes per servo, after the 8-byte header
    assert_eq!(i32::from_le_bytes(w[13..17].try_into().unwrap()), 1000);
    assert_eq!(i32::from_le_bytes(w[18..22].try_into().unwrap()), 3000);
    // A servo with no limits gets no goal at all.
    let (mut bare, script) = {
        let (port, script) = ScriptedPort::new(vec![None]);
        (DynamixelBus::new(Box::new(port)), script)
    };
    let e = bare.write_goals(&[7], &[2048]).unwrap_err();
    assert_eq!((e.kind(), e.id), (ErrorKind::Invalid, Some(7)));
    assert!(written(&script).is_empty());
}

#[test]
fn sync_read_vector_and_replies() {
    let (mut bus, script) = scripted(vec![Some(
        [
            hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0"),
            hex("FF FF FD 00 02 08 00 55 00 1F 08 00 00 BA BE"),
        ]
        .concat(),
    )]);
    bus.set_fast_sync_read(false);
    let mut out = [Reading::default(); 2];
    bus.read_positions(&[1, 2], &mut out).unwrap();
    assert_eq!(out.map(|r| r.ticks), [166, 2079]);
    assert_eq!(written(&script)[0], hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"));
}

#[test]
fn fast_sync_read_vector_and_reply() {
    let (mut bus, script) = scripted(vec![Some(hex(
        "FF FF FD 00 FE 19 00 55 00 03 A6 00 00 00 84 08 00 07 1F 08 00 00 16 CA 00 04 FF 03 00 00 D1 9E",
    ))]);
    let mut out = [Reading::default(); 3];
    bus.read_positions(&[3, 7, 4], &mut out).unwrap();
    assert_eq!(out.map(|r| r.ticks), [166, 2079, 1023]);
    assert!(out.iter().all(|r| !r.alert));
    assert_eq!(written(&script)[0], hex("FF FF FD 00 FE 0A 00 8A 84 00 04 00 03 07 04 20 F2"));
}

#[test]
fn reboot_vector() {
    let (mut bus, script) = scripted(vec![Some(hex("FF FF FD 00 01 04 00 55 00 A1 0C"))]);
    bus.reboot(1).unwrap();
    assert_eq!(written(&script)[0], hex("FF FF FD 00 01 03 00 08 2F 4E"));
}

#[test]
fn broadcast_torque_off_vector() {
    let (mut bus, script) = scripted(vec![None]);
    bus.torque_off_all().unwrap();
    assert_eq!(written(&script)[0], hex("FF FF FD 00 FE 06 00 03 40 00 00 2E 16"));
}

#[test]
fn alert_bit_is_a_fault_not_an_error() {
    let (mut bus, _) = scripted(vec![Some(
        [status(1, 0x80, &166i32.to_le_bytes()), status(2, 0, &2079i32.to_le_bytes())].concat(),
    )]);
    bus.set_fast_sync_read(false);
    let mut out = [Reading::default(); 2];
    bus.read_positions(&[1, 2], &mut out).unwrap();
    assert_eq!(out, [Reading { ticks: 166, alert: true }, Reading { ticks: 2079, alert: false }]);
    // A register read with the alert bit still returns the value.
    let (mut b, _) = scripted(vec![Some(status(5, 0x80, &[0x20]))]);
    assert_eq!(b.hardware_error_status(5).unwrap(), 0x20);
}

#[test]
fn error_kinds() {
    // A servo refusing a write: Data Limit Error.
    let (mut b, _) = scripted(vec![Some(status(1, 0x06, &[]))]);
    let e = b.write(1, reg::GOAL_POSITION, 5000).unwrap_err();
    assert_eq!((e.kind(), e.id), (ErrorKind::Status { code: 6 }, Some(1)));
    // A corrupted CRC.
    let mut bad = hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0");
    *bad.last_mut().unwrap() ^= 0xFF;
    let (mut b, _) = scripted(vec![Some(bad)]);
    assert_eq!(b.read(1, reg::PRESENT_POSITION).unwrap_err().kind(), ErrorKind::Checksum);
    // Garbage instead of a header.
    let (mut b, _) = scripted(vec![Some(hex("00 11 22 33 44 55 66 77 88 99 AA BB CC DD"))]);
    assert_eq!(b.read(1, reg::PRESENT_POSITION).unwrap_err().kind(), ErrorKind::Malformed);
    // Silence.
    let (mut b, _) = scripted(vec![None]);
    let mut out = [Reading::default(); 2];
    let e = b.read_positions(&[1, 2], &mut out).unwrap_err();
    assert_eq!((e.kind(), e.id), (ErrorKind::Timeout, Some(1)));
    // A fast sync read cut short after the first servo's block names the second.
    let (mut b, _) = scripted(vec![Some(hex("FF FF FD 00 FE 19 00 55 00 03 A6 00 00 00 84 08"))]);
    let mut out = [Reading::default(); 3];
    let e = b.read_positions(&[3, 7, 4], &mut out).unwrap_err();
    assert_eq!((e.kind(), e.id), (ErrorKind::Timeout, Some(7)));
}

#[test]
fn silent_fast_sync_read_falls_back_to_sync_read() {
    let sync_reply = [status(1, 0, &100i32.to_le_bytes()), status(2, 0, &200i32.to_le_bytes())].concat();
    // Three unanswered fast reads, then the probing Sync Read is answered.
    let (mut b, script) = scripted(vec![None, None, None, Some(sync_reply.clone()), Some(sync_reply)]);
    let mut out = [Reading::default(); 2];
    for _ in 0..3 {
        assert_eq!(b.read_positions(&[1, 2], &mut out).unwrap_err().kind(), ErrorKind::Timeout);
    }
    assert!(b.fell_back_to_sync_read() && !b.fast_sync_read());
    b.read_positions(&[1, 2], &mut out).unwrap();
    assert_eq!(out.map(|r| r.ticks), [100, 200]);
    let w = written(&script);
    assert_eq!(w[0][7], 0x8A);
    assert_eq!(w[3][7], 0x82);
    assert_eq!(w[4][7], 0x82);
}

#[test]
fn device_gone_errors_are_disconnections() {
    for (kind, desc) in [
        (serialport::ErrorKind::Unknown, "I/O error"),
        (serialport::ErrorKind::Unknown, "No such device"),
        (serialport::ErrorKind::NoDevice, "busy"),
        (serialport::ErrorKind::Io(io::ErrorKind::BrokenPipe), "pipe"),
    ] {
        let e = classify_serial("read", &serialport::Error::new(kind, desc));
        assert_eq!(e.kind(), ErrorKind::Disconnected, "{desc}");
    }
    let e =
        classify_serial("read", &serialport::Error::new(serialport::ErrorKind::Unknown, "Invalid argument"));
    assert_eq!(e.kind(), ErrorKind::Io);
    let t = classify("read", &io::Error::new(io::ErrorKind::TimedOut, "t"));
    assert_eq!(t.kind(), ErrorKind::Timeout);
    let eof = classify("read", &io::Error::from(io::ErrorKind::UnexpectedEof));
    assert_eq!(eof.kind(), ErrorKind::Disconnected);
}

/// The cycle's Sync Write and Fast Sync Read against rustypot's over the same replies: the
/// same request bytes, and the same data or the same error for every truncation and every
/// one-byte corruption of a reply.
#[test]
fn cycle_matches_rustypot() {
    let dph = DynamixelProtocolHandler::v2().with_fast_sync_read();
    let mut cycle = cycle::Cycle::default();
    let run = |f: &mut dyn FnMut(&mut dyn SerialPort) -> String, reply: Option<Vec<u8>>| {
        let (mut port, script) = ScriptedPort::new(vec![reply]);
        let outcome = f(&mut port);
        (outcome, written(&script))
    };
    // Goals that need stuffing (FF FF FD) and ones that do not.
    for (ids, goals) in [
        (vec![1u8, 2, 3], vec![0u32, 0xFDFF_FF00, 4095]),
        (vec![0xFF, 0xFF, 0xFD], vec![0xFFFF_FFFF, 0xFD, 1]),
        (vec![7], vec![0x00FD_FFFF]),
    ] {
        let data: Vec<Vec<u8>> = goals.iter().map(|g| g.to_le_bytes().to_vec()).collect();
        let theirs = run(
            &mut |p| format!("{:?}", dph.sync_write(p, &ids, 116, &data).map_err(|e| e.to_string())),
            None,
        );
        let ours = run(
            &mut |p| {
                format!(
                    "{:?}",
                    cycle.sync_write(p, &ids, 116, 4, goals.iter().copied()).map_err(|e| e.to_string())
                )
            },
            None,
        );
        assert_eq!(ours, theirs, "{ids:?} {goals:?}");
    }
    let ids = [3u8, 7, 4];
    let good = hex(
        "FF FF FD 00 FE 19 00 55 00 03 A6 00 00 00 84 08 00 07 1F 08 00 00 16 CA 00 04 FF 03 00 00 D1 9E",
    );
    let mut replies = vec![None, Some(good.clone())];
    replies.extend((0..good.len()).map(|n| Some(good[..n].to_vec())));
    for i in 0..good.len() {
        for flip in [0x01, 0x80, 0xFF] {
            let mut bad = good.clone();
            bad[i] ^= flip;
            replies.push(Some(bad));
        }
    }
    replies.push(Some([&good[..], &[0x00]].concat()));
    for reply in replies {
        let theirs = run(
            &mut |p| match dph.sync_read_with_error(p, &ids, 132, 4) {
                Ok(r) => format!(
                    "{:?}",
                    r.iter()
                        .map(|(d, s)| (d.clone(), s.v2_instruction_error(), s.v2_alert()))
                        .collect::<Vec<_>>()
                ),
                Err(e) => format!("{e:?}"),
            },
            reply.clone(),
        );
        let ours = run(
            &mut |p| match cycle.fast_sync_read(p, &ids, 132, 4) {
                Ok(()) => format!(
                    "{:?}",
                    (0..ids.len())
                        .map(|i| {
                            let s = rustypot::StatusError::new(cycle.error_byte(i, 4));
                            (cycle.data(i, 4).to_vec(), s.v2_instruction_error(), s.v2_alert())
                        })
                        .collect::<Vec<_>>()
                ),
                Err(e) => format!("{e:?}"),
            },
            reply.clone(),
        );
        assert_eq!(ours, theirs, "{reply:02X?}");
    }
}
