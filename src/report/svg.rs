//! Building SVG text by hand for the body views (plotters draws the charts): a few elements,
//! colours that keep apart in greyscale, and escaping.

use std::fmt::Write as _;

/// The font every figure names; [`super::render`] holds only it.
pub(crate) const FONT: &str = "DejaVu Sans";

/// An sRGB colour, 0–1 per channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rgb(pub(crate) f64, pub(crate) f64, pub(crate) f64);

impl Rgb {
    /// Mixed toward `other` by `t` (0: self, 1: other).
    pub(crate) fn mix(self, other: Rgb, t: f64) -> Rgb {
        let t = t.clamp(0.0, 1.0);
        Rgb(self.0 + (other.0 - self.0) * t, self.1 + (other.1 - self.1) * t, self.2 + (other.2 - self.2) * t)
    }

    /// Lighter by `t` (toward white).
    pub(crate) fn tint(self, t: f64) -> Rgb {
        self.mix(Rgb(1.0, 1.0, 1.0), t)
    }

    /// Darker by `t` (toward black).
    pub(crate) fn shade(self, t: f64) -> Rgb {
        self.mix(Rgb(0.0, 0.0, 0.0), t)
    }

    /// `#rrggbb`.
    pub(crate) fn hex(self) -> String {
        let c = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        format!("#{:02x}{:02x}{:02x}", c(self.0), c(self.1), c(self.2))
    }
}

/// Text safe inside an XML element or a double-quoted attribute.
pub(crate) fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// An SVG document being written, with fresh ids for gradients and clips.
pub(crate) struct Svg {
    pub(crate) body: String,
    defs: String,
    next_id: usize,
    width: f64,
    height: f64,
}

impl Svg {
    /// A white picture of `width` × `height` pixels.
    pub(crate) fn new(width: f64, height: f64) -> Svg {
        let mut svg = Svg { body: String::new(), defs: String::new(), next_id: 0, width, height };
        svg.rect((0.0, 0.0, width, height), "fill=\"#ffffff\"");
        svg
    }

    /// A fresh id.
    pub(crate) fn id(&mut self, prefix: &str) -> String {
        self.next_id += 1;
        format!("{prefix}{}", self.next_id)
    }

    /// Adds to `<defs>`.
    pub(crate) fn def(&mut self, text: &str) {
        self.defs.push_str(text);
    }

    /// A linear gradient across a capsule from `p` to `q` (pixels): edge, highlight, edge; its id.
    pub(crate) fn cylinder_gradient(&mut self, p: (f64, f64), q: (f64, f64), c: Rgb) -> String {
        let id = self.id("g");
        let _ = write!(
            self.defs,
            "<linearGradient id=\"{id}\" gradientUnits=\"userSpaceOnUse\" x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\">\
             <stop offset=\"0\" stop-color=\"{}\"/><stop offset=\"0.35\" stop-color=\"{}\"/>\
             <stop offset=\"1\" stop-color=\"{}\"/></linearGradient>",
            p.0,
            p.1,
            q.0,
            q.1,
            c.shade(0.3).hex(),
            c.tint(0.45).hex(),
            c.shade(0.45).hex()
        );
        id
    }

    /// A radial gradient lit from the upper left (a sphere); its id.
    pub(crate) fn sphere_gradient(&mut self, c: Rgb) -> String {
        let id = self.id("s");
        let _ = write!(
            self.defs,
            "<radialGradient id=\"{id}\" cx=\"0.38\" cy=\"0.35\" r=\"0.7\">\
             <stop offset=\"0\" stop-color=\"{}\"/><stop offset=\"1\" stop-color=\"{}\"/></radialGradient>",
            c.tint(0.5).hex(),
            c.shade(0.35).hex()
        );
        id
    }

    /// A clip to a rectangle; its id.
    pub(crate) fn clip_rect(&mut self, (x, y, w, h): (f64, f64, f64, f64)) -> String {
        let id = self.id("c");
        let _ = write!(
            self.defs,
            "<clipPath id=\"{id}\"><rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{w:.1}\" height=\"{h:.1}\"/></clipPath>"
        );
        id
    }

    pub(crate) fn rect(&mut self, (x, y, w, h): (f64, f64, f64, f64), attrs: &str) {
        let _ =
            write!(self.body, "<rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{w:.1}\" height=\"{h:.1}\" {attrs}/>");
    }

    pub(crate) fn line(&mut self, a: (f64, f64), b: (f64, f64), attrs: &str) {
        let _ = write!(
            self.body,
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" {attrs}/>",
            a.0, a.1, b.0, b.1
        );
    }

    pub(crate) fn circle(&mut self, c: (f64, f64), r: f64, attrs: &str) {
        let _ = write!(self.body, "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{r:.2}\" {attrs}/>", c.0, c.1);
    }

    pub(crate) fn polyline(&mut self, points: &[(f64, f64)], attrs: &str) {
        if points.len() < 2 {
            return;
        }
        self.body.push_str("<polyline points=\"");
        for p in points {
            let _ = write!(self.body, "{:.1},{:.1} ", p.0, p.1);
        }
        let _ = write!(self.body, "\" fill=\"none\" {attrs}/>");
    }

    pub(crate) fn polygon(&mut self, points: &[(f64, f64)], attrs: &str) {
        self.body.push_str("<polygon points=\"");
        for p in points {
            let _ = write!(self.body, "{:.1},{:.1} ", p.0, p.1);
        }
        let _ = write!(self.body, "\" {attrs}/>");
    }

    /// Text at `(x, y)` (its baseline), `size` pixels; `anchor` is start, middle or end.
    pub(crate) fn text(&mut self, (x, y): (f64, f64), size: f64, anchor: &str, attrs: &str, text: &str) {
        let _ = write!(
            self.body,
            "<text x=\"{x:.1}\" y=\"{y:.1}\" font-family=\"{FONT}\" font-size=\"{size}\" text-anchor=\"{anchor}\" {attrs}>{}</text>",
            escape(text)
        );
    }

    /// An arrow from `a` to `b` with a filled head.
    pub(crate) fn arrow(&mut self, a: (f64, f64), b: (f64, f64), width: f64, colour: Rgb) {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len = dx.hypot(dy);
        if len < 1.0 {
            return;
        }
        let (ux, uy) = (dx / len, dy / len);
        let head = (4.0 * width).min(len * 0.6);
        let base = (b.0 - ux * head, b.1 - uy * head);
        let hw = head * 0.5;
        let c = colour.hex();
        self.line(a, base, &format!("stroke=\"{c}\" stroke-width=\"{width}\" stroke-linecap=\"round\""));
        self.polygon(
            &[b, (base.0 - uy * hw, base.1 + ux * hw), (base.0 + uy * hw, base.1 - ux * hw)],
            &format!("fill=\"{c}\""),
        );
    }

    /// The finished document.
    pub(crate) fn finish(self) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\"><defs>{}</defs>{}</svg>",
            self.defs,
            self.body,
            w = self.width,
            h = self.height
        )
    }
}

/// The SVG path of a capsule seen from the side: a stadium around `a`–`b` of radius `r` (pixels).
pub(crate) fn stadium(a: (f64, f64), b: (f64, f64), r: f64) -> String {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = dx.hypot(dy);
    if len < 1e-3 {
        return format!(
            "M{:.1},{:.1}a{r:.1},{r:.1} 0 1,0 {:.1},0a{r:.1},{r:.1} 0 1,0 {:.1},0Z",
            a.0 - r,
            a.1,
            2.0 * r,
            -2.0 * r
        );
    }
    // n: the unit normal; each end is a half circle bulging away from the other end.
    let (nx, ny) = (-dy / len * r, dx / len * r);
    format!(
        "M{:.1},{:.1}L{:.1},{:.1}A{r:.1},{r:.1} 0 0,0 {:.1},{:.1}L{:.1},{:.1}A{r:.1},{r:.1} 0 0,0 {:.1},{:.1}Z",
        a.0 + nx,
        a.1 + ny,
        b.0 + nx,
        b.1 + ny,
        b.0 - nx,
        b.1 - ny,
        a.0 - nx,
        a.1 - ny,
        a.0 + nx,
        a.1 + ny
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_and_escapes() {
        assert_eq!(Rgb(1.0, 0.5, 0.0).hex(), "#ff8000");
        assert_eq!(Rgb(0.0, 0.0, 0.0).tint(1.0).hex(), "#ffffff");
        assert_eq!(escape("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
    }

    #[test]
    fn a_document_parses_as_xml() {
        let mut s = Svg::new(200.0, 100.0);
        let g = s.cylinder_gradient((0.0, 0.0), (0.0, 10.0), Rgb(0.5, 0.5, 0.5));
        s.body.push_str(&format!(
            "<path d=\"{}\" fill=\"url(#{g})\"/>",
            stadium((10.0, 10.0), (50.0, 40.0), 5.0)
        ));
        s.body.push_str(&format!("<path d=\"{}\"/>", stadium((10.0, 10.0), (10.0, 10.0), 5.0)));
        s.text((5.0, 5.0), 12.0, "start", "", "t < 1 s & \"x\"");
        s.arrow((0.0, 0.0), (30.0, 40.0), 2.0, Rgb(0.1, 0.1, 0.1));
        let text = s.finish();
        let doc = roxmltree::Document::parse(&text).unwrap();
        assert_eq!(doc.root_element().tag_name().name(), "svg");
        assert!(doc.descendants().any(|n| n.text() == Some("t < 1 s & \"x\"")));
    }
}
