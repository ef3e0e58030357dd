//! `flinch report`: a short walk into the hot rail (the paper's Fig. 8) drawn as report.html
//! and PNGs. Every PNG decodes, is large enough and not blank; the reflex filmstrip's contact
//! and withdrawn panels differ where the hand is; every inline SVG parses; the page refers to
//! nothing outside itself; malformed run directories give errors that name the file, never a
//! panic.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use flinch::report::{FigureFile, ReportFiles, ReportOptions, write_report};

use crate::support::{flinch, run_fast_ok, temp_dir};

/// The run directory of a 3.5 s walk-into-heat (one full reflex, at 1.09 s), made once.
fn run_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = temp_dir("report-run").join("run");
        run_fast_ok(&dir, &["config/scenarios/walk-into-heat.toml", "--duration", "3.5"]);
        dir
    })
}

fn report(name: &str, at: Option<Vec<f64>>) -> ReportFiles {
    let out = temp_dir(name);
    write_report(run_dir(), &ReportOptions { out_dir: Some(out), at }).unwrap()
}

/// A PNG's size and RGB pixels.
fn decode(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let file = std::fs::File::open(path).unwrap();
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let channels = info.color_type.samples();
    let pixels = buf[..info.buffer_size()]
        .chunks_exact(channels)
        .map(|p| [p[0], p[1 % channels], p[2 % channels]])
        .collect();
    (info.width, info.height, pixels)
}

fn figure<'a>(files: &'a ReportFiles, stem: &str) -> &'a FigureFile {
    files.figures.iter().find(|f| f.png.file_stem().is_some_and(|s| s == stem)).unwrap_or_else(|| {
        panic!("no figure {stem}: {:?}", files.figures.iter().map(|f| &f.png).collect::<Vec<_>>())
    })
}

#[test]
fn every_png_decodes_at_its_size_and_is_not_blank() {
    let files = report("report-pngs", None);
    let stems: Vec<String> =
        files.figures.iter().map(|f| f.png.file_stem().unwrap().to_string_lossy().into_owned()).collect();
    for want in [
        "reflex-1",
        "joints-r_arm",
        "joints-l_leg",
        "hazard-distance",
        "lateness",
        "timing-histograms",
        "faults",
    ] {
        assert!(stems.iter().any(|s| s == want), "no {want}.png among {stems:?}");
    }
    for f in &files.figures {
        let (w, h, pixels) = decode(&f.png);
        assert_eq!((w, h), (f.width, f.height), "{}", f.png.display());
        assert!(w >= 600 && h >= 300, "{}: {w} × {h}", f.png.display());
        let mut distinct: Vec<[u8; 3]> = pixels.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert!(distinct.len() > 40, "{}: only {} distinct colours", f.png.display(), distinct.len());
        let white = pixels.iter().filter(|p| **p == [255, 255, 255]).count();
        assert!(
            white < pixels.len() * 98 / 100,
            "{}: {white} of {} pixels white",
            f.png.display(),
            pixels.len()
        );
    }
}

/// Mean absolute difference of two same-sized pixel windows (0–255).
fn window_difference((w, pixels): (u32, &[[u8; 3]]), a: (i64, i64), b: (i64, i64), half: i64) -> f64 {
    let at = |x: i64, y: i64| pixels[(y as usize) * w as usize + x as usize];
    let (mut sum, mut n) = (0u64, 0u64);
    for dy in -half..=half {
        for dx in -half..=half {
            let (p, q) = (at(a.0 + dx, a.1 + dy), at(b.0 + dx, b.1 + dy));
            sum += (0..3).map(|c| u64::from(p[c].abs_diff(q[c]))).sum::<u64>();
            n += 3;
        }
    }
    sum as f64 / n as f64
}

#[test]
fn the_reflex_filmstrip_shows_the_hand_withdrawn() {
    let files = report("report-film", None);
    let strip = figure(&files, "reflex-1");
    let labels: Vec<&str> = strip.panels.iter().map(|p| p.label.split(" · ").next().unwrap()).collect();
    assert_eq!(&labels[..4], ["just before contact", "contact", "mid-withdrawal", "withdrawn"]);
    assert!(labels[4] == "resumed" || labels[4] == "before the next reflex", "{labels:?}");
    let (contact, withdrawn) = (&strip.panels[1], &strip.panels[3]);
    assert!((contact.t_s - 1.09).abs() < 0.011, "contact at {}", contact.t_s);
    assert!(withdrawn.t_s > contact.t_s + 0.2, "withdrawn at {}", withdrawn.t_s);
    let (w, _, pixels) = decode(&strip.png);
    for v in 0..2 {
        let (c, d) = (&contact.views[v], &withdrawn.views[v]);
        let hand = c.tracked_px.unwrap();
        let moved = d.tracked_px.unwrap();
        // The hand's place in the contact panel, and the same place of the withdrawn panel.
        let a = (hand[0].round() as i64, hand[1].round() as i64);
        let b = (a.0 + (d.rect_px[0] - c.rect_px[0]) as i64, a.1 + (d.rect_px[1] - c.rect_px[1]) as i64);
        let shift = ((moved[0] - (hand[0] + d.rect_px[0] - c.rect_px[0])).powi(2)
            + (moved[1] - (hand[1] + d.rect_px[1] - c.rect_px[1])).powi(2))
        .sqrt();
        assert!(shift > 20.0, "{}: the hand moved {shift:.1} px between contact and withdrawn", c.view);
        let diff = window_difference((w, &pixels), a, b, 8);
        assert!(diff > 20.0, "{}: the panels differ by {diff:.1} where the hand touched", c.view);
    }
}

#[test]
fn at_picks_the_moments_and_refuses_times_outside_the_run() {
    let files = report("report-at", Some(vec![0.5, 1.2, 2.0]));
    let strip = figure(&files, "reflex-1");
    let times: Vec<f64> = strip.panels.iter().map(|p| p.t_s).collect();
    assert_eq!(times.len(), 3);
    for (t, want) in times.iter().zip([0.5, 1.2, 2.0]) {
        assert!((t - want).abs() < 0.006, "{times:?}");
    }
    let out = temp_dir("report-at-cli");
    let o =
        flinch(&["report", run_dir().to_str().unwrap(), "--out", out.to_str().unwrap(), "--at", "0.5,99"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--at 99 s is outside the run"), "{err}");
}

/// The `<svg>…</svg>` elements of a page.
fn svgs(page: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = page;
    while let Some(start) = rest.find("<svg") {
        let end = rest[start..].find("</svg>").expect("an unclosed svg") + start + "</svg>".len();
        out.push(&rest[start..end]);
        rest = &rest[end..];
    }
    out
}

#[test]
fn the_page_is_self_contained_and_its_svgs_parse() {
    let out = temp_dir("report-cli");
    let o = flinch(&["report", run_dir().to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = std::fs::read_to_string(out.join("report.html")).unwrap();
    let pngs = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png"))
        .count();
    let figures = svgs(&page);
    assert_eq!(figures.len(), pngs, "an inline SVG per PNG");
    for svg in &figures {
        let doc =
            roxmltree::Document::parse(svg).unwrap_or_else(|e| panic!("an inline SVG does not parse: {e}"));
        assert!(!doc.descendants().any(|n| n.has_tag_name("text")), "text is outlines");
        assert!(!doc.descendants().any(|n| n.has_tag_name("image")), "no images");
    }
    // Every address is a namespace name in an xmlns attribute.
    let lower = page.to_ascii_lowercase();
    for scheme in ["http://", "https://"] {
        for (k, _) in lower.match_indices(scheme) {
            let before = &lower[..k];
            let attr = before.rfind(' ').map(|s| &before[s + 1..]).unwrap_or("");
            assert!(
                attr.starts_with("xmlns=\"") || attr.starts_with("xmlns:xlink=\""),
                "an address outside an xmlns attribute: …{}…",
                &page[k.saturating_sub(60)..(k + 60).min(page.len())]
            );
        }
    }
    for banned in
        ["src=", "<script", "<link", "<img", "<iframe", "@import", "url(http", "url(\"http", "href=\"http"]
    {
        assert!(!lower.contains(banned), "the page has {banned}");
    }
    for (k, _) in lower.match_indices("url(") {
        assert!(
            lower[k..].starts_with("url(#"),
            "a url() to outside: {}",
            &page[k..(k + 40).min(page.len())]
        );
    }
    for (k, _) in lower.match_indices("href=\"") {
        assert!(lower[k + 6..].starts_with('#'), "a link to outside: {}", &page[k..(k + 40).min(page.len())]);
    }
    assert!(page.contains("hot-rail") && page.contains("Shutdown"), "the tables are there");
}

/// A copy of the run directory whose `file` is replaced by `content` (`None`: removed).
fn broken(name: &str, file: &str, content: Option<Vec<u8>>) -> PathBuf {
    let dir = temp_dir(name);
    for f in ["scene.json", "summary.json", "trajectory.csv"] {
        std::fs::copy(run_dir().join(f), dir.join(f)).unwrap();
    }
    match content {
        Some(bytes) => std::fs::write(dir.join(file), bytes).unwrap(),
        None => std::fs::remove_file(dir.join(file)).unwrap(),
    }
    dir
}

fn report_error(dir: &Path) -> String {
    let o = flinch(&["report", dir.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!dir.join("report.html").exists(), "no page from a broken run");
    err
}

#[test]
fn malformed_run_directories_are_named_errors() {
    let csv = std::fs::read(run_dir().join("trajectory.csv")).unwrap();
    let lines = csv.iter().filter(|&&b| b == b'\n').count();
    // Cut in the middle of the last row, as a run killed while writing leaves it.
    let cut = broken("report-cut", "trajectory.csv", Some(csv[..csv.len() - 20].to_vec()));
    let err = report_error(&cut);
    assert!(err.contains(&format!("trajectory.csv:{lines}: ")) && err.contains("truncated"), "{err}");

    let bad_cell = String::from_utf8(csv.clone()).unwrap();
    let mut rows: Vec<&str> = bad_cell.split('\n').collect();
    let mut row: Vec<String> = rows[10].split(',').map(str::to_owned).collect();
    row[1] = "ten".into();
    let joined = row.join(",");
    rows[10] = &joined;
    let err = report_error(&broken("report-cell", "trajectory.csv", Some(rows.join("\n").into_bytes())));
    assert!(err.contains("trajectory.csv:11: t_s: not a number"), "{err}");

    let err = report_error(&broken("report-noscene", "scene.json", None));
    assert!(err.contains("scene.json is missing"), "{err}");

    let err =
        report_error(&broken("report-garbage", "summary.json", Some(b"{\"ticks\": 12,\n  garbage".to_vec())));
    assert!(err.contains("summary.json:2:"), "{err}");

    let err = report_error(&broken("report-binary", "scene.json", Some(vec![0xff, 0xfe, 0, 1])));
    assert!(err.contains("scene.json"), "{err}");

    let err = report_error(&broken("report-empty", "trajectory.csv", Some(Vec::new())));
    assert!(err.contains("trajectory.csv:1: "), "{err}");
}
