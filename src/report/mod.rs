//! `flinch report`: a run directory drawn as one self-contained `report.html` and a PNG per
//! figure.
//!
//! - **Filmstrips** after the paper's Figs. 7–9: per reflex, the posed body as shaded capsules
//!   (front and side views) with the hazards, the contact point and the escape arrow, at just
//!   before contact, contact, mid-withdrawal, withdrawn and resumed (or at `--at` times); the
//!   weight shifts' pelvis tracks over the feet and the scratches' hand paths over the spots.
//! - **Plots**: commanded vs present angles per axis by limb, the body–hazard distance, loop
//!   lateness and phase histograms, the fault timeline. **Tables** from `summary.json`.
//!
//! Poses come from the recorded present ticks through [`crate::record::scene::ScenePoser`], as
//! the controller computed them. The charts are drawn with plotters' SVG backend and the body
//! views are SVG written here (capsules are not a plotting primitive); every SVG is parsed by
//! usvg with the embedded DejaVu Sans as its only font, rendered to PNG by resvg, and written
//! into the page with its text as outlines: no system font, nothing fetched.
//!
//! Reading and parsing ([`load`], [`run_data`]) are apart from drawing; nothing here is
//! imported by the rest of the library.

mod body_view;
pub mod error;
mod figure;
mod filmstrip;
mod html;
pub mod load;
mod plots;
mod project;
mod render;
pub mod run_data;
mod svg;
mod tables;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

pub use self::error::ReportError;
use self::figure::Figure;
pub use self::load::read_run_dir;
use self::render::Rendered;
pub use self::run_data::{RunData, Trajectory};

/// The page's file name.
pub const HTML_FILE: &str = "report.html";

/// What to make.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReportOptions {
    /// Where to write (default: the run directory).
    pub out_dir: Option<PathBuf>,
    /// Moments of the filmstrips, seconds of run time, instead of each reflex's five.
    pub at: Option<Vec<f64>>,
}

/// Where one panel of a filmstrip is in its PNG.
#[derive(Debug, Clone, PartialEq)]
pub struct PanelLayout {
    /// The panel's label (`contact · 1.09 s`).
    pub label: String,
    /// The moment shown, s of run time (a row of the trajectory).
    pub t_s: f64,
    /// Its views, top to bottom.
    pub views: Vec<ViewLayout>,
}

/// One view of a panel.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewLayout {
    /// The view (`front`, `side (from its right)`, …).
    pub view: String,
    /// The view's rectangle: x, y, width, height, pixels of the PNG.
    pub rect_px: [f64; 4],
    /// The middle of the strip's tracked segment (the touching or scratching hand), pixels.
    pub tracked_px: Option<[f64; 2]>,
}

/// One figure as written.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureFile {
    /// Its PNG.
    pub png: PathBuf,
    /// Its title.
    pub title: String,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// A filmstrip's panels; empty for a chart.
    pub panels: Vec<PanelLayout>,
}

/// How long the parts took, seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReportTimings {
    /// Reading and parsing the run directory.
    pub read_s: f64,
    /// Posing and drawing the figures as SVG.
    pub draw_s: f64,
    /// Rendering PNGs and the page's SVG (on every core).
    pub render_s: f64,
    /// Writing the files.
    pub write_s: f64,
}

/// What a report wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportFiles {
    /// `report.html`.
    pub html: PathBuf,
    /// The figures, in page order.
    pub figures: Vec<FigureFile>,
    /// How long it took.
    pub timings: ReportTimings,
}

/// Reads the run directory `run_dir` and writes its report.
pub fn write_report(run_dir: &Path, options: &ReportOptions) -> Result<ReportFiles, ReportError> {
    let start = Instant::now();
    let data = read_run_dir(run_dir)?;
    let read_s = start.elapsed().as_secs_f64();
    let mut files = write_report_of(&data, options)?;
    files.timings.read_s = read_s;
    Ok(files)
}

/// Writes the report of `data` (already read).
pub fn write_report_of(data: &RunData, options: &ReportOptions) -> Result<ReportFiles, ReportError> {
    let t = &data.trajectory;
    // What the parsers guarantee, checked again for data built by other means.
    let scene_path = data.dir.join(crate::record::scene::SCENE_FILE);
    data.scene.poser().map_err(|source| ReportError::Scene { path: scene_path, source })?;
    let csv_path = data.dir.join(crate::record::CSV_FILE);
    if !t.is_consistent(data.scene.servos.len()) {
        let what = format!(
            "{} rows of {} servos, scene.json has {} servos",
            t.len(),
            t.servos(),
            data.scene.servos.len()
        );
        return Err(ReportError::Csv { path: csv_path, line: 1, what });
    }
    let (first_s, last_s) = (t.t_s[0], t.t_s[t.len() - 1]);
    if let Some(at) = &options.at {
        // Half a period of slack at the ends: the nearest row is still the end row.
        let slack = if data.summary.rate_hz > 0.0 { 0.5 / data.summary.rate_hz } else { 0.0 };
        if let Some(&t_s) = at.iter().find(|&&s| !(s >= first_s - slack && s <= last_s + slack)) {
            return Err(ReportError::At { t_s, first_s, last_s });
        }
    }
    let out_dir = options.out_dir.clone().unwrap_or_else(|| data.dir.clone());

    let t0 = Instant::now();
    let figures = figures(data, options.at.as_deref())?;
    let draw_s = t0.elapsed().as_secs_f64();

    let t1 = Instant::now();
    let rendered = render_all(&figures)?;
    let render_s = t1.elapsed().as_secs_f64();

    let t2 = Instant::now();
    std::fs::create_dir_all(&out_dir).map_err(|cause| ReportError::Write { path: out_dir.clone(), cause })?;
    let mut written = Vec::with_capacity(figures.len());
    for (f, r) in figures.iter().zip(&rendered) {
        let png = out_dir.join(format!("{}.png", f.stem));
        std::fs::write(&png, &r.png).map_err(|cause| ReportError::Write { path: png.clone(), cause })?;
        written.push(FigureFile {
            png,
            title: f.title.clone(),
            width: r.width,
            height: r.height,
            panels: f.panels.clone(),
        });
    }
    let page = html::page(data, &figures, &rendered);
    let html_path = out_dir.join(HTML_FILE);
    std::fs::write(&html_path, page)
        .map_err(|cause| ReportError::Write { path: html_path.clone(), cause })?;
    let write_s = t2.elapsed().as_secs_f64();
    Ok(ReportFiles {
        html: html_path,
        figures: written,
        timings: ReportTimings { read_s: 0.0, draw_s, render_s, write_s },
    })
}

/// Every figure, in page order.
fn figures(data: &RunData, at: Option<&[f64]>) -> Result<Vec<Figure>, ReportError> {
    let chart =
        |r: Result<Figure, (String, String)>| r.map_err(|(stem, what)| ReportError::figure(&stem, what));
    let charts =
        |r: Result<Vec<Figure>, (String, String)>| r.map_err(|(stem, what)| ReportError::figure(&stem, what));
    let mut out = filmstrip::reflex_strips(data, at);
    out.extend(filmstrip::idle_strips(data));
    out.extend(charts(plots::joint_figures(data))?);
    out.push(chart(plots::hazard_figure(data))?);
    out.extend(charts(plots::timing_figures(data))?);
    out.push(chart(plots::fault_figure(data))?);
    Ok(out)
}

/// Renders every figure, a worker per core taking the next figure.
fn render_all(figures: &[Figure]) -> Result<Vec<Rendered>, ReportError> {
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(figures.len()).max(1);
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<Rendered, String>>>> =
        Mutex::new((0..figures.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(f) = figures.get(k) else { break };
                    let t = Instant::now();
                    let r = render::render(&f.svg, &format!("f{k}-"));
                    if std::env::var_os("FLINCH_REPORT_DEBUG").is_some() {
                        eprintln!(
                            "{:?} {} {:.3}",
                            std::thread::current().id(),
                            f.stem,
                            t.elapsed().as_secs_f64()
                        );
                    }
                    results.lock().unwrap_or_else(std::sync::PoisonError::into_inner)[k] = Some(r);
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
    figures
        .iter()
        .zip(results)
        .map(|(f, r)| match r {
            Some(Ok(r)) => Ok(r),
            Some(Err(what)) => Err(ReportError::figure(&f.stem, what)),
            None => Err(ReportError::figure(&f.stem, "not rendered")),
        })
        .collect()
}
