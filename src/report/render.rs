//! SVG → PNG and SVG → the HTML's inline SVG, with the embedded font only: usvg parses each
//! figure with a font database holding DejaVu Sans and nothing else (no system font is looked
//! up), resvg rasterises it, and usvg's writer gives it back with the text as outlines, so a
//! browser needs no font either.

use std::sync::{Arc, OnceLock};

use resvg::tiny_skia::{Color, Pixmap, Transform};
use resvg::usvg::{self, fontdb};

use super::svg::FONT;

/// DejaVu Sans (Bitstream Vera licence; `data/fonts/`, `data/licenses/dejavu-fonts-LICENSE.txt`).
static FONT_DATA: &[u8] = include_bytes!("../../data/fonts/DejaVuSans.ttf");

/// The font database: the embedded font, as every generic family.
fn fonts() -> Arc<fontdb::Database> {
    static DB: OnceLock<Arc<fontdb::Database>> = OnceLock::new();
    DB.get_or_init(|| {
        let mut db = fontdb::Database::new();
        db.load_font_data(FONT_DATA.to_vec());
        db.set_sans_serif_family(FONT);
        db.set_serif_family(FONT);
        db.set_monospace_family(FONT);
        db.set_cursive_family(FONT);
        db.set_fantasy_family(FONT);
        Arc::new(db)
    })
    .clone()
}

/// A figure rendered: the PNG's bytes and size, and its SVG with text as paths.
pub(crate) struct Rendered {
    pub(crate) png: Vec<u8>,
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) inline_svg: String,
}

/// Renders `svg`; `id_prefix` keeps its ids apart from the other figures' in one HTML page.
pub(crate) fn render(svg: &str, id_prefix: &str) -> Result<Rendered, String> {
    let opt = usvg::Options {
        font_family: FONT.to_owned(),
        fontdb: fonts(),
        // Nothing outside the document is resolved: no file, no image.
        resources_dir: None,
        image_href_resolver: usvg::ImageHrefResolver {
            resolve_data: Box::new(|_, _, _| None),
            resolve_string: Box::new(|_, _| None),
        },
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_str(svg, &opt).map_err(|e| format!("the SVG does not parse: {e}"))?;
    let size = tree.size().to_int_size();
    let (width, height) = (size.width(), size.height());
    let mut pixmap =
        Pixmap::new(width, height).ok_or_else(|| format!("cannot make a {width} × {height} picture"))?;
    pixmap.fill(Color::WHITE);
    resvg::render(&tree, Transform::identity(), &mut pixmap.as_mut());
    let png = encode_png(&pixmap).map_err(|e| format!("PNG encoding: {e}"))?;
    // Tenths of a pixel are finer than a screen shows, and keep the page a third the size.
    let write = usvg::WriteOptions {
        id_prefix: Some(id_prefix.to_owned()),
        preserve_text: false,
        coordinates_precision: 1,
        transforms_precision: 4,
        ..Default::default()
    };
    let inline_svg = tree.to_string(&write);
    Ok(Rendered { png, width, height, inline_svg })
}

/// The picture as an RGB PNG: the background is opaque, so the alpha channel carries nothing;
/// png's fast deflate is several times quicker than the default and not much larger on
/// figures like these (flat colours).
fn encode_png(pixmap: &Pixmap) -> Result<Vec<u8>, png::EncodingError> {
    let rgb: Vec<u8> = pixmap.data().chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
    let mut out = Vec::with_capacity(rgb.len() / 8);
    let mut enc = png::Encoder::new(&mut out, pixmap.width(), pixmap.height());
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut w = enc.write_header()?;
    w.write_image_data(&rgb)?;
    w.finish()?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_drawn_with_the_embedded_font_and_written_as_paths() {
        let svg = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"200\" height=\"60\">\
             <text x=\"10\" y=\"40\" font-family=\"sans-serif\" font-size=\"30\">Reflex</text></svg>";
        let r = render(svg, "t-").unwrap();
        assert_eq!((r.width, r.height), (200, 60));
        let img = Pixmap::decode_png(&r.png).unwrap();
        let dark = img.pixels().iter().filter(|p| p.red() < 100).count();
        assert!(dark > 200, "the text was drawn: {dark} dark pixels");
        assert!(!r.inline_svg.contains("<text"), "text became outlines");
        assert!(r.inline_svg.contains("<path"));
        roxmltree::Document::parse(&r.inline_svg).unwrap();
    }
}
