//! Small SVG charts where people would rather look than read: curves over
//! time (joint angles) and histograms (residuals, bar lengths).
//!
//! Each function returns an `<svg>` element as text, sized by its `viewBox`
//! so it scales with its container; axes carry their units.

use std::fmt::Write as _;

/// Chart size in SVG units.
const WIDTH: f64 = 420.0;
const HEIGHT: f64 = 200.0;
/// Margins: left for the y labels, bottom for the x labels.
const LEFT: f64 = 48.0;
const BOTTOM: f64 = 28.0;
const TOP: f64 = 22.0;
const RIGHT: f64 = 10.0;

/// Line colours, in order.
const COLOURS: [&str; 6] = [
    "#ff8c1a", "#1accff", "#f233d9", "#35e06f", "#e5c07b", "#a3b1c6",
];

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The range of the finite `values`, widened when flat.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (low, high) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
    if !low.is_finite() {
        return (0.0, 1.0);
    }
    if high - low < 1e-9 {
        return (low - 0.5, high + 0.5);
    }
    (low, high)
}

fn frame(svg: &mut String, id: &str, title: &str, x_label: &str, y: (f64, f64), y_unit: &str) {
    let _ = write!(
        svg,
        r#"<svg id="{id}" class="plot" viewBox="0 0 {WIDTH} {HEIGHT}" role="img" aria-label="{title}" xmlns="http://www.w3.org/2000/svg">"#
    );
    let _ = write!(
        svg,
        r##"<text x="{LEFT}" y="14" fill="#d8dee9" font-size="12">{}</text>"##,
        escape(title)
    );
    let (x0, y0, x1, y1) = (LEFT, HEIGHT - BOTTOM, WIDTH - RIGHT, TOP);
    let _ = write!(
        svg,
        r##"<path d="M{x0} {y1}V{y0}H{x1}" stroke="#4c566a" fill="none"/>"##
    );
    for (value, at) in [(y.0, y0), (y.1, y1)] {
        let _ = write!(
            svg,
            r##"<text x="{}" y="{}" fill="#8390a5" font-size="10" text-anchor="end">{value:.3} {}</text>"##,
            x0 - 4.0,
            at + 3.0,
            escape(y_unit)
        );
    }
    let _ = write!(
        svg,
        r##"<text x="{}" y="{}" fill="#8390a5" font-size="10" text-anchor="middle">{}</text>"##,
        f64::midpoint(x0, x1),
        HEIGHT - 8.0,
        escape(x_label)
    );
}

/// Curves over a common x axis (index × `x_step` in `x_unit`); each series
/// is (name, values).
#[must_use]
pub fn curves(
    id: &str,
    title: &str,
    series: &[(String, Vec<f64>)],
    x_step: f64,
    x_unit: &str,
    y_unit: &str,
) -> String {
    let y = range(series.iter().flat_map(|(_, v)| v.iter().copied()));
    let length = series.iter().map(|(_, v)| v.len()).max().unwrap_or(0);
    let mut svg = String::new();
    let span = (length.saturating_sub(1)) as f64 * x_step;
    frame(
        &mut svg,
        id,
        title,
        &format!("0 – {span:.2} {x_unit}"),
        y,
        y_unit,
    );
    let (x0, y0, x1, y1) = (LEFT, HEIGHT - BOTTOM, WIDTH - RIGHT, TOP);
    for (k, (name, values)) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let mut path = String::new();
        for (i, v) in values.iter().enumerate() {
            if !v.is_finite() {
                continue;
            }
            let px = x0 + (x1 - x0) * i as f64 / (length.max(2) - 1) as f64;
            let py = y0 + (y1 - y0) * (v - y.0) / (y.1 - y.0);
            let _ = write!(
                path,
                "{}{px:.1} {py:.1}",
                if path.is_empty() { "M" } else { "L" }
            );
        }
        let _ = write!(
            svg,
            r#"<path d="{path}" stroke="{colour}" stroke-width="1.5" fill="none"><title>{}</title></path>"#,
            escape(name)
        );
        let _ = write!(
            svg,
            r#"<text x="{}" y="{}" fill="{colour}" font-size="10">{}</text>"#,
            x0 + 6.0 + (k % 3) as f64 * 120.0,
            y1 + 10.0 + (k / 3) as f64 * 11.0,
            escape(name)
        );
    }
    svg.push_str("</svg>");
    svg
}

/// A histogram of `values` in `bins` equal bins; the x axis in `unit`.
#[must_use]
pub fn histogram(id: &str, title: &str, values: &[f64], bins: usize, unit: &str) -> String {
    let bins = bins.max(1);
    let (low, high) = range(values.iter().copied());
    let mut counts = vec![0_usize; bins];
    for v in values.iter().filter(|v| v.is_finite()) {
        let bin = (((v - low) / (high - low)) * bins as f64) as usize;
        counts[bin.min(bins - 1)] += 1;
    }
    let most = counts.iter().copied().max().unwrap_or(1).max(1);
    let mut svg = String::new();
    frame(
        &mut svg,
        id,
        title,
        &format!("{low:.4} – {high:.4} {unit} ({} values)", values.len()),
        (0.0, most as f64),
        "",
    );
    let (x0, y0, x1, y1) = (LEFT, HEIGHT - BOTTOM, WIDTH - RIGHT, TOP);
    let width = (x1 - x0) / bins as f64;
    for (k, count) in counts.iter().enumerate() {
        let height = (y0 - y1) * *count as f64 / most as f64;
        let _ = write!(
            svg,
            r##"<rect class="bin" x="{:.1}" y="{:.1}" width="{:.1}" height="{height:.1}" fill="#1accff"><title>{count}</title></rect>"##,
            x0 + k as f64 * width + 0.5,
            y0 - height,
            (width - 1.0).max(0.5)
        );
    }
    svg.push_str("</svg>");
    svg
}
