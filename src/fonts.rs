//! The TrueType font that bitmap figures write their text with: the first of
//! `ROWGUARD_FONT` and the usual DejaVu Sans paths that reads, registered with plotters
//! once (the suite's figures and the recorded scenes' pictures share it).

use plotters::style::FontStyle;
use std::sync::OnceLock;

const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers the font as plotters' `sans-serif` once; `Err` says why none could be.
pub fn register() -> Result<(), String> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let candidates: Vec<String> = std::env::var("ROWGUARD_FONT")
            .into_iter()
            .chain(FONT_PATHS.iter().map(|s| s.to_string()))
            .collect();
        for path in &candidates {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(format!(
            "no TrueType font found (tried ROWGUARD_FONT and {})",
            FONT_PATHS.join(", ")
        ))
    })
    .clone()
}
