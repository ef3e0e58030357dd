//! The report's tables, as HTML, from `summary.json`: the run, reflexes, idle behaviours,
//! faults, mocap clamps and the shutdown record.

use std::fmt::Write as _;

use super::run_data::RunData;
use crate::behavior::idle::IdleDetail;
use crate::record::summary::{EventData, EventRecord};

/// Listed events shown in the fault table (the timeline shows them all).
const MAX_EVENT_ROWS: usize = 200;

/// Text for HTML: escaped, and `://` broken with a character reference so that no name from
/// the run (a hazard called `http://…`) puts an address in the page.
pub(crate) fn html(text: &str) -> String {
    super::svg::escape(text).replace("://", ":&#47;&#47;")
}

/// A table: a caption, a header row and rows of cells already in HTML.
fn table(out: &mut String, caption: &str, header: &[&str], rows: &[Vec<String>]) {
    let _ = write!(out, "<table><caption>{}</caption>", html(caption));
    // A key–value table has no header row.
    if header.iter().any(|h| !h.is_empty()) {
        out.push_str("<thead><tr>");
        for h in header {
            let _ = write!(out, "<th>{}</th>", html(h));
        }
        out.push_str("</tr></thead>");
    }
    out.push_str("<tbody>");
    if rows.is_empty() {
        let _ = write!(out, "<tr><td colspan=\"{}\" class=\"none\">none</td></tr>", header.len());
    }
    for row in rows {
        out.push_str("<tr>");
        for cell in row {
            let _ = write!(out, "<td>{cell}</td>");
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table>");
}

fn opt(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or("–".to_owned(), |v| format!("{:.*}", digits, v * scale))
}

fn vec3(v: &[f64; 3], digits: usize) -> String {
    format!("({:.*}, {:.*}, {:.*})", digits, v[0], digits, v[1], digits, v[2])
}

/// The run's facts.
pub(crate) fn run_table(data: &RunData, out: &mut String) {
    let s = &data.summary;
    let mut rows = Vec::new();
    let mut row = |k: &str, v: String| rows.push(vec![html(k), html(&v)]);
    if let Some(m) = &s.run {
        row("scenario", m.scenario.clone());
        row("puppet", m.puppet.clone());
        row("seed", m.seed.to_string());
        row(
            "backend",
            format!("{}{}", m.backend, if m.simulated_clock { ", simulated clock (--fast)" } else { "" }),
        );
    }
    row("rate", format!("{} Hz", s.rate_hz));
    row("duration", format!("{:.2} s, {} cycles", s.duration_s, s.ticks));
    row("overruns", format!("{} skipped cycles in {} overrun events", s.overruns, s.overrun_events.count));
    row("dropped samples", s.dropped_samples.to_string());
    row("failed reads / undelivered writes", format!("{} / {}", s.failed_reads, s.undelivered));
    row(
        "lateness",
        format!(
            "p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs",
            s.lateness_us.p50, s.lateness_us.p99, s.lateness_us.p99_9, s.lateness_us.max
        ),
    );
    for (name, p) in
        [("read", &s.phase_us.read), ("compute", &s.phase_us.compute), ("write", &s.phase_us.write)]
    {
        row(name, format!("p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs", p.p50, p.p99, p.max));
    }
    table(out, "The run", &["", ""], &rows);
}

/// Every reflex.
pub(crate) fn reflex_table(data: &RunData, out: &mut String) {
    let reflexes = data.summary.layers.reflexes.as_deref().unwrap_or(&[]);
    let rows: Vec<Vec<String>> = reflexes
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let escape = glam::DVec3::from_array(r.escape);
            vec![
                (k + 1).to_string(),
                format!("{:.3}", r.t_s),
                html(&r.limb),
                html(&r.segment),
                html(&r.effector),
                html(&r.hazard),
                r.contact_point.map_or("–".into(), |p| vec3(&p, 3)),
                format!("{} = {:.3}", vec3(&r.escape, 3), escape.length()),
                format!("{:.0}", r.latency_ms),
                opt(r.duration_ms, 1.0, 0),
                opt(r.min_distance_m, 1e3, 1),
                opt(r.clearance_m, 1e3, 0),
                opt(r.limb_clearance_m, 1e3, 0),
                if r.shortened { "yes".into() } else { "no".into() },
            ]
        })
        .collect();
    table(
        out,
        "Reflexes (summary.json reflexes)",
        &[
            "#",
            "t (s)",
            "limb",
            "segment",
            "moves",
            "hazard",
            "contact point (m)",
            "escape (m)",
            "latency (ms)",
            "to withdrawn (ms)",
            "closest (mm)",
            "clearance (mm)",
            "limb clearance (mm)",
            "shortened",
        ],
        &rows,
    );
}

/// Every idle behaviour.
pub(crate) fn idle_table(data: &RunData, out: &mut String) {
    let Some(idle) = data.summary.layers.idle.as_deref() else {
        out.push_str("<p class=\"none\">This run had no personality (no idle layer).</p>");
        return;
    };
    let rows: Vec<Vec<String>> = idle
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let (kind, detail) = match &e.detail {
                IdleDetail::WeightShift { transfer, over_foot, pelvis_m } => (
                    "weight shift",
                    format!(
                        "{}{}; pelvis {} m",
                        if *transfer { "transfer" } else { "sway" },
                        if *over_foot { ", centre of mass over the foot" } else { "" },
                        vec3(pelvis_m, 3)
                    ),
                ),
                IdleDetail::Scratch { target, normal, stroke, strokes } => (
                    "scratch",
                    format!(
                        "spot {} m, normal {}, stroke {} m × {strokes}",
                        vec3(target, 3),
                        vec3(normal, 2),
                        vec3(stroke, 3)
                    ),
                ),
            };
            vec![
                (k + 1).to_string(),
                format!("{:.2}", e.t_s),
                kind.to_owned(),
                html(&e.side),
                html(e.segment.as_deref().unwrap_or("–")),
                format!("{:.1}", e.amplitude_m * 1e3),
                opt(e.duration_ms, 1.0, 0),
                if e.on_demand { "yes".into() } else { "no".into() },
                if e.aborted { "yes".into() } else { "no".into() },
                html(&detail),
            ]
        })
        .collect();
    table(
        out,
        &format!(
            "Idle behaviours (summary.json idle; spots rejected: {})",
            data.summary.layers.idle_spots_rejected.unwrap_or(0)
        ),
        &[
            "#",
            "t (s)",
            "kind",
            "side",
            "segment",
            "amplitude (mm)",
            "duration (ms)",
            "on demand",
            "aborted",
            "detail",
        ],
        &rows,
    );
}

fn event_detail(ev: &EventRecord) -> (String, String) {
    match &ev.data {
        EventData::Fault { kind, id, code, bus } => (
            format!("fault: {kind}"),
            format!(
                "{}servo {}, code {code}",
                bus.map_or(String::new(), |b| format!("bus {b}, ")),
                id.map_or("–".into(), |i| i.to_string())
            ),
        ),
        EventData::HardwareError { id, status, limp } => (
            "hardware error".into(),
            format!("servo {id}, status 0x{status:02x}{}", if *limp { ", made limp" } else { "" }),
        ),
        EventData::Reconnected { outage_ms, reopened } => (
            "reconnected".into(),
            format!("after {outage_ms} ms{}", if *reopened { ", port reopened" } else { "" }),
        ),
        EventData::AlertReboot { id, attempt, ok } => (
            "alert reboot".into(),
            format!("servo {id}, attempt {attempt}, {}", if *ok { "ok" } else { "failed (limp)" }),
        ),
        other => (format!("{other:?}"), String::new()),
    }
}

/// Fault counts by kind (and what the simulator injected), then the listed fault events.
pub(crate) fn fault_tables(data: &RunData, out: &mut String) {
    let s = &data.summary;
    let injected = s.layers.injected.as_ref();
    let rows: Vec<Vec<String>> = s
        .faults
        .iter()
        .map(|(kind, n)| {
            vec![
                html(kind),
                n.to_string(),
                injected.and_then(|m| m.get(kind)).map_or("–".into(), |v| v.to_string()),
            ]
        })
        .collect();
    table(
        out,
        "Faults by kind (summary.json faults; injected by the simulator)",
        &["kind", "events", "injected"],
        &rows,
    );
    let rows: Vec<Vec<String>> = s
        .fault_events
        .events
        .iter()
        .take(MAX_EVENT_ROWS)
        .map(|ev| {
            let (what, detail) = event_detail(ev);
            vec![ev.tick.to_string(), format!("{:.3}", ev.t_s), html(&what), html(&detail)]
        })
        .collect();
    let shown = rows.len();
    table(
        out,
        &format!("Fault events ({shown} shown of {} recorded)", s.fault_events.count),
        &["tick", "t (s)", "event", "detail"],
        &rows,
    );
}

/// What a mocap clip wanted beyond the limits.
pub(crate) fn mocap_table(data: &RunData, out: &mut String) {
    let Some(m) = &data.summary.layers.mocap else {
        out.push_str("<p class=\"none\">No motion-capture clip in this run.</p>");
        return;
    };
    let rows: Vec<Vec<String>> = m
        .clamped
        .iter()
        .map(|c| {
            vec![
                c.id.to_string(),
                html(&c.axis),
                format!("{:.1}", c.max_excess_deg),
                format!("{:.2}", c.t_s),
                c.frames.to_string(),
            ]
        })
        .collect();
    table(
        out,
        &format!(
            "Mocap clamps: {} ({} rig, {} frames), servos soft-clamped at their limits",
            m.file, m.rig, m.frames
        ),
        &["servo", "axis", "largest excess (°)", "at clip time (s)", "frames beyond"],
        &rows,
    );
}

/// How the run ended.
pub(crate) fn shutdown_table(data: &RunData, out: &mut String) {
    let Some(s) = &data.summary.shutdown else {
        out.push_str("<p class=\"none\">No shutdown record: the run ended without one (the recorder lost its senders).</p>");
        return;
    };
    let unconfirmed = if s.torque_unconfirmed.is_empty() {
        "none".to_owned()
    } else {
        s.torque_unconfirmed.iter().map(u8::to_string).collect::<Vec<_>>().join(", ")
    };
    let tick = |t: Option<u64>| t.map_or("–".to_owned(), |t| t.to_string());
    let mut rows = vec![
        vec!["reason".into(), html(&s.reason)],
        vec!["torque confirmed off".into(), if s.torque_off { "yes".into() } else { "no".into() }],
        vec!["servos not confirmed off".into(), html(&unconfirmed)],
        vec!["shutdown started at tick".into(), tick(s.start_tick)],
        vec!["torque off at tick".into(), tick(s.torque_off_tick)],
    ];
    if let Some(e) = &s.error {
        rows.push(vec!["error".into(), html(e)]);
    }
    table(out, "Shutdown (summary.json shutdown)", &["", ""], &rows);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_cannot_put_an_address_in_the_page() {
        assert_eq!(html("<b>http://x</b>"), "&lt;b&gt;http:&#47;&#47;x&lt;/b&gt;");
        let mut out = String::new();
        table(&mut out, "c", &["a"], &[]);
        assert!(out.contains("none"));
    }
}
