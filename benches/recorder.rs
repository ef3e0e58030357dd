//! What the recorder thread spends per sample: the CSV row and the MCAP messages (JSON topics,
//! and `/tf` and `/scene` when the run has a scene), for the default puppet with its scene and
//! for the most servos a sample holds (64, no scene). The recorder runs beside the loop, so this
//! is its headroom: at 1 kHz it has 1,000 µs a sample.
//!
//! `cargo bench --bench recorder` (FLINCH_BENCH_SAMPLES sets the samples per case, default 20000).

use std::io::Cursor;
use std::time::Instant;

use flinch::config::PuppetFile;
use flinch::puppet::MAX_SERVOS;
use flinch::record::csv::CsvWriter;
use flinch::record::mcap::McapWriter;
use flinch::record::sample::{RunInfo, Sample};
use flinch::record::scene::Scene;

fn info(n: usize, scene: Option<Scene>) -> RunInfo {
    RunInfo {
        puppet: "bench".into(),
        scenario: "bench".into(),
        rate_hz: 1000.0,
        seed: 1,
        backend: "sim".into(),
        simulated_clock: true,
        servo_ids: (1..=n as u8).collect(),
        axis_names: (0..n).map(|k| format!("axis{k}_0")).collect(),
        joints: (0..n).map(|k| format!("joint{k}")).collect(),
        scene,
    }
}

/// A swaying trajectory: every servo moving, so nothing compresses to nothing.
fn samples(n: usize, count: u64) -> Vec<Sample> {
    (0..count)
        .map(|tick| {
            let mut s = Sample {
                tick,
                t_s: tick as f64 * 1e-3,
                n_servos: n as u16,
                read_ok: true,
                ..Sample::default()
            };
            for k in 0..n {
                let rad = (s.t_s * (k + 1) as f64).sin() * 0.3;
                s.commanded_rad[k] = rad;
                s.goal[k] = Some(2048 + (rad * 651.9) as i32);
                s.present[k] = 2048 + (rad * 651.9) as i32 - 2;
            }
            s.delivered = Some(true);
            s.min_hazard_distance_m = 0.2;
            s
        })
        .collect()
}

fn main() {
    let count: u64 =
        std::env::var("FLINCH_BENCH_SAMPLES").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000);
    let puppet = PuppetFile::default_puppet(None).expect("the default puppet").puppet;
    let default_n = puppet.servos.len();
    let cases = [
        (
            format!("default puppet ({default_n} servos), with its scene"),
            info(default_n, Some(Scene::new(&puppet, std::iter::empty()))),
            samples(default_n, count),
        ),
        (format!("{MAX_SERVOS} servos, no scene"), info(MAX_SERVOS, None), samples(MAX_SERVOS, count)),
    ];
    println!("{count} samples per case, best of 3");
    println!(
        "{:<42} {:>12} {:>14} {:>12} {:>14}",
        "case", "csv µs/sample", "csv bytes", "mcap µs/sample", "mcap bytes"
    );
    for (name, info, samples) in &cases {
        let (mut csv_best, mut mcap_best) = (f64::INFINITY, f64::INFINITY);
        let (mut csv_bytes, mut mcap_bytes) = (0, 0);
        for _ in 0..3 {
            let t = Instant::now();
            let mut csv = CsvWriter::new(Vec::new(), "trajectory.csv");
            csv.write_header(info).expect("header");
            for s in samples {
                csv.write_row(s).expect("row");
            }
            csv_bytes = csv.finish().expect("finish").len();
            csv_best = csv_best.min(t.elapsed().as_secs_f64());

            let t = Instant::now();
            let mut mcap = McapWriter::new(Cursor::new(Vec::new()), "trajectory.mcap").expect("mcap");
            mcap.start(info).expect("start");
            for s in samples {
                mcap.sample(s).expect("sample");
            }
            mcap_bytes = mcap.finish().expect("finish").into_inner().len();
            mcap_best = mcap_best.min(t.elapsed().as_secs_f64());
        }
        let per = |dt: f64| dt * 1e6 / samples.len() as f64;
        println!(
            "{name:<42} {:>12.2} {csv_bytes:>14} {:>12.2} {mcap_bytes:>14}",
            per(csv_best),
            per(mcap_best)
        );
    }
}
