//! The posed body as shaded capsules, and the hazards, in one orthographic view: hand-built SVG
//! (stadiums with a cylinder gradient, painter's order), since no plotting crate draws capsules.

use std::fmt::Write as _;

use glam::{DQuat, DVec3};

use super::project::{Bounds, View, Viewport};
use super::run_data::RunData;
use super::svg::{Rgb, Svg, stadium};
use crate::record::scene::{SceneHazard, ScenePoser, SceneShape};
use crate::skeleton::{Frames, Joint, Limb, Segment};

/// The body's colour; the highlighted limb's is much darker, so the two part in greyscale too.
pub(crate) const BODY: Rgb = Rgb(0.80, 0.76, 0.70);
/// The limb a figure is about (the withdrawing or scratching one).
pub(crate) const HIGHLIGHT: Rgb = Rgb(0.16, 0.36, 0.62);
/// Hazards: a mid red, hatched, so they read as hazards without colour.
pub(crate) const HAZARD: Rgb = Rgb(0.86, 0.30, 0.22);

/// A segment's capsule in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct WorldCapsule {
    pub(crate) segment: Segment,
    pub(crate) a: DVec3,
    pub(crate) b: DVec3,
    pub(crate) radius_m: f64,
}

/// Poses the scene's body from the trajectory's rows.
pub(crate) struct BodyPoser<'a> {
    data: &'a RunData,
    poser: ScenePoser,
    frames: Frames,
    /// Per scene segment: the segment, its joint, its capsule ends (joint frame) and radius.
    segments: Vec<(Segment, Joint, DVec3, DVec3, f64)>,
}

impl<'a> BodyPoser<'a> {
    pub(crate) fn new(data: &'a RunData) -> BodyPoser<'a> {
        let segments = data
            .scene
            .segments
            .iter()
            .filter_map(|s| {
                Some((
                    Segment::from_name(&s.name)?,
                    Joint::from_canonical(&s.joint)?,
                    DVec3::from_array(s.a),
                    DVec3::from_array(s.b),
                    s.radius_m,
                ))
            })
            .collect();
        BodyPoser { data, poser: data.poser(), frames: Frames::default(), segments }
    }

    /// The frames of row `r`.
    pub(crate) fn frames(&mut self, r: usize) -> &Frames {
        let t = &self.data.trajectory;
        self.poser.frames(t.present_row(r), DVec3::from_array(t.root_m[r]), &mut self.frames);
        &self.frames
    }

    /// The capsules of row `r`.
    pub(crate) fn capsules(&mut self, r: usize) -> Vec<WorldCapsule> {
        self.frames(r);
        let f = &self.frames;
        self.segments
            .iter()
            .map(|&(segment, joint, a, b, radius_m)| {
                let (p, q) = (f.position(joint), f.orientation(joint));
                WorldCapsule { segment, a: p + q * a, b: p + q * b, radius_m }
            })
            .collect()
    }
}

/// The capsule's surface point nearest `target` (its core's nearest point moved one radius
/// toward it): where a hand touches a spot.
pub(crate) fn surface_point(c: &WorldCapsule, target: DVec3) -> DVec3 {
    let ab = c.b - c.a;
    let t = ((target - c.a).dot(ab) / ab.length_squared().max(1e-18)).clamp(0.0, 1.0);
    let core = c.a + ab * t;
    core + (target - core).normalize_or_zero() * c.radius_m
}

/// The bounds of capsules in a view.
pub(crate) fn body_bounds(view: View, capsules: &[WorldCapsule], bounds: &mut Bounds) {
    for c in capsules {
        for p in [c.a, c.b] {
            let (u, v, _) = view.project(p);
            bounds.add((u, v), c.radius_m);
        }
    }
}

/// What to draw in one view besides the body.
pub(crate) struct Scenery<'a> {
    /// The hazards, placed at `t_s`.
    pub(crate) hazards: &'a [SceneHazard],
    /// Run time of the picture, s.
    pub(crate) t_s: f64,
    /// The limb drawn in [`HIGHLIGHT`].
    pub(crate) highlight: Option<Limb>,
    /// The floor's height, metres (a line), if known.
    pub(crate) floor_y: Option<f64>,
}

/// Draws the body and hazards of one view into the pixel rectangle `rect` of `svg`, clipped to it.
pub(crate) fn draw_view(
    svg: &mut Svg,
    view: View,
    vp: &Viewport,
    rect: (f64, f64, f64, f64),
    capsules: &[WorldCapsule],
    scenery: &Scenery<'_>,
) {
    let clip = svg.clip_rect(rect);
    let _ = write!(svg.body, "<g clip-path=\"url(#{clip})\">");
    if let Some(y) = scenery.floor_y.filter(|_| view != View::Top) {
        let (_, py) = vp.px((0.0, y));
        svg.rect((rect.0, py, rect.2, (rect.1 + rect.3 - py).max(0.0)), "fill=\"#ecebe8\"");
        svg.line((rect.0, py), (rect.0 + rect.2, py), "stroke=\"#8a8a8a\" stroke-width=\"1\"");
    }
    // Painter's order over body and hazards: far first.
    let mut items: Vec<(f64, Item<'_>)> = Vec::with_capacity(capsules.len() + scenery.hazards.len());
    for c in capsules {
        items.push(((view.project(c.a).2 + view.project(c.b).2) / 2.0, Item::Body(c)));
    }
    for h in scenery.hazards {
        let offset = h.offset_at(scenery.t_s);
        items.push((view.project(hazard_centre(&h.shape) + offset).2, Item::Hazard(h, offset)));
    }
    items.sort_by(|a, b| a.0.total_cmp(&b.0));
    let depths: Vec<f64> = items.iter().map(|i| i.0).collect();
    let (near, far) =
        depths.iter().fold((f64::NEG_INFINITY, f64::INFINITY), |(n, f), &d| (n.max(d), f.min(d)));
    for (depth, item) in items {
        // Nearer is a little lighter: overlapping limbs part.
        let lift = if near > far { 0.25 * (depth - far) / (near - far) } else { 0.0 };
        match item {
            Item::Body(c) => {
                let base = match (scenery.highlight, c.segment.limb_part()) {
                    (Some(h), Some((l, _))) if h == l => HIGHLIGHT,
                    _ => BODY,
                };
                capsule(svg, view, vp, (c.a, c.b, c.radius_m), base.tint(lift), 0.9);
            }
            Item::Hazard(h, offset) => hazard(svg, view, vp, h, offset),
        }
    }
    svg.body.push_str("</g>");
}

enum Item<'a> {
    Body(&'a WorldCapsule),
    Hazard(&'a SceneHazard, DVec3),
}

/// A shaded capsule (world ends and radius) with an outline.
fn capsule(svg: &mut Svg, view: View, vp: &Viewport, (a, b, r): (DVec3, DVec3, f64), c: Rgb, outline: f64) {
    let (pa, pb) = (vp.px(uv(view, a)), vp.px(uv(view, b)));
    let rp = r * vp.scale;
    let (dx, dy) = (pb.0 - pa.0, pb.1 - pa.1);
    let len = dx.hypot(dy);
    let (nx, ny) = if len > 1e-3 { (-dy / len, dx / len) } else { (0.7, -0.7) };
    let mid = ((pa.0 + pb.0) / 2.0, (pa.1 + pb.1) / 2.0);
    let g = svg.cylinder_gradient((mid.0 + nx * rp, mid.1 + ny * rp), (mid.0 - nx * rp, mid.1 - ny * rp), c);
    let _ = write!(
        svg.body,
        "<path d=\"{}\" fill=\"url(#{g})\" stroke=\"{}\" stroke-width=\"{outline}\"/>",
        stadium(pa, pb, rp),
        c.shade(0.6).hex()
    );
}

fn uv(view: View, p: DVec3) -> (f64, f64) {
    let (u, v, _) = view.project(p);
    (u, v)
}

/// A hatch pattern's id (diagonal dark lines), made once per document by the caller's ids.
fn hatch(svg: &mut Svg) -> String {
    let id = svg.id("h");
    svg.def(&format!(
        "<pattern id=\"{id}\" patternUnits=\"userSpaceOnUse\" width=\"6\" height=\"6\" patternTransform=\"rotate(45)\">\
         <line x1=\"0\" y1=\"0\" x2=\"0\" y2=\"6\" stroke=\"{}\" stroke-width=\"1.6\" stroke-opacity=\"0.55\"/></pattern>",
        HAZARD.shade(0.6).hex()
    ));
    id
}

/// The middle of a shape at rest.
pub(crate) fn hazard_centre(shape: &SceneShape) -> DVec3 {
    match shape {
        SceneShape::Sphere { center, .. } | SceneShape::Box { center, .. } => DVec3::from_array(*center),
        SceneShape::Capsule { a, b, .. } => (DVec3::from_array(*a) + DVec3::from_array(*b)) / 2.0,
        SceneShape::Mesh { vertices, .. } => {
            vertices.iter().map(|v| DVec3::from_array(*v)).sum::<DVec3>() / vertices.len().max(1) as f64
        }
    }
}

/// A hazard: its shape, hatched, and for spheres and capsules its margin as a dashed outline.
fn hazard(svg: &mut Svg, view: View, vp: &Viewport, h: &SceneHazard, offset: DVec3) {
    let edge = HAZARD.shade(0.5).hex();
    let dashed = format!("fill=\"none\" stroke=\"{edge}\" stroke-width=\"1\" stroke-dasharray=\"3 2\"");
    let hatch = hatch(svg);
    match &h.shape {
        SceneShape::Sphere { center, radius_m } => {
            let c = vp.px(uv(view, DVec3::from_array(*center) + offset));
            let g = svg.sphere_gradient(HAZARD);
            svg.circle(c, radius_m * vp.scale, &format!("fill=\"url(#{g})\" stroke=\"{edge}\""));
            svg.circle(c, radius_m * vp.scale, &format!("fill=\"url(#{hatch})\""));
            svg.circle(c, (radius_m + h.margin_m) * vp.scale, &dashed);
        }
        SceneShape::Capsule { a, b, radius_m } => {
            let (a, b) = (DVec3::from_array(*a) + offset, DVec3::from_array(*b) + offset);
            capsule(svg, view, vp, (a, b, *radius_m), HAZARD, 1.0);
            let (pa, pb) = (vp.px(uv(view, a)), vp.px(uv(view, b)));
            let _ = write!(
                svg.body,
                "<path d=\"{}\" fill=\"url(#{hatch})\"/>",
                stadium(pa, pb, radius_m * vp.scale)
            );
            let _ = write!(
                svg.body,
                "<path d=\"{}\" {dashed}/>",
                stadium(pa, pb, (radius_m + h.margin_m) * vp.scale)
            );
        }
        SceneShape::Box { center, half_extents_m, rotation } => {
            let q = DQuat::from_array(*rotation);
            let (c, e) = (DVec3::from_array(*center) + offset, DVec3::from_array(*half_extents_m));
            let corners: Vec<(f64, f64)> = (0..8)
                .map(|k| {
                    let s = DVec3::new(
                        if k & 1 == 0 { -1.0 } else { 1.0 },
                        if k & 2 == 0 { -1.0 } else { 1.0 },
                        if k & 4 == 0 { -1.0 } else { 1.0 },
                    );
                    vp.px(uv(view, c + q * (e * s)))
                })
                .collect();
            let hull = convex_hull(corners);
            svg.polygon(&hull, &format!("fill=\"{}\" stroke=\"{edge}\"", HAZARD.tint(0.2).hex()));
            svg.polygon(&hull, &format!("fill=\"url(#{hatch})\""));
        }
        SceneShape::Mesh { vertices, triangles } => {
            let (_, _, toward) = view.axes();
            let v = |i: u32| vertices.get(i as usize).map(|p| DVec3::from_array(*p) + offset);
            let mut faces: Vec<(f64, [DVec3; 3], f64)> = triangles
                .iter()
                .filter_map(|t| {
                    let (a, b, c) = (v(t[0])?, v(t[1])?, v(t[2])?);
                    let n = (b - a).cross(c - a).normalize_or_zero();
                    // Faces turned away are hidden behind the front ones of a closed mesh.
                    (n.dot(toward) > 0.0).then(|| ((a + b + c).dot(toward) / 3.0, [a, b, c], n.dot(toward)))
                })
                .collect();
            faces.sort_by(|a, b| a.0.total_cmp(&b.0));
            for (_, [a, b, c], facing) in &faces {
                let pts = [vp.px(uv(view, *a)), vp.px(uv(view, *b)), vp.px(uv(view, *c))];
                let fill = HAZARD.shade(0.35 * (1.0 - facing)).hex();
                svg.polygon(&pts, &format!("fill=\"{fill}\" stroke=\"{fill}\" stroke-width=\"0.4\""));
            }
            let all: Vec<(f64, f64)> = faces.iter().flat_map(|f| f.1).map(|p| vp.px(uv(view, p))).collect();
            svg.polygon(&convex_hull(all), &format!("fill=\"url(#{hatch})\" stroke=\"{edge}\""));
        }
    }
}

/// The convex hull of points, counter-clockwise (Andrew's monotone chain).
pub(crate) fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.retain(|p| p.0.is_finite() && p.1.is_finite());
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross =
        |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hull_keeps_the_corners_only() {
        let pts = vec![(0.0, 0.0), (2.0, 0.0), (1.0, 1.0), (2.0, 2.0), (0.0, 2.0), (1.0, 0.5), (0.0, 0.0)];
        let hull = convex_hull(pts);
        assert_eq!(hull.len(), 4, "{hull:?}");
        for c in [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)] {
            assert!(hull.contains(&c));
        }
    }

    #[test]
    fn a_surface_point_is_one_radius_off_the_core() {
        let c = WorldCapsule { segment: Segment::RHand, a: DVec3::ZERO, b: DVec3::Y, radius_m: 0.1 };
        let p = surface_point(&c, DVec3::new(1.0, 0.5, 0.0));
        assert!((p - DVec3::new(0.1, 0.5, 0.0)).length() < 1e-12);
        let p = surface_point(&c, DVec3::new(0.0, 3.0, 0.0));
        assert!((p - DVec3::new(0.0, 1.1, 0.0)).length() < 1e-12, "beyond an end: off the end cap");
    }
}
