//! Number formats of the DCM-RSSI files, reproduced exactly.
//!
//! - `router_{Col}{Row}.txt`: receiver positions as C's `%g` (six significant digits, e.g.
//!   `-0.755215`, `4.22256`, `0.0277969`), map pixels as integers, RSSI with one decimal
//!   (`-38.0`), tab-separated, `\n` line ends.
//! - `router_info.csv`: positions in their shortest form (`-4.5`, `-0.12`).
//! - Pixels of a position follow the files' own convention: column
//!   `floor((x - origin_x) / res)`, row `height - floor((y - origin_y) / res)`.

use dcm_core::Vec2;

/// `v` as C's `printf("%g", v)`: six significant digits, trailing zeros removed, exponent
/// form below 1e-4 and from 1e6.
pub fn g6(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v.is_finite() {
            "0".into()
        } else {
            format!("{v}")
        };
    }
    let sci = format!("{v:.5e}");
    let (mantissa, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    if !(-4..6).contains(&exp) {
        let m = strip_zeros(mantissa);
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{m}e{sign}{:02}", exp.abs())
    } else {
        let decimals = (5 - exp) as usize;
        strip_zeros(&format!("{v:.decimals$}")).to_string()
    }
}

fn strip_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

/// `v` rounded to 4 decimals in its shortest form (`-0.12`, `4.2`, `0`).
pub fn short(v: f64) -> String {
    let r = (v * 1e4).round() / 1e4;
    let r = if r == 0.0 { 0.0 } else { r };
    format!("{r}")
}

/// The value `short(v)` denotes.
pub fn short_value(v: f64) -> f64 {
    short(v).parse().unwrap_or(v)
}

/// The value `g6(v)` denotes.
pub fn g6_value(v: f64) -> f64 {
    g6(v).parse().unwrap_or(v)
}

/// Map pixel of a position in the DCM-RSSI files' convention, computed as they were: a plain
/// floating-point floor, which reproduces all 99 rows of the shipped `router_info.csv`
/// (including its edge cases: -2.1 m lies in column 57 there, (-2.1 + 5) / 0.05 being
/// 57.999...).
pub fn dataset_pixel(p: Vec2, origin: Vec2, resolution: f64, height: usize) -> (i64, i64) {
    let col = ((p.x - origin.x) / resolution).floor() as i64;
    let row = height as i64 - ((p.y - origin.y) / resolution).floor() as i64;
    (col, row)
}

/// A YAML float as the shipped map writes it (`-5.0`, `0.05`).
pub fn yaml_float(v: f64) -> String {
    let v = if v == 0.0 { 0.0 } else { v };
    format!("{v:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn g6_matches_printf() {
        for (v, s) in [
            (-0.755215, "-0.755215"),
            (4.22256, "4.22256"),
            (0.0277969, "0.0277969"),
            (-0.627513, "-0.627513"),
            (-4.5, "-4.5"),
            (1.0, "1"),
            (9.999996, "10"),
            (123456.7, "123457"),
            (1234567.0, "1.23457e+06"),
            (0.00003, "3e-05"),
            (-0.0001, "-0.0001"),
            (0.0, "0"),
        ] {
            assert_eq!(g6(v), s, "{v}");
        }
        // The loader parses the exponent form.
        assert_eq!("3e-05".parse::<f64>().unwrap(), 0.00003);
    }

    #[test]
    fn short_and_pixels() {
        assert_eq!(short(-0.6000000000000001), "-0.6");
        assert_eq!(short(-0.00001), "0");
        assert_eq!(short(4.2), "4.2");
        // The shipped router_info.csv: (-4.5, -0.12) -> pixel (10, 96) in a 118-row map.
        let o = Vec2::new(-5.0, -1.25);
        assert_eq!(
            dataset_pixel(Vec2::new(-4.5, -0.12), o, 0.05, 118),
            (10, 96)
        );
        assert_eq!(
            dataset_pixel(Vec2::new(-0.755215, 4.22256), o, 0.05, 118),
            (84, 9)
        );
        assert_eq!(yaml_float(-5.0), "-5.0");
        assert_eq!(yaml_float(0.05), "0.05");
        assert_eq!(yaml_float(-0.0), "0.0");
    }
}
