//! `report.html`: one self-contained page. The figures are inline SVG with their text as
//! outlines, the style sheet is inline, and nothing refers to another file or an address (the
//! only `http://` in the page is the SVG namespace name).

use std::fmt::Write as _;

use super::figure::{Figure, Section};
use super::render::Rendered;
use super::run_data::RunData;
use super::tables::{self, html};

const STYLE: &str = "body{font-family:'DejaVu Sans',Verdana,Arial,sans-serif;margin:0 auto;max-width:1180px;\
padding:0 16px 40px;color:#1e1e1e;background:#fff;line-height:1.4}\
h1{font-size:1.6em;margin:18px 0 4px}h2{font-size:1.3em;margin:30px 0 8px;border-bottom:2px solid #444}\
h3{font-size:1.05em;margin:18px 0 4px}p.caption{margin:2px 0 10px;color:#333;font-size:.92em}\
svg.fig{max-width:100%;height:auto;border:1px solid #ccc;display:block}\
table{border-collapse:collapse;margin:10px 0 16px;font-size:.85em}caption{text-align:left;font-weight:bold;padding:4px 0}\
th,td{border:1px solid #bbb;padding:3px 7px;text-align:left;vertical-align:top}th{background:#e6e6e6}\
tbody tr:nth-child(even){background:#f4f4f4}.none{color:#666;font-style:italic}nav a{margin-right:14px}\
footer{margin-top:36px;font-size:.8em;color:#555}";

/// The page: run facts, then each section's figures and tables.
pub(crate) fn page(data: &RunData, figures: &[Figure], rendered: &[Rendered]) -> String {
    let mut out =
        String::with_capacity(rendered.iter().map(|r| r.inline_svg.len()).sum::<usize>() + 64 * 1024);
    let scenario = data.summary.run.as_ref().map_or("run", |m| m.scenario.as_str());
    let _ = write!(
        out,
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>flinch report: {}</title>\
         <style>{STYLE}</style></head><body><h1>flinch report: {}</h1><p class=\"caption\">Run directory {}</p>",
        html(scenario),
        html(scenario),
        html(&data.dir.display().to_string())
    );
    out.push_str("<nav>");
    for (id, title) in [
        ("run", "Run"),
        ("filmstrips", "Reflexes"),
        ("idle", "Idle"),
        ("joints", "Joints"),
        ("hazards", "Hazards"),
        ("timing", "Timing"),
        ("faults", "Faults"),
        ("mocap", "Mocap"),
        ("shutdown", "Shutdown"),
    ] {
        let _ = write!(out, "<a href=\"#{id}\">{title}</a>");
    }
    out.push_str("</nav><h2 id=\"run\">Run</h2>");
    tables::run_table(data, &mut out);

    for section in [
        Section::Filmstrips,
        Section::Idle,
        Section::Joints,
        Section::Hazards,
        Section::Timing,
        Section::Faults,
    ] {
        let id = match section {
            Section::Filmstrips => "filmstrips",
            Section::Idle => "idle",
            Section::Joints => "joints",
            Section::Hazards => "hazards",
            Section::Timing => "timing",
            Section::Faults => "faults",
        };
        let _ = write!(out, "<h2 id=\"{id}\">{}</h2>", section.title());
        let mut any = false;
        for (f, r) in figures.iter().zip(rendered).filter(|(f, _)| f.section == section) {
            any = true;
            let _ = write!(out, "<h3>{}</h3>", html(&f.title));
            out.push_str(&r.inline_svg.replacen("<svg ", "<svg class=\"fig\" ", 1));
            let _ = write!(
                out,
                "<p class=\"caption\">{} (Also {}.png, {} × {} px.)</p>",
                html(&f.caption),
                html(&f.stem),
                r.width,
                r.height
            );
        }
        match section {
            Section::Filmstrips => {
                if !any {
                    out.push_str("<p class=\"none\">No reflex in this run.</p>");
                }
                tables::reflex_table(data, &mut out);
            }
            Section::Idle => {
                if !any && data.summary.layers.idle.as_ref().is_some_and(|i| !i.is_empty()) {
                    out.push_str("<p class=\"none\">No idle behaviour to draw.</p>");
                }
                tables::idle_table(data, &mut out);
            }
            Section::Faults => tables::fault_tables(data, &mut out),
            _ => {}
        }
    }
    out.push_str("<h2 id=\"mocap\">Mocap</h2>");
    tables::mocap_table(data, &mut out);
    out.push_str("<h2 id=\"shutdown\">Shutdown</h2>");
    tables::shutdown_table(data, &mut out);
    out.push_str(
        "<footer>Written by flinch report from scene.json, trajectory.csv and summary.json. The figures' text is \
         set in DejaVu Sans (Bitstream Vera licence; DejaVu changes in the public domain), embedded in flinch and \
         written here as outlines, so the page needs no font and fetches nothing.</footer></body></html>\n",
    );
    out
}
