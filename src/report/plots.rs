//! The charts, drawn with plotters' SVG backend (text stays text, in `sans-serif`, which the
//! renderer maps to the embedded font): joint angles per limb, the body–hazard distance, loop
//! timing, and the fault timeline. Long series are thinned to a few points per pixel column
//! (keeping each column's extremes), which looks the same and keeps the files small.

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::figure::{Figure, Section};
use super::run_data::{RunData, Trajectory};
use crate::record::summary::{EventData, EventRecord};
use crate::skeleton::{Joint, Limb};
use crate::tick::Behaviors;

const FONT: &str = "sans-serif";
const INK: RGBColor = RGBColor(30, 30, 30);
/// Present angles: lighter and wider than the commanded line they follow.
const PRESENT: RGBColor = RGBColor(120, 160, 215);
const LIMIT: RGBColor = RGBColor(150, 40, 30);
const GRID: RGBColor = RGBColor(232, 232, 232);

/// The shaded spans of behaviours: (flag, label, colour); their luminances (0.82, 0.92, 0.71)
/// differ, so they part in greyscale too.
const SPANS: [(Behaviors, &str, RGBColor); 3] = [
    (Behaviors::REFLEX, "reflex", RGBColor(250, 205, 150)),
    (Behaviors::WEIGHT_SHIFT, "weight shift", RGBColor(225, 235, 250)),
    (Behaviors::SCRATCH, "scratch", RGBColor(150, 195, 140)),
];

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
/// A behaviour's spans (from, to), its label and its colour.
type Spans<'a> = (Vec<(f64, f64)>, &'a str, RGBColor);

/// A drawing error as text (the figure is named by the caller).
fn e<E: std::fmt::Display>(err: E) -> String {
    err.to_string()
}

/// Draws `draw` on a `w` × `h` SVG; the SVG text.
fn svg(w: u32, h: u32, draw: impl FnOnce(&Area<'_>) -> Result<(), String>) -> Result<String, String> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        draw(&root)?;
        root.present().map_err(e)?;
    }
    Ok(out)
}

/// At most about `buckets` × 4 points of `(x, y)`, keeping each bucket's first, lowest, highest
/// and last point in order; NaN `y` splits the series into runs.
pub(crate) fn thin(xs: &[f64], ys: &[f64], buckets: usize) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut k = 0;
    while k < ys.len() {
        if ys[k].is_nan() {
            k += 1;
            continue;
        }
        let start = k;
        while k < ys.len() && !ys[k].is_nan() {
            k += 1;
        }
        runs.push(thin_run(&xs[start..k], &ys[start..k], buckets));
    }
    runs
}

fn thin_run(xs: &[f64], ys: &[f64], buckets: usize) -> Vec<(f64, f64)> {
    let n = xs.len();
    if n <= 4 * buckets.max(1) {
        return xs.iter().copied().zip(ys.iter().copied()).collect();
    }
    let (x0, x1) = (xs[0], xs[n - 1]);
    let width = (x1 - x0).max(1e-12) / buckets as f64;
    let mut out = Vec::with_capacity(4 * buckets + 2);
    let mut k = 0;
    while k < n {
        let b = ((xs[k] - x0) / width).floor();
        let start = k;
        while k < n && ((xs[k] - x0) / width).floor() == b {
            k += 1;
        }
        let (mut lo, mut hi) = (start, start);
        for j in start..k {
            if ys[j] < ys[lo] {
                lo = j;
            }
            if ys[j] > ys[hi] {
                hi = j;
            }
        }
        let mut idx = [start, lo, hi, k - 1];
        idx.sort_unstable();
        let mut last = usize::MAX;
        for j in idx {
            if j != last {
                out.push((xs[j], ys[j]));
                last = j;
            }
        }
    }
    out
}

/// Runs of rows with `flag` set, as (from, to) run times.
pub(crate) fn spans(t: &Trajectory, flag: Behaviors) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for (k, b) in t.behaviors.iter().enumerate() {
        match (b.contains(flag), start) {
            (true, None) => start = Some(t.t_s[k]),
            (false, Some(s)) => {
                out.push((s, t.t_s[k]));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, t.t_s[t.len() - 1]));
    }
    out
}

/// The range of values, padded by 5 % (a flat series gets ±1).
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 1.0, hi + 1.0);
    }
    let pad = (hi - lo) * 0.05;
    (lo - pad, hi + pad)
}

/// Which group an actuated joint is plotted in.
fn group_of(joint: &str) -> (usize, &'static str) {
    if let Some(j) = Joint::from_canonical(joint) {
        for (k, limb) in Limb::ALL.iter().enumerate() {
            let (a, b, c) = limb.joints();
            if [a, b, c].contains(&j) {
                return (k, limb.name());
            }
        }
    }
    (Limb::ALL.len(), "trunk_head")
}

fn limb_title(name: &str) -> &'static str {
    match name {
        "l_arm" => "left arm",
        "r_arm" => "right arm",
        "l_leg" => "left leg",
        "r_leg" => "right leg",
        _ => "trunk and head",
    }
}

/// Commanded vs present angle per servo axis, a figure per limb (and one for trunk and head).
pub(crate) fn joint_figures(data: &RunData) -> Result<Vec<Figure>, (String, String)> {
    let t = &data.trajectory;
    let servos = &data.scene.servos;
    let mut groups: Vec<(usize, &'static str, Vec<usize>)> = Vec::new();
    for (k, s) in servos.iter().enumerate() {
        let (g, name) = group_of(&s.joint);
        match groups.iter_mut().find(|x| x.0 == g) {
            Some(x) => x.2.push(k),
            None => groups.push((g, name, vec![k])),
        }
    }
    groups.sort_by_key(|g| g.0);
    let span_list: Vec<Spans<'_>> = SPANS.iter().map(|&(f, label, c)| (spans(t, f), label, c)).collect();
    let (t0, t1) = (t.t_s[0], t.t_s[t.len() - 1].max(t.t_s[0] + 1e-3));
    let mut out = Vec::new();
    for (_, name, members) in groups {
        let stem = format!("joints-{name}");
        let cols = if members.len() > 1 { 2 } else { 1 };
        let rows = members.len().div_ceil(cols);
        // At least 300 px tall, even for a group of one axis.
        let (w, h) = (1100u32, (40 + 200 * rows as u32).max(300));
        let svg = svg(w, h, |root| {
            let (title, body) = root.split_vertically(36);
            title
                .draw_text(
                    &format!("Joint angles, {}: commanded vs present", limb_title(name)),
                    &(FONT, 19).into_font().style(FontStyle::Bold).color(&INK),
                    (12, 10),
                )
                .map_err(e)?;
            let cells = body.split_evenly((rows, cols));
            for (cell, &k) in cells.iter().zip(&members) {
                let s = &servos[k];
                let per_tick = std::f64::consts::TAU / f64::from(s.ticks_per_rev);
                let n = t.servos();
                let present: Vec<f64> = (0..t.len())
                    .map(|r| f64::from(s.sign) * f64::from(t.present[r * n + k] - s.offset_ticks) * per_tick)
                    .map(f64::to_degrees)
                    .collect();
                let commanded: Vec<f64> = t.commanded_rad[k].iter().map(|v| v.to_degrees()).collect();
                let (lo_deg, hi_deg) = (s.min_rad.to_degrees(), s.max_rad.to_degrees());
                let (y0, y1) = range(commanded.iter().chain(&present).copied().chain([lo_deg, hi_deg]));
                let mut chart = ChartBuilder::on(cell)
                    .caption(
                        format!("{} (servo {})", t.axis_names[k], s.id),
                        (FONT, 14).into_font().color(&INK),
                    )
                    .margin(6)
                    .x_label_area_size(30)
                    .y_label_area_size(52)
                    .build_cartesian_2d(t0..t1, y0..y1)
                    .map_err(e)?;
                chart
                    .configure_mesh()
                    .light_line_style(WHITE)
                    .bold_line_style(GRID)
                    .label_style((FONT, 11).into_font().color(&INK))
                    .axis_desc_style((FONT, 12).into_font().color(&INK))
                    .x_desc("run time (s)")
                    .y_desc("angle (°)")
                    .y_label_formatter(&|v| format!("{v:.0}"))
                    .draw()
                    .map_err(e)?;
                let first = k == members[0];
                for (list, label, colour) in &span_list {
                    let series = chart
                        .draw_series(
                            list.iter().map(|&(a, b)| Rectangle::new([(a, y0), (b, y1)], colour.filled())),
                        )
                        .map_err(e)?;
                    if first && !list.is_empty() {
                        let c = *colour;
                        series
                            .label(*label)
                            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], c.filled()));
                    }
                }
                for (limit, label) in [(lo_deg, "limits"), (hi_deg, "")] {
                    let series = chart
                        .draw_series(DashedLineSeries::new(
                            vec![(t0, limit), (t1, limit)],
                            7,
                            5,
                            LIMIT.stroke_width(1),
                        ))
                        .map_err(e)?;
                    if first && !label.is_empty() {
                        series.label(label).legend(|(x, y)| {
                            DashedPathElement::new(vec![(x, y), (x + 18, y)], 5, 3, LIMIT.stroke_width(1))
                        });
                    }
                }
                let buckets = (w as usize / cols).max(100);
                for (k2, run) in thin(&t.t_s, &present, buckets).into_iter().enumerate() {
                    let series =
                        chart.draw_series(LineSeries::new(run, PRESENT.stroke_width(3))).map_err(e)?;
                    if first && k2 == 0 {
                        series.label("present").legend(|(x, y)| {
                            PathElement::new(vec![(x, y), (x + 18, y)], PRESENT.stroke_width(3))
                        });
                    }
                }
                for (k2, run) in thin(&t.t_s, &commanded, buckets).into_iter().enumerate() {
                    let series = chart.draw_series(LineSeries::new(run, INK.stroke_width(1))).map_err(e)?;
                    if first && k2 == 0 {
                        series.label("commanded").legend(|(x, y)| {
                            PathElement::new(vec![(x, y), (x + 18, y)], INK.stroke_width(1))
                        });
                    }
                }
                if first {
                    chart
                        .configure_series_labels()
                        .position(SeriesLabelPosition::UpperRight)
                        .background_style(WHITE.mix(0.85))
                        .border_style(RGBColor(160, 160, 160))
                        .label_font((FONT, 11).into_font().color(&INK))
                        .draw()
                        .map_err(e)?;
                }
            }
            Ok(())
        })
        .map_err(|what| (stem.clone(), what))?;
        out.push(Figure {
            title: format!("Joint angles: {}", limb_title(name)),
            caption: "Per actuated axis: the commanded angle (thin dark line) and the present angle read back \
                      (wide light line), the servo's limits dashed; shaded: the spans of reflexes, weight shifts \
                      and scratches."
                .into(),
            stem,
            section: Section::Joints,
            svg,
            panels: Vec::new(),
        });
    }
    Ok(out)
}

/// The smallest body–hazard distance over the run, each hazard's margin, the reflex triggers.
pub(crate) fn hazard_figure(data: &RunData) -> Result<Figure, (String, String)> {
    let stem = "hazard-distance".to_owned();
    let t = &data.trajectory;
    let mm: Vec<f64> = t.min_hazard_m.iter().map(|d| d * 1e3).collect();
    let reflexes = data.summary.layers.reflexes.as_deref().unwrap_or(&[]);
    let margins: Vec<(String, f64)> =
        data.scene.hazards.iter().map(|h| (h.name.clone(), h.margin_m * 1e3)).collect();
    let (t0, t1) = (t.t_s[0], t.t_s[t.len() - 1].max(t.t_s[0] + 1e-3));
    // Far distances would flatten the contacts: the scale stops at 400 mm (the line is clipped).
    let (lo, hi) = range(mm.iter().copied().chain(margins.iter().map(|m| m.1)).chain([-5.0, 20.0]));
    let (y0, y1) = (lo, hi.min(400.0));
    let has_distance = mm.iter().any(|d| d.is_finite());
    let svg = svg(1100, 420, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Smallest body–hazard distance",
                (FONT, 19).into_font().style(FontStyle::Bold).color(&INK),
            )
            .margin(12)
            .x_label_area_size(34)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .bold_line_style(GRID)
            .label_style((FONT, 12).into_font().color(&INK))
            .axis_desc_style((FONT, 13).into_font().color(&INK))
            .x_desc("run time (s)")
            .y_desc("signed distance (mm; < 0: penetration)")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .draw()
            .map_err(e)?;
        let reflex_spans = spans(t, Behaviors::REFLEX);
        let c = SPANS[0].2;
        let series = chart
            .draw_series(reflex_spans.iter().map(|&(a, b)| Rectangle::new([(a, y0), (b, y1)], c.filled())))
            .map_err(e)?;
        if !reflex_spans.is_empty() {
            series
                .label("reflex active")
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], c.filled()));
        }
        chart
            .draw_series(LineSeries::new(vec![(t0, 0.0), (t1, 0.0)], RGBColor(120, 120, 120).stroke_width(1)))
            .map_err(e)?;
        // Each margin its own dash and grey, so they part without colour.
        for (k, (name, m)) in margins.iter().enumerate() {
            let grey = [LIMIT, RGBColor(90, 90, 90), RGBColor(60, 90, 150), RGBColor(140, 110, 40)][k % 4];
            let (dash, gap) = [(8, 4), (3, 3), (12, 3), (6, 6)][k % 4];
            chart
                .draw_series(DashedLineSeries::new(vec![(t0, *m), (t1, *m)], dash, gap, grey.stroke_width(2)))
                .map_err(e)?
                .label(format!("margin of {name} ({m:.0} mm)"))
                .legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 18, y)], dash, gap, grey.stroke_width(2))
                });
        }
        for (k, run) in thin(&t.t_s, &mm, 1100).into_iter().enumerate() {
            let run: Vec<(f64, f64)> = run.into_iter().map(|(x, y)| (x, y.clamp(y0, y1))).collect();
            let series = chart.draw_series(LineSeries::new(run, INK.stroke_width(2))).map_err(e)?;
            if k == 0 {
                series
                    .label("smallest distance, any hazard")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], INK.stroke_width(2)));
            }
        }
        if !reflexes.is_empty() {
            chart
                .draw_series(reflexes.iter().map(|r| {
                    let d = mm[t.row_at(r.t_s)];
                    let d = if d.is_finite() { d.clamp(y0, y1) } else { 0.0 };
                    TriangleMarker::new((r.t_s, d), 7, INK.filled())
                }))
                .map_err(e)?
                .label("reflex trigger")
                .legend(|(x, y)| TriangleMarker::new((x + 9, y), 6, INK.filled()));
            for r in reflexes {
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(r.t_s, y0), (r.t_s, y1)],
                        2,
                        3,
                        INK.stroke_width(1),
                    ))
                    .map_err(e)?;
            }
        }
        if !has_distance {
            root.draw_text("no hazards in this run", &(FONT, 16).into_font().color(&INK), (480, 200))
                .map_err(e)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FONT, 12).into_font().color(&INK))
            .draw()
            .map_err(e)?;
        Ok(())
    })
    .map_err(|what| (stem.clone(), what))?;
    Ok(Figure {
        stem,
        title: "Hazard distance".into(),
        caption: format!(
            "The smallest signed distance between the body's capsules and any hazard, each tick (axis cut at \
             {:.0} mm); dashed: each hazard's margin, under which contact triggers; triangles and dotted lines: \
             the reflex triggers.",
            y1
        ),
        section: Section::Hazards,
        svg,
        panels: Vec::new(),
    })
}

/// Loop lateness over time with the overruns, and histograms of lateness and of each phase.
pub(crate) fn timing_figures(data: &RunData) -> Result<Vec<Figure>, (String, String)> {
    let t = &data.trajectory;
    let period_us = if data.summary.rate_hz > 0.0 { 1e6 / data.summary.rate_hz } else { f64::NAN };
    let overruns: &[EventRecord] = &data.summary.overrun_events.events;
    let (t0, t1) = (t.t_s[0], t.t_s[t.len() - 1].max(t.t_s[0] + 1e-3));
    let stem = "lateness".to_owned();
    let lateness = svg(1100, 380, |root| {
        let late_of = |r: &EventRecord| match r.data {
            EventData::Overrun { late_us, .. } => late_us,
            _ => 0.0,
        };
        let (_, hi) = range(t.lateness_us.iter().copied().chain(overruns.iter().map(late_of)));
        let y1 = hi.max(1.0);
        let mut chart = ChartBuilder::on(root)
            .caption("Loop lateness", (FONT, 19).into_font().style(FontStyle::Bold).color(&INK))
            .margin(12)
            .x_label_area_size(34)
            .y_label_area_size(66)
            .build_cartesian_2d(t0..t1, 0.0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .bold_line_style(GRID)
            .label_style((FONT, 12).into_font().color(&INK))
            .axis_desc_style((FONT, 13).into_font().color(&INK))
            .x_desc("run time (s)")
            .y_desc("start after its deadline (µs)")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .draw()
            .map_err(e)?;
        for (k, run) in thin(&t.t_s, &t.lateness_us, 1100).into_iter().enumerate() {
            let s = chart.draw_series(LineSeries::new(run, INK.stroke_width(1))).map_err(e)?;
            if k == 0 {
                s.label("lateness per cycle")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], INK.stroke_width(1)));
            }
        }
        if period_us.is_finite() && period_us <= y1 {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(t0, period_us), (t1, period_us)],
                    8,
                    4,
                    LIMIT.stroke_width(2),
                ))
                .map_err(e)?
                .label(format!("one period ({period_us:.0} µs)"))
                .legend(|(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 18, y)], 8, 4, LIMIT.stroke_width(2))
                });
        }
        let s = chart
            .draw_series(
                overruns.iter().map(|r| TriangleMarker::new((r.t_s, late_of(r).min(y1)), 7, LIMIT.filled())),
            )
            .map_err(e)?;
        s.label(format!("overrun ({} in all)", data.summary.overrun_events.count))
            .legend(|(x, y)| TriangleMarker::new((x + 9, y), 6, LIMIT.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FONT, 12).into_font().color(&INK))
            .draw()
            .map_err(e)?;
        Ok(())
    })
    .map_err(|what| (stem.clone(), what))?;
    let mut out = vec![Figure {
        stem,
        title: "Loop lateness".into(),
        caption: format!(
            "How late each cycle started after its deadline; triangles: overruns (cycles so late that whole \
             periods were skipped; {} listed of {}).",
            overruns.len(),
            data.summary.overrun_events.count
        ),
        section: Section::Timing,
        svg: lateness,
        panels: Vec::new(),
    }];

    let mut series: Vec<(&str, Vec<f64>)> = vec![("lateness", t.lateness_us.clone())];
    if let Some(p) = &t.phase_us {
        for (k, name) in ["read", "compute", "write"].into_iter().enumerate() {
            series.push((name, p.iter().map(|v| v[k]).collect()));
        }
    }
    let stem = "timing-histograms".to_owned();
    let cols = 2;
    let rows = series.len().div_ceil(cols);
    let hist = svg(1100, 40 + 280 * rows as u32, |root| {
        let (title, body) = root.split_vertically(36);
        title
            .draw_text(
                "Cycle timing: lateness and the phases",
                &(FONT, 19).into_font().style(FontStyle::Bold).color(&INK),
                (12, 10),
            )
            .map_err(e)?;
        for (cell, (name, values)) in body.split_evenly((rows, cols)).iter().zip(&series) {
            histogram(cell, name, values, period_us)?;
        }
        Ok(())
    })
    .map_err(|what| (stem.clone(), what))?;
    out.push(Figure {
        stem,
        title: "Timing histograms".into(),
        caption: if t.phase_us.is_some() {
            "Cycles by lateness and by time spent reading, computing and writing (µs; logarithmic count); \
             dashed: one period, beyond which a cycle overruns."
                .into()
        } else {
            "Cycles by lateness (µs; logarithmic count); this run's trajectory.csv has no per-phase times \
             (logged before read_us/compute_us/write_us existed)."
                .into()
        },
        section: Section::Timing,
        svg: hist,
        panels: Vec::new(),
    });
    Ok(out)
}

fn histogram(cell: &Area<'_>, name: &str, values: &[f64], period_us: f64) -> Result<(), String> {
    const BINS: usize = 40;
    let max = values.iter().copied().filter(|v| v.is_finite()).fold(0.0f64, f64::max);
    // Show the period when cycles come near it; otherwise it would squash the bars.
    let show_period = period_us.is_finite() && max >= 0.5 * period_us;
    let hi = if show_period { max.max(period_us) * 1.05 } else { max * 1.05 }.max(1.0);
    let width = hi / BINS as f64;
    let mut counts = [0u64; BINS];
    for v in values.iter().filter(|v| v.is_finite()) {
        counts[((v / width) as usize).min(BINS - 1)] += 1;
    }
    let over = if period_us.is_finite() { values.iter().filter(|&&v| v > period_us).count() } else { 0 };
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 2.0;
    let digits = if hi < 10.0 { 1 } else { 0 };
    let x_fmt = move |v: &f64| format!("{v:.digits$}");
    let mut chart = ChartBuilder::on(cell)
        .caption(
            format!("{name}: {} cycles, {over} over one period", values.len()),
            (FONT, 14).into_font().color(&INK),
        )
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..hi, (0.8f64..top).log_scale())
        .map_err(e)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .bold_line_style(GRID)
        .label_style((FONT, 11).into_font().color(&INK))
        .axis_desc_style((FONT, 12).into_font().color(&INK))
        .x_desc(format!("{name} (µs)"))
        .y_desc("cycles")
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()
        .map_err(e)?;
    chart
        .draw_series(counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(k, &c)| {
            let x = k as f64 * width;
            Rectangle::new([(x, 0.8), (x + width * 0.92, c as f64)], RGBColor(95, 120, 160).filled())
        }))
        .map_err(e)?;
    if show_period {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(period_us, 0.8), (period_us, top)],
                8,
                4,
                LIMIT.stroke_width(2),
            ))
            .map_err(e)?
            .label(format!("one period ({period_us:.0} µs): overrun beyond"))
            .legend(|(x, y)| DashedPathElement::new(vec![(x, y), (x + 18, y)], 8, 4, LIMIT.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FONT, 11).into_font().color(&INK))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// The fault timeline: a row per kind of event (faults by kind, hardware errors, reconnections,
/// reboots, overruns, e-stops), a mark per event.
pub(crate) fn fault_figure(data: &RunData) -> Result<Figure, (String, String)> {
    let stem = "faults".to_owned();
    let s = &data.summary;
    let t = &data.trajectory;
    let mut rows: Vec<String> = Vec::new();
    let mut marks: Vec<(f64, usize)> = Vec::new();
    let row_of = |name: String, rows: &mut Vec<String>| -> usize {
        match rows.iter().position(|r| *r == name) {
            Some(k) => k,
            None => {
                rows.push(name);
                rows.len() - 1
            }
        }
    };
    for ev in s.fault_events.events.iter().chain(&s.overrun_events.events).chain(&s.estop_events.events) {
        let name = match &ev.data {
            EventData::Fault { kind, .. } => format!("fault: {kind}"),
            EventData::HardwareError { .. } => "hardware error".into(),
            EventData::Reconnected { .. } => "reconnected".into(),
            EventData::AlertReboot { .. } => "alert reboot".into(),
            EventData::Overrun { .. } => "overrun".into(),
            EventData::Estop { .. } => "e-stop".into(),
            EventData::Reset => "reset".into(),
            _ => continue,
        };
        let k = row_of(name, &mut rows);
        marks.push((ev.t_s, k));
    }
    let n = rows.len().max(1);
    let (t0, t1) = (t.t_s[0], t.t_s[t.len() - 1].max(t.t_s[0] + 1e-3));
    let height = (140 + 34 * n as u32).max(300);
    let labels = rows.clone();
    let svg = svg(1100, height, |root| {
        let fmt = |y: &f64| -> String {
            let k = y.round();
            if (y - k).abs() < 1e-6 && k >= 0.0 {
                labels.get(k as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        };
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Fault timeline ({} fault events, {} overruns)",
                    s.fault_events.count, s.overrun_events.count
                ),
                (FONT, 19).into_font().style(FontStyle::Bold).color(&INK),
            )
            .margin(12)
            .x_label_area_size(34)
            .y_label_area_size(150)
            .build_cartesian_2d(t0..t1, -0.5..(n as f64 - 0.5))
            .map_err(e)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .bold_line_style(GRID)
            .y_labels(n)
            .y_label_formatter(&fmt)
            .label_style((FONT, 12).into_font().color(&INK))
            .axis_desc_style((FONT, 13).into_font().color(&INK))
            .x_desc("run time (s)")
            .draw()
            .map_err(e)?;
        // Shapes alternate with the row, so neighbouring rows part without colour.
        for &(x, k) in &marks {
            let y = k as f64;
            match k % 3 {
                0 => chart.draw_series(std::iter::once(Circle::new((x, y), 5, INK.filled()))).map(|_| ()),
                1 => chart
                    .draw_series(std::iter::once(TriangleMarker::new((x, y), 6, LIMIT.filled())))
                    .map(|_| ()),
                _ => chart
                    .draw_series(std::iter::once(Cross::new(
                        (x, y),
                        5,
                        RGBColor(40, 70, 140).stroke_width(2),
                    )))
                    .map(|_| ()),
            }
            .map_err(e)?;
        }
        if marks.is_empty() {
            root.draw_text(
                "no faults, overruns or e-stops in this run",
                &(FONT, 16).into_font().color(&INK),
                (420, height as i32 / 2),
            )
            .map_err(e)?;
        }
        Ok(())
    })
    .map_err(|what| (stem.clone(), what))?;
    Ok(Figure {
        stem,
        title: "Fault timeline".into(),
        caption: format!(
            "Each listed fault event (summary.json fault_events: {} listed of {}), overrun and e-stop, by kind.",
            s.fault_events.events.len(),
            s.fault_events.count
        ),
        section: Section::Faults,
        svg,
        panels: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_extremes_and_order() {
        let xs: Vec<f64> = (0..10_000).map(|k| k as f64 * 0.001).collect();
        let mut ys: Vec<f64> = xs.iter().map(|x| (x * 3.0).sin()).collect();
        ys[5_000] = 9.0;
        ys[7_000] = f64::NAN;
        let runs = thin(&xs, &ys, 100);
        assert_eq!(runs.len(), 2, "NaN splits the series");
        for run in &runs {
            assert!(run.len() <= 4 * 101, "{} points", run.len());
        }
        assert!(runs[0].len() < 7_000 / 10, "thinned: {}", runs[0].len());
        assert!(runs[0].iter().any(|p| p.1 == 9.0), "the spike survives");
        for run in &runs {
            assert!(run.windows(2).all(|w| w[0].0 < w[1].0), "x increases");
        }
        assert_eq!(thin(&xs[..10], &ys[..10], 100)[0].len(), 10, "short series stay whole");
    }

    #[test]
    fn groups_follow_the_limbs() {
        assert_eq!(group_of("r_elbow"), (1, "r_arm"));
        assert_eq!(group_of("l_talocrural"), (2, "l_leg"));
        assert_eq!(group_of("skullbase").1, "trunk_head");
    }
}
