//! Shared plotting set-up for the PNG reports of dcm-sim, dcm-stack and dcm-bench: plotters
//! draws text with ab_glyph, which needs a font registered at run time; the DejaVu Sans font
//! (licence in `assets/DejaVuSans.LICENSE`) is bundled so a plot renders the same on a
//! machine without system fonts.

#![warn(missing_docs)]

use plotters::style::{FontStyle, RGBColor};
use std::sync::Once;

static FONT: Once = Once::new();

/// The bundled font's bytes.
pub const DEJAVU_SANS: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the bundled font as "sans-serif" (once per process; later calls do nothing). A
/// font that fails to load only loses the labels, so the error is dropped.
pub fn register_font() {
    FONT.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, DEJAVU_SANS);
    });
}

/// The reports' series palette (matplotlib's "tab10" order).
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];

/// Colour of series `i` (the palette repeats).
pub fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_bundled_font_is_a_truetype_file() {
        // TrueType files start with the sfnt version 0x00010000.
        assert_eq!(&super::DEJAVU_SANS[..4], &[0, 1, 0, 0]);
        super::register_font();
        super::register_font();
    }
}
