//! `flinch report` of a 60 s, 100 Hz `--fast` run of walk-into-heat (the heaviest shipped case:
//! a reflex every ~2 s, so ~27 filmstrips besides the charts): the run is made once, then the
//! report is written several times in-process (wall time, the parts, and the best and median
//! rounds) and once through the CLI (the whole command, process start included).
//!
//! `cargo bench --bench report` (FLINCH_BENCH_ROUNDS sets the in-process rounds, default 5).
//! Prints a Markdown table.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use flinch::report::{ReportOptions, write_report};

fn main() {
    let rounds: usize =
        std::env::var("FLINCH_BENCH_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(5).max(1);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let base = std::env::temp_dir().join(format!("flinch-bench-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let run = base.join("run");
    let flinch = env!("CARGO_BIN_EXE_flinch");
    let t = Instant::now();
    let status = Command::new(flinch)
        .args(["run", "config/scenarios/walk-into-heat.toml", "--fast", "--no-socket"])
        .args(["--duration", "60", "--rate", "100", "--log"])
        .arg(&run)
        .current_dir(&root)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .expect("run flinch");
    assert!(status.success(), "the 60 s run failed");
    let run_s = t.elapsed().as_secs_f64();
    let rows = std::fs::read_to_string(run.join("trajectory.csv")).unwrap().lines().count() - 1;

    let mut walls = Vec::new();
    let mut last = None;
    for k in 0..rounds {
        let out = base.join(format!("out{k}"));
        let t = Instant::now();
        let files = write_report(&run, &ReportOptions { out_dir: Some(out), at: None }).expect("report");
        walls.push(t.elapsed().as_secs_f64());
        last = Some(files);
    }
    let files = last.unwrap();
    let html_bytes = std::fs::metadata(&files.html).unwrap().len();
    let png_bytes: u64 = files.figures.iter().map(|f| std::fs::metadata(&f.png).unwrap().len()).sum();
    walls.sort_by(f64::total_cmp);

    let out = base.join("cli");
    let t = Instant::now();
    let status = Command::new(flinch)
        .arg("report")
        .arg(&run)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .expect("flinch report");
    assert!(status.success(), "flinch report failed");
    let cli_s = t.elapsed().as_secs_f64();

    let tm = files.timings;
    println!(
        "run: {rows} rows in {run_s:.2} s; report: {} figures, report.html {:.1} MB, PNGs {:.1} MB",
        files.figures.len(),
        html_bytes as f64 / 1e6,
        png_bytes as f64 / 1e6
    );
    println!();
    println!("| case | best | median | read | draw | render (2 threads) | write |");
    println!("|---|---|---|---|---|---|---|");
    println!(
        "| in-process, {rounds} rounds | {:.2} s | {:.2} s | {:.3} s | {:.3} s | {:.3} s | {:.3} s |",
        walls[0],
        walls[walls.len() / 2],
        tm.read_s,
        tm.draw_s,
        tm.render_s,
        tm.write_s
    );
    println!("| `flinch report RUN --out DIR` | {cli_s:.2} s | – | – | – | – | – |");
    let _ = std::fs::remove_dir_all(&base);
}
