//! The learning curve as an SVG (one panel per series, stacked), rewritten after every test
//! round so a run in progress can be watched in a browser. Hand-written: 60 lines of SVG beat
//! a plotting crate and its font stack for two polylines.

use std::fmt::Write;

/// One panel: a title and (x, y) points.
pub struct Series {
    pub title: String,
    pub points: Vec<(f64, f64)>,
}

const W: f64 = 640.0;
const H: f64 = 200.0;
const PAD: f64 = 48.0;

/// Panels stacked vertically, sharing the x axis (`x_label`).
pub fn svg(x_label: &str, panels: &[Series]) -> String {
    let height = H * panels.len() as f64 + 24.0;
    let mut s = format!(r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{height}" font-family="sans-serif" font-size="11"><rect width="100%" height="100%" fill="white"/>"#);
    for (i, p) in panels.iter().enumerate() {
        let top = H * i as f64;
        let finite: Vec<(f64, f64)> = p.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
        let (x0, x1) = bounds(finite.iter().map(|p| p.0));
        let (y0, y1) = bounds(finite.iter().map(|p| p.1));
        let (left, right, y_top, y_bottom) = (PAD, W - 12.0, top + 22.0, top + H - 22.0);
        let px = |x: f64| left + (x - x0) / (x1 - x0) * (right - left);
        let py = |y: f64| y_bottom - (y - y0) / (y1 - y0) * (y_bottom - y_top);
        let _ = write!(s, r#"<text x="{left}" y="{}" font-weight="bold">{}</text>"#, top + 14.0, p.title);
        let _ = write!(s, r##"<rect x="{left}" y="{y_top}" width="{}" height="{}" fill="none" stroke="#999"/>"##, right - left, y_bottom - y_top);
        for (y, anchor) in [(y0, y_bottom), (y1, y_top + 8.0)] {
            let _ = write!(s, r#"<text x="{}" y="{anchor}" text-anchor="end">{}</text>"#, left - 4.0, label(y));
        }
        if y0 < 0.0 && y1 > 0.0 {
            let _ = write!(s, r##"<line x1="{left}" x2="{right}" y1="{0:.1}" y2="{0:.1}" stroke="#ccc"/>"##, py(0.0));
        }
        let line: Vec<String> = finite.iter().map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y))).collect();
        let _ = write!(s, r##"<polyline points="{}" fill="none" stroke="#1f5fa8" stroke-width="1.5"/>"##, line.join(" "));
        if i + 1 == panels.len() {
            let _ = write!(s, r#"<text x="{left}" y="{}">{}</text><text x="{right}" y="{0}" text-anchor="end">{}</text>"#, y_bottom + 14.0, label(x0), label(x1));
            let _ = write!(s, r#"<text x="{}" y="{}" text-anchor="middle">{x_label}</text>"#, (left + right) / 2.0, y_bottom + 14.0);
        }
    }
    s.push_str("</svg>\n");
    s
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        (0.0, 1.0)
    } else if hi - lo < 1e-9 {
        (lo - 1.0, hi + 1.0)
    } else {
        (lo, hi)
    }
}

fn label(v: f64) -> String {
    match v.abs() {
        a if a >= 1000.0 => format!("{:.0}k", v / 1000.0),
        a if a >= 10.0 => format!("{v:.1}"),
        _ => format!("{v:.3}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_polyline_per_panel_scaled_into_the_frame() {
        let svg = svg("step", &[Series { title: "return".into(), points: vec![(0.0, -5.0), (10.0, 5.0)] }, Series { title: "m".into(), points: vec![(0.0, f64::NAN), (10.0, 1.0)] }]);
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert!(svg.contains("48.0,178.0 628.0,22.0"), "{svg}");
        assert!(!svg.contains("NaN"));
    }
}
