//! Filmstrips after the paper's Figs. 7–9: the posed body at chosen moments, a panel per
//! moment, a row per view; one strip per reflex, and pictures of the idle behaviours (the
//! weight shift's pelvis over the planted feet, the scratch's hand path over the spot).

use glam::DVec3;

use super::body_view::{BodyPoser, HIGHLIGHT, Scenery, WorldCapsule, body_bounds, draw_view, surface_point};
use super::figure::{Figure, Section};
use super::project::{Bounds, View, Viewport};
use super::run_data::RunData;
use super::svg::{Rgb, Svg};
use super::{PanelLayout, ViewLayout};
use crate::behavior::idle::{IdleDetail, IdleEntry};
use crate::behavior::reflex::ReflexEntry;
use crate::skeleton::{Joint, Limb, Segment};
use crate::tick::Behaviors;

/// Panel width and view height, pixels.
const PANEL_W: f64 = 220.0;
const VIEW_H: f64 = 300.0;
const TITLE_H: f64 = 34.0;
const LABEL_H: f64 = 20.0;
const LEGEND_H: f64 = 46.0;
const MARGIN: f64 = 10.0;
/// Most idle behaviours of one kind drawn (the tables list them all).
pub(crate) const MAX_IDLE_PANELS: usize = 6;
/// The contact marker, the trail and the escape arrow: dark, so they stand out in greyscale.
const MARK: Rgb = Rgb(0.05, 0.05, 0.05);
const TRAIL: Rgb = Rgb(0.35, 0.35, 0.35);

/// Something drawn over the body in world coordinates.
enum Overlay {
    /// The contact point, shown from panel `from` on.
    Contact { p: DVec3, from: usize },
    /// The escape vector from `from` on.
    Arrow { a: DVec3, b: DVec3, from: usize },
    /// A path (dashed) in every panel.
    Path(Vec<DVec3>),
    /// The path's start and end.
    Ends(DVec3, DVec3),
    /// A spot on the skin with its normal (an arrow of fixed length).
    Spot { p: DVec3, normal: DVec3, stroke: DVec3 },
}

/// What a view row frames.
#[derive(Clone, Copy, PartialEq)]
enum Focus {
    Body,
    /// The feet and the overlays only (the weight shift seen from above).
    Feet,
}

struct Moment {
    label: String,
    row: usize,
    /// The limb drawn highlighted (withdrawing, scratching).
    highlight: Option<Limb>,
}

struct Strip {
    stem: String,
    title: String,
    caption: String,
    section: Section,
    moments: Vec<Moment>,
    views: Vec<(View, Focus)>,
    /// Overlays, each in one panel (`Some(k)`) or in all.
    overlays: Vec<(Option<usize>, Overlay)>,
    legend: Vec<(Swatch, String)>,
    /// The segment whose pixel each panel reports (the touching or scratching hand).
    tracked: Option<Segment>,
}

#[derive(Clone, Copy)]
enum Swatch {
    Body,
    Limb,
    Hazard,
    Contact,
    Arrow,
    Path,
    Spot,
}

/// The reflex filmstrips: at `at` (run times) when given, else just before contact, contact,
/// mid-withdrawal, withdrawn and resumed. Without reflexes but with `at`, one strip of the run.
pub(crate) fn reflex_strips(data: &RunData, at: Option<&[f64]>) -> Vec<Figure> {
    let reflexes: &[ReflexEntry] = data.summary.layers.reflexes.as_deref().unwrap_or(&[]);
    let t = &data.trajectory;
    let mut poser = BodyPoser::new(data);
    let mut out = Vec::new();
    for (k, r) in reflexes.iter().enumerate() {
        let limb = Limb::from_name(&r.limb);
        let mut moments = match at {
            Some(times) => custom_moments(data, times),
            None => reflex_moments(data, r, reflexes),
        };
        for m in &mut moments {
            m.highlight = limb;
        }
        let mut overlays = Vec::new();
        let contact_panel = if at.is_some() {
            moments.iter().position(|m| t.t_s[m.row] >= r.t_s - 1e-9).unwrap_or(moments.len())
        } else {
            1
        };
        let mut legend = vec![(Swatch::Body, "body".to_owned())];
        if let Some(l) = limb {
            legend.push((Swatch::Limb, format!("{} (withdrawing)", l.name())));
        }
        legend.push((Swatch::Hazard, format!("hazard ({}; dashed: margin)", r.hazard)));
        if let Some(p) = r.contact_point.map(DVec3::from_array) {
            overlays.push((None, Overlay::Contact { p, from: contact_panel }));
            legend.push((Swatch::Contact, "contact point".into()));
            let escape = DVec3::from_array(r.escape);
            if escape.length() > 0.0 {
                overlays.push((None, Overlay::Arrow { a: p, b: p + escape, from: contact_panel }));
                legend.push((Swatch::Arrow, format!("escape, {:.2} m", escape.length())));
            }
            // The touched spot of the segment, carried along with it: the path of the withdrawal.
            if let Some(seg) = Segment::from_name(&r.segment) {
                let trigger_row = t.row_at(r.t_s);
                let (first, last) =
                    (moments.first().map_or(0, |m| m.row), moments.last().map_or(0, |m| m.row));
                let path =
                    carried_path(&mut poser, seg.joint(), p, trigger_row, first.min(trigger_row), last);
                if path.len() > 1 {
                    overlays.push((None, Overlay::Path(path)));
                    legend.push((Swatch::Path, format!("path of the touched spot of {}", seg.name())));
                }
            }
        }
        let dur = r.duration_ms.map_or(String::new(), |d| format!(", withdrawn after {d:.0} ms"));
        let md = r.min_distance_m.map_or(String::new(), |d| format!(", closest {:.1} mm", d * 1e3));
        out.push(Strip {
            stem: format!("reflex-{}", k + 1),
            title: format!("Reflex {} at {:.2} s: {} withdraws from {}", k + 1, r.t_s, r.limb, r.hazard),
            caption: format!(
                "{} touched {} at {:.3} s; escape ({:.2}, {:.2}, {:.2}) m, latency {:.0} ms{dur}{md}. Poses from the \
                 recorded present positions; front view (its left on the right) above, side view (its front on the \
                 right) below.",
                r.segment, r.hazard, r.t_s, r.escape[0], r.escape[1], r.escape[2], r.latency_ms
            ),
            section: Section::Filmstrips,
            moments,
            views: vec![(View::Front, Focus::Body), (View::Side, Focus::Body)],
            overlays,
            legend,
            tracked: Segment::from_name(&r.segment),
        });
    }
    if reflexes.is_empty()
        && let Some(times) = at
    {
        out.push(Strip {
            stem: "moments".into(),
            title: "The run at the chosen moments".into(),
            caption: "The body at the --at times, from the recorded present positions.".into(),
            section: Section::Filmstrips,
            moments: custom_moments(data, times),
            views: vec![(View::Front, Focus::Body), (View::Side, Focus::Body)],
            overlays: Vec::new(),
            legend: vec![(Swatch::Body, "body".into()), (Swatch::Hazard, "hazard (dashed: margin)".into())],
            tracked: None,
        });
    }
    out.into_iter().map(|s| draw_strip(data, &mut poser, s)).collect()
}

/// The idle pictures: weight shifts (pelvis track over the feet) and scratches (hand path over
/// the spot), the first [`MAX_IDLE_PANELS`] of each.
pub(crate) fn idle_strips(data: &RunData) -> Vec<Figure> {
    let idle: &[IdleEntry] = data.summary.layers.idle.as_deref().unwrap_or(&[]);
    let t = &data.trajectory;
    let mut poser = BodyPoser::new(data);
    let span = |e: &IdleEntry| {
        let first = t.row_at(e.t_s);
        let end = e.duration_ms.map_or(t.t_s[t.len() - 1], |d| e.t_s + d / 1000.0);
        (first, t.row_at(end).max(first))
    };
    let mut strips = Vec::new();

    let shifts: Vec<&IdleEntry> = idle
        .iter()
        .filter(|e| matches!(e.detail, IdleDetail::WeightShift { .. }))
        .take(MAX_IDLE_PANELS)
        .collect();
    if !shifts.is_empty() {
        let mut moments = Vec::new();
        let mut overlays = Vec::new();
        for (k, e) in shifts.iter().enumerate() {
            let (first, last) = span(e);
            // The pelvis (the root joint), and the moment it is furthest out.
            let track: Vec<DVec3> =
                (first..=last).map(|r| poser.frames(r).position(Joint::HumanoidRoot)).collect();
            let far = (0..track.len())
                .max_by(|&a, &b| (track[a] - track[0]).length().total_cmp(&(track[b] - track[0]).length()))
                .unwrap_or(0);
            moments.push(Moment {
                label: format!("{}: toward {}, {:.1} s, {:.0} mm", k + 1, e.side, e.t_s, e.amplitude_m * 1e3),
                row: first + far,
                highlight: None,
            });
            if let Some(&a) = track.first() {
                overlays.push((Some(k), Overlay::Ends(a, track[far])));
            }
            overlays.push((Some(k), Overlay::Path(track)));
        }
        strips.push(Strip {
            stem: "idle-weight-shift".into(),
            title: "Weight shifts: the pelvis over the planted feet".into(),
            caption: format!(
                "The first {} weight shift(s): the body where the pelvis is furthest out (front view, above) and \
                 the feet from above (front up, its left on the left, below), with every shift's pelvis track \
                 (the root joint; circle: start, square: furthest out).",
                shifts.len()
            ),
            section: Section::Idle,
            moments,
            views: vec![(View::Front, Focus::Body), (View::Top, Focus::Feet)],
            overlays,
            legend: vec![(Swatch::Body, "body".into()), (Swatch::Path, "pelvis track".into())],
            tracked: None,
        });
    }

    let scratches: Vec<&IdleEntry> = idle
        .iter()
        .filter(|e| matches!(e.detail, IdleDetail::Scratch { .. }))
        .take(MAX_IDLE_PANELS)
        .collect();
    if !scratches.is_empty() {
        let mut moments = Vec::new();
        let mut overlays = Vec::new();
        let mut tracked = None;
        for (k, e) in scratches.iter().enumerate() {
            let IdleDetail::Scratch { target, normal, stroke, strokes } = &e.detail else { continue };
            let (first, last) = span(e);
            let root = DVec3::from_array(t.root_m[first]);
            let spot = DVec3::from_array(*target) + root;
            let hand = if e.side == "left" { Segment::LHand } else { Segment::RHand };
            tracked = Some(hand);
            let path: Vec<DVec3> = (first..=last)
                .filter_map(|r| {
                    let caps = poser.capsules(r);
                    caps.iter().find(|c| c.segment == hand).map(|c| surface_point(c, spot))
                })
                .collect();
            // The middle of the stroking: the frame nearest the spot.
            let near = (0..path.len())
                .min_by(|&a, &b| (path[a] - spot).length().total_cmp(&(path[b] - spot).length()))
                .unwrap_or(0);
            moments.push(Moment {
                label: format!(
                    "{}: {} hand, {}, {:.1} s, {strokes} strokes",
                    k + 1,
                    e.side,
                    e.segment.as_deref().unwrap_or("?"),
                    e.t_s
                ),
                row: first + near,
                highlight: hand.limb_part().map(|(l, _)| l),
            });
            overlays.push((
                Some(k),
                Overlay::Spot {
                    p: spot,
                    normal: DVec3::from_array(*normal),
                    stroke: DVec3::from_array(*stroke),
                },
            ));
            overlays.push((Some(k), Overlay::Path(path)));
        }
        strips.push(Strip {
            stem: "idle-scratch".into(),
            title: "Scratches: the hand's path over the spot".into(),
            caption: format!(
                "The first {} scratch(es), each at the moment the hand is nearest its spot: the hand surface's \
                 path over the whole scratch (reach, strokes, return), the spot with its normal and one stroke.",
                scratches.len()
            ),
            section: Section::Idle,
            moments,
            views: vec![(View::Front, Focus::Body), (View::Side, Focus::Body)],
            overlays,
            legend: vec![
                (Swatch::Body, "body".into()),
                (Swatch::Limb, "scratching arm".into()),
                (Swatch::Path, "hand path".into()),
                (Swatch::Spot, "spot, normal and stroke".into()),
            ],
            tracked,
        });
    }
    strips.into_iter().map(|s| draw_strip(data, &mut poser, s)).collect()
}

/// Just before contact (0.1 s), contact, mid-withdrawal, withdrawn, resumed: the first row
/// after the withdrawal without the reflex layer, or, when the limb touches again before that
/// (a contact while blending back), just before that next reflex.
fn reflex_moments(data: &RunData, r: &ReflexEntry, all: &[ReflexEntry]) -> Vec<Moment> {
    let t = &data.trajectory;
    let contact = t.row_at(r.t_s);
    let withdrawn_s = r.t_s + r.duration_ms.unwrap_or(r.latency_ms + 300.0) / 1000.0;
    let start_s = r.t_s + r.latency_ms / 1000.0;
    let withdrawn = t.row_at(withdrawn_s).max(contact);
    let mid = t.row_at((start_s + withdrawn_s) / 2.0).clamp(contact, withdrawn);
    let ended = (withdrawn..t.len()).find(|&k| !t.behaviors[k].contains(Behaviors::REFLEX));
    let next =
        all.iter().filter(|x| x.limb == r.limb && x.t_s > r.t_s + 1e-9).map(|x| x.t_s).reduce(f64::min);
    let (last_name, last) = match (ended, next) {
        (Some(k), Some(n)) if t.t_s[k] >= n => ("before the next reflex", t.row_at(n - 0.1)),
        (None, Some(n)) => ("before the next reflex", t.row_at(n - 0.1)),
        (Some(k), _) => ("resumed", k),
        (None, None) => ("end of the run", t.len() - 1),
    };
    let before = t.row_at(r.t_s - 0.1).min(contact);
    [
        ("just before contact", before),
        ("contact", contact),
        ("mid-withdrawal", mid),
        ("withdrawn", withdrawn),
        (last_name, last.max(withdrawn)),
    ]
    .into_iter()
    .map(|(name, row)| Moment { label: format!("{name} · {:.2} s", t.t_s[row]), row, highlight: None })
    .collect()
}

fn custom_moments(data: &RunData, times: &[f64]) -> Vec<Moment> {
    let t = &data.trajectory;
    times
        .iter()
        .map(|&s| t.row_at(s))
        .map(|row| Moment { label: format!("{:.2} s", t.t_s[row]), row, highlight: None })
        .collect()
}

/// A point fixed to `joint`'s frame, placed at `p` at row `at`, over rows `first..=last`.
fn carried_path(
    poser: &mut BodyPoser<'_>,
    joint: Joint,
    p: DVec3,
    at: usize,
    first: usize,
    last: usize,
) -> Vec<DVec3> {
    let f = poser.frames(at);
    let local = f.orientation(joint).inverse() * (p - f.position(joint));
    (first..=last.max(first))
        .map(|r| {
            let f = poser.frames(r);
            f.position(joint) + f.orientation(joint) * local
        })
        .collect()
}

fn overlay_points(o: &Overlay) -> Vec<DVec3> {
    match o {
        Overlay::Contact { p, .. } => vec![*p],
        Overlay::Arrow { a, b, .. } => vec![*a, *b],
        Overlay::Path(points) => points.clone(),
        Overlay::Ends(a, b) => vec![*a, *b],
        Overlay::Spot { p, normal, .. } => vec![*p, *p + *normal * 0.1],
    }
}

fn draw_strip(data: &RunData, poser: &mut BodyPoser<'_>, s: Strip) -> Figure {
    let n = s.moments.len().max(1);
    let width = (2.0 * MARGIN + PANEL_W * n as f64).max(640.0);
    let panel_w = (width - 2.0 * MARGIN) / n as f64;
    let height = TITLE_H + s.views.len() as f64 * (LABEL_H + VIEW_H) + LEGEND_H;
    let mut svg = Svg::new(width, height);
    svg.text((MARGIN, 22.0), 15.0, "start", "font-weight=\"bold\" fill=\"#222\"", &s.title);

    let poses: Vec<Vec<WorldCapsule>> = s.moments.iter().map(|m| poser.capsules(m.row)).collect();
    let floor_y = poses
        .first()
        .map(|caps| caps.iter().map(|c| c.a.y.min(c.b.y) - c.radius_m).fold(f64::INFINITY, f64::min));
    // One scale for every view of the strip, so the panels compare.
    let bounds: Vec<Bounds> = s
        .views
        .iter()
        .map(|&(view, focus)| {
            let mut b = Bounds::EMPTY;
            for caps in &poses {
                match focus {
                    Focus::Body => body_bounds(view, caps, &mut b),
                    Focus::Feet => body_bounds(view, &feet(caps), &mut b),
                }
            }
            for (_, o) in &s.overlays {
                for p in overlay_points(o) {
                    let (u, v, _) = view.project(p);
                    b.add((u, v), 0.0);
                }
            }
            b.padded(if focus == Focus::Feet { 0.04 } else { 0.06 })
        })
        .collect();
    let scale = s
        .views
        .iter()
        .zip(&bounds)
        .map(|(_, b)| Viewport::fit(*b, (0.0, 0.0, panel_w - 8.0, VIEW_H - 4.0)).scale)
        .fold(f64::INFINITY, f64::min);

    let mut panels: Vec<PanelLayout> = s
        .moments
        .iter()
        .map(|m| PanelLayout { label: m.label.clone(), t_s: data.trajectory.t_s[m.row], views: Vec::new() })
        .collect();
    for (vi, (&(view, focus), b)) in s.views.iter().zip(&bounds).enumerate() {
        let y0 = TITLE_H + vi as f64 * (LABEL_H + VIEW_H);
        // The feet view is zoomed on its own; body views share the strip's scale.
        let own = Viewport::fit(*b, (0.0, 0.0, panel_w - 8.0, VIEW_H - 4.0));
        let s_px = if focus == Focus::Feet { own.scale } else { scale };
        let centre = ((b.min.0 + b.max.0) / 2.0, (b.min.1 + b.max.1) / 2.0);
        let half = ((panel_w - 8.0) / s_px / 2.0, (VIEW_H - 4.0) / s_px / 2.0);
        let fitted = Bounds {
            min: (centre.0 - half.0, centre.1 - half.1),
            max: (centre.0 + half.0, centre.1 + half.1),
        };
        for (pi, m) in s.moments.iter().enumerate() {
            let x0 = MARGIN + pi as f64 * panel_w;
            svg.text((x0 + 4.0, y0 + 14.0), 11.5, "start", "fill=\"#222\"", &m.label);
            let rect = (x0 + 4.0, y0 + LABEL_H, panel_w - 8.0, VIEW_H - 4.0);
            svg.rect(rect, "fill=\"#fafafa\" stroke=\"#c8c8c8\"");
            let vp = Viewport::fit(fitted, rect);
            let scenery = Scenery {
                hazards: &data.scene.hazards,
                t_s: data.trajectory.t_s[m.row],
                highlight: m.highlight,
                floor_y,
            };
            // From above, the legs and trunk would hide the feet the pelvis moves over.
            let shown = if focus == Focus::Feet { feet(&poses[pi]) } else { poses[pi].clone() };
            draw_view(&mut svg, view, &vp, rect, &shown, &scenery);
            let tracked_px = s.tracked.and_then(|seg| poses[pi].iter().find(|c| c.segment == seg)).map(|c| {
                let (u, v, _) = view.project((c.a + c.b) / 2.0);
                let p = vp.px((u, v));
                [p.0, p.1]
            });
            panels[pi].views.push(ViewLayout {
                view: view.caption().to_owned(),
                rect_px: [rect.0, rect.1, rect.2, rect.3],
                tracked_px,
            });
            draw_overlays(&mut svg, view, &vp, &s.overlays, pi);
            if pi == 0 {
                let zoom = if focus == Focus::Feet { format!(" · {:.0} px/m", s_px) } else { String::new() };
                svg.text(
                    (rect.0 + 4.0, rect.1 + rect.3 - 5.0),
                    10.5,
                    "start",
                    "fill=\"#555\"",
                    &format!("{}{zoom}", view.caption()),
                );
            }
        }
    }
    // The body views' scale (a zoomed feet view prints its own).
    scale_bar(&mut svg, (width - MARGIN - 4.0, TITLE_H - 10.0), scale, 0.5);
    legend(&mut svg, (MARGIN, height - LEGEND_H + 14.0), width - 2.0 * MARGIN, &s.legend);
    Figure { stem: s.stem, title: s.title, caption: s.caption, section: s.section, svg: svg.finish(), panels }
}

/// The feet's capsules.
fn feet(capsules: &[WorldCapsule]) -> Vec<WorldCapsule> {
    capsules
        .iter()
        .copied()
        .filter(|c| {
            matches!(
                c.segment,
                Segment::LHindfoot | Segment::LMiddistal | Segment::RHindfoot | Segment::RMiddistal
            )
        })
        .collect()
}

fn draw_overlays(
    svg: &mut Svg,
    view: View,
    vp: &Viewport,
    overlays: &[(Option<usize>, Overlay)],
    panel: usize,
) {
    let px = |p: DVec3| {
        let (u, v, _) = view.project(p);
        vp.px((u, v))
    };
    for (only, o) in overlays {
        if only.is_some_and(|k| k != panel) {
            continue;
        }
        match o {
            Overlay::Path(points) => {
                let pts: Vec<(f64, f64)> = points.iter().map(|&p| px(p)).collect();
                svg.polyline(
                    &pts,
                    &format!("stroke=\"{}\" stroke-width=\"1.6\" stroke-dasharray=\"4 2\" stroke-linejoin=\"round\"", TRAIL.hex()),
                );
            }
            Overlay::Ends(a, b) => {
                svg.circle(
                    px(*a),
                    3.5,
                    &format!("fill=\"#ffffff\" stroke=\"{}\" stroke-width=\"1.5\"", MARK.hex()),
                );
                let c = px(*b);
                svg.rect((c.0 - 3.5, c.1 - 3.5, 7.0, 7.0), &format!("fill=\"{}\"", MARK.hex()));
            }
            Overlay::Arrow { a, b, from } if panel >= *from => svg.arrow(px(*a), px(*b), 2.2, MARK),
            Overlay::Contact { p, from } if panel >= *from => {
                let c = px(*p);
                svg.circle(c, 5.5, &format!("fill=\"#ffffff\" stroke=\"{}\" stroke-width=\"2\"", MARK.hex()));
                svg.circle(c, 2.0, &format!("fill=\"{}\"", MARK.hex()));
            }
            Overlay::Spot { p, normal, stroke } => {
                let c = px(*p);
                svg.arrow(c, px(*p + *normal * 0.1), 1.6, MARK);
                svg.line(
                    px(*p - *stroke * 0.5),
                    px(*p + *stroke * 0.5),
                    &format!(
                        "stroke=\"{}\" stroke-width=\"3\" stroke-linecap=\"round\"",
                        HIGHLIGHT.shade(0.4).hex()
                    ),
                );
                svg.circle(c, 4.5, &format!("fill=\"#ffffff\" stroke=\"{}\" stroke-width=\"2\"", MARK.hex()));
            }
            _ => {}
        }
    }
}

fn scale_bar(svg: &mut Svg, (x_end, y): (f64, f64), px_per_m: f64, len_m: f64) {
    let len = len_m * px_per_m;
    let x0 = x_end - len;
    let ink = "stroke=\"#222\" stroke-width=\"1.5\"";
    svg.line((x0, y), (x_end, y), ink);
    svg.line((x0, y - 4.0), (x0, y + 4.0), ink);
    svg.line((x_end, y - 4.0), (x_end, y + 4.0), ink);
    svg.text((x0 - 6.0, y + 4.0), 11.0, "end", "fill=\"#222\"", &format!("{len_m} m"));
}

fn legend(svg: &mut Svg, (x, y): (f64, f64), width: f64, items: &[(Swatch, String)]) {
    let (mut cx, mut cy) = (x, y);
    for (swatch, label) in items {
        let w = 28.0 + 6.5 * label.chars().count() as f64 + 18.0;
        if cx + w > x + width {
            cx = x;
            cy += 18.0;
        }
        let mid = (cx + 10.0, cy - 4.0);
        match swatch {
            Swatch::Body | Swatch::Limb => {
                let c = if matches!(swatch, Swatch::Body) { super::body_view::BODY } else { HIGHLIGHT };
                svg.rect(
                    (cx, cy - 10.0, 20.0, 11.0),
                    &format!("fill=\"{}\" stroke=\"{}\" rx=\"5\"", c.hex(), c.shade(0.6).hex()),
                );
            }
            Swatch::Hazard => {
                let c = super::body_view::HAZARD;
                svg.rect(
                    (cx, cy - 10.0, 20.0, 11.0),
                    &format!("fill=\"{}\" stroke=\"{}\"", c.hex(), c.shade(0.5).hex()),
                );
                for k in 0..4 {
                    let x0 = cx + 2.0 + 5.0 * k as f64;
                    svg.line((x0, cy + 1.0), (x0 + 5.0, cy - 10.0), "stroke=\"#5a1a12\" stroke-width=\"1\"");
                }
            }
            Swatch::Contact => {
                svg.circle(
                    mid,
                    5.0,
                    &format!("fill=\"#ffffff\" stroke=\"{}\" stroke-width=\"2\"", MARK.hex()),
                );
                svg.circle(mid, 2.0, &format!("fill=\"{}\"", MARK.hex()));
            }
            Swatch::Arrow => svg.arrow((cx, mid.1), (cx + 22.0, mid.1), 2.0, MARK),
            Swatch::Path => svg.line(
                (cx, mid.1),
                (cx + 22.0, mid.1),
                &format!("stroke=\"{}\" stroke-width=\"1.6\" stroke-dasharray=\"4 2\"", TRAIL.hex()),
            ),
            Swatch::Spot => {
                svg.line(
                    (cx, mid.1),
                    (cx + 20.0, mid.1),
                    &format!("stroke=\"{}\" stroke-width=\"3\"", HIGHLIGHT.shade(0.4).hex()),
                );
                svg.circle(
                    mid,
                    4.0,
                    &format!("fill=\"#ffffff\" stroke=\"{}\" stroke-width=\"2\"", MARK.hex()),
                );
            }
        }
        svg.text((cx + 26.0, cy), 11.0, "start", "fill=\"#222\"", label);
        cx += w;
    }
}
