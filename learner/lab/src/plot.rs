//! Pictures, drawn with plotters, each written as SVG (for a browser, sharp at any size) and PNG
//! (for a report or a chat): learning curves (panels of lines sharing the x axis) and
//! trajectories on the platform (course, waypoints, paths, stalls). DejaVu Sans is embedded, so
//! nothing depends on the fonts a machine has.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;

use quaid_learner::record::TestRound;

use crate::course::{Course, PLATFORM_M};

/// One line of a panel: a label for the legend and its (x, y) points (non-finite ones skipped).
#[derive(Clone, Debug)]
pub struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// One panel of a figure: a title (also the y axis' name) and its lines.
#[derive(Clone, Debug)]
pub struct Panel {
    pub title: String,
    pub lines: Vec<Line>,
}

/// A path on the platform: a label, its positions (m) and where it stalled.
#[derive(Clone, Debug)]
pub struct Path2 {
    pub label: String,
    pub points: Vec<[f64; 2]>,
    pub stalls: Vec<[f64; 2]>,
}

const FONT: &str = "sans-serif";

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).map_err(|_| ()).expect("the embedded DejaVu Sans is a valid font");
        plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).map_err(|_| ()).expect("the embedded DejaVu Sans Bold is a valid font");
    });
}

/// The colour of line `i` (the same in every figure, so strategies keep their colour).
pub fn colour(i: usize) -> RGBColor {
    const TAB10: [(u8, u8, u8); 8] = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75), (227, 119, 194), (127, 127, 127)];
    let (r, g, b) = TAB10[i % TAB10.len()];
    RGBColor(r, g, b)
}

/// `stem.svg` and `stem.png`: the paths written.
fn both(stem: &Path, size: (u32, u32), draw: impl Fn(Backend<'_>) -> Result<()>) -> Result<[PathBuf; 2]> {
    fonts();
    let [svg, png] = ["svg", "png"].map(|e| stem.with_extension(e));
    draw(Backend::Svg(SVGBackend::new(&svg, size).into_drawing_area()))?;
    draw(Backend::Png(BitMapBackend::new(&png, size).into_drawing_area()))?;
    Ok([svg, png])
}

enum Backend<'a> {
    Svg(DrawingArea<SVGBackend<'a>, Shift>),
    Png(DrawingArea<BitMapBackend<'a>, Shift>),
}

fn err<E: std::fmt::Display>(what: &Path) -> impl Fn(E) -> anyhow::Error + '_ {
    move |e| anyhow!("drawing {}: {e}", what.display())
}

/// Panels stacked vertically, sharing the x axis (`x_label`), as `stem.svg` and `stem.png`.
pub fn curves(stem: &Path, x_label: &str, panels: &[Panel]) -> Result<[PathBuf; 2]> {
    let size = (760, 60 + 210 * panels.len().max(1) as u32);
    both(stem, size, |backend| match backend {
        Backend::Svg(a) => draw_curves(&a, x_label, panels).map_err(err(stem)),
        Backend::Png(a) => draw_curves(&a, x_label, panels).map_err(err(stem)),
    })
}

fn draw_curves<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, x_label: &str, panels: &[Panel]) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    let (x0, x1) = bounds(panels.iter().flat_map(|p| p.lines.iter().flat_map(|l| l.points.iter().map(|p| p.0))));
    for (i, (panel, area)) in panels.iter().zip(&areas).enumerate() {
        let (y0, y1) = bounds(panel.lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)));
        let pad = 0.05 * (y1 - y0);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, (FONT, 16).into_font().style(FontStyle::Bold))
            .margin(8)
            .margin_right(28)
            .x_label_area_size(if i + 1 == panels.len() { 36 } else { 18 })
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
        let mut mesh = chart.configure_mesh();
        mesh.light_line_style(WHITE.mix(0.0)).label_style((FONT, 12)).y_label_formatter(&|v| label(*v)).x_label_formatter(&|v| label(*v));
        if i + 1 == panels.len() {
            mesh.x_desc(x_label);
        }
        mesh.draw()?;
        let labelled = panel.lines.len() > 1;
        for (k, line) in panel.lines.iter().enumerate() {
            let c = colour(k);
            let points = line.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite());
            let series = chart.draw_series(LineSeries::new(points, c.stroke_width(2)))?;
            if labelled {
                series.label(&line.label).legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], c.stroke_width(2)));
            }
        }
        if labelled {
            chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK.mix(0.3)).label_font((FONT, 12)).position(SeriesLabelPosition::LowerRight).draw()?;
        }
    }
    root.present()
}

/// The platform seen from above: its outline, `course` (dashed, waypoints as rings, the start
/// filled), each path in its colour and its stalls as red crosses, as `stem.svg` and `stem.png`.
pub fn trajectory(stem: &Path, title: &str, course: &Course, paths: &[Path2]) -> Result<[PathBuf; 2]> {
    both(stem, (820, 640), |backend| match backend {
        Backend::Svg(a) => draw_trajectory(&a, title, course, paths).map_err(err(stem)),
        Backend::Png(a) => draw_trajectory(&a, title, course, paths).map_err(err(stem)),
    })
}

fn draw_trajectory<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, course: &Course, paths: &[Path2]) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let [hx, hy] = PLATFORM_M.map(|s| s / 2.0);
    // 0.1 m around the platform; equal scales on both axes (820 × 640 px for 3.7 × 2.7 m + labels).
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 18).into_font().style(FontStyle::Bold))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(-hx - 0.1..hx + 0.1, -hy - 0.1..hy + 0.1)?;
    chart.configure_mesh().light_line_style(WHITE.mix(0.0)).label_style((FONT, 12)).x_desc("x, m").y_desc("y, m").draw()?;
    chart.draw_series([Rectangle::new([(-hx, -hy), (hx, hy)], RGBColor(120, 120, 120).stroke_width(2))])?;
    let grey = RGBColor(150, 150, 150);
    let wp: Vec<(f64, f64)> = course.waypoints.iter().map(|p| (p[0], p[1])).collect();
    chart.draw_series(DashedLineSeries::new(wp.clone(), 6, 4, grey.stroke_width(2)))?;
    chart.draw_series(wp.iter().skip(1).map(|&p| Circle::new(p, 5, grey.stroke_width(1))))?;
    chart.draw_series([Circle::new(wp[0], 6, grey.filled())])?;
    for (k, path) in paths.iter().enumerate() {
        let c = colour(k);
        let series = chart.draw_series(LineSeries::new(path.points.iter().map(|p| (p[0], p[1])), c.stroke_width(2)))?;
        series.label(&path.label).legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], c.stroke_width(2)));
        chart.draw_series(path.stalls.iter().map(|p| Cross::new((p[0], p[1]), 7, RED.stroke_width(3))))?;
    }
    if !paths.is_empty() {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK.mix(0.3)).label_font((FONT, 12)).position(SeriesLabelPosition::UpperRight).draw()?;
    }
    root.present()
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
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
        a if a >= 1000.0 => format!("{}k", (v / 1000.0 * 10.0).round() / 10.0),
        a if a >= 10.0 => format!("{v:.0}"),
        _ => format!("{}", (v * 100.0).round() / 100.0 + 0.0),
    }
}

/// The learning-curve panels of one or more runs (one line each, labelled): mean test return and
/// each test metric (reward terms `r_*` and link outages left out) against training steps.
pub fn curve_panels(runs: &[(String, Vec<TestRound>)]) -> Vec<Panel> {
    let names: Vec<String> = runs.iter().find_map(|(_, r)| r.first()).map(|r| r.metrics.iter().map(|(n, _)| n.clone()).collect()).unwrap_or_default();
    let panel = |title: &str, value: &dyn Fn(&TestRound) -> f64| Panel {
        title: title.to_string(),
        lines: runs.iter().map(|(label, rounds)| Line { label: label.clone(), points: rounds.iter().map(|r| (r.after_step as f64, value(r))).collect() }).collect(),
    };
    let mut panels = vec![panel("mean test return", &|r| r.mean_return)];
    for name in names.iter().filter(|n| !n.starts_with("r_") && *n != "outages") {
        panels.push(panel(name, &|r| r.metrics.iter().find(|(n, _)| n == name).map_or(f64::NAN, |m| m.1)));
    }
    panels
}

/// A run's learning curve drawn as `stem.svg` and `stem.png` (`RunDir::learning_curve`).
pub fn learning_curve(stem: &Path, rounds: &[TestRound]) -> Result<[PathBuf; 2]> {
    curves(stem, "training steps", &curve_panels(&[("run".into(), rounds.to_vec())]))
}

/// [`learning_curve`] as a run draws it after each test round (`TrainOptions::draw_curve`).
pub fn draw_curve(stem: &Path, rounds: &[TestRound]) -> Result<()> {
    learning_curve(stem, rounds).map(|_| ())
}

/// A fleet run's training episodes, per robot and pooled (a mean over the last 10 episodes of
/// each): return and distance along the heading against the steps of all robots, as
/// `fleet_curve.svg` and `.png` in the run directory.
pub fn draw_fleet_curve(run: &Path) -> Result<[PathBuf; 2]> {
    let path = run.join("episodes.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| anyhow!("reading {}: {e}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).ok_or_else(|| anyhow!("{} has no `{name}` column: not a fleet run's", path.display()));
    let (kind, step, ret, dist, robot) = (col("kind")?, col("start_step")?, col("return")?, col("distance_m")?, col("robot")?);
    let mut rows: Vec<(String, f64, f64, f64)> = Vec::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() == header.len() && f[kind] == "train" {
            let num = |i: usize| f[i].parse::<f64>().unwrap_or(f64::NAN);
            rows.push((f[robot].to_string(), num(step), num(ret), num(dist)));
        }
    }
    let mut robots: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    robots.sort();
    robots.dedup();
    let smooth = |of: &[&(String, f64, f64, f64)], y: fn(&(String, f64, f64, f64)) -> f64| -> Vec<(f64, f64)> {
        (0..of.len()).map(|i| (of[i].1, of[i.saturating_sub(9)..=i].iter().map(|r| y(r)).sum::<f64>() / (i - i.saturating_sub(9) + 1) as f64)).collect()
    };
    let panel = |title: &str, y: fn(&(String, f64, f64, f64)) -> f64| {
        let mut out: Vec<Line> = robots.iter().map(|name| Line { label: name.clone(), points: smooth(&rows.iter().filter(|r| &r.0 == name).collect::<Vec<_>>(), y) }).collect();
        out.push(Line { label: "pooled".into(), points: smooth(&rows.iter().collect::<Vec<_>>(), y) });
        Panel { title: title.into(), lines: out }
    };
    curves(&run.join("fleet_curve"), "steps of all robots", &[panel("training return (mean of 10 episodes)", |r| r.2), panel("distance_m (mean of 10 episodes)", |r| r.3)])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pixels(png: &Path) -> (u32, u32, Vec<u8>) {
        let img = image::open(png).unwrap().to_rgb8();
        (img.width(), img.height(), img.into_raw())
    }

    #[test]
    fn curves_draw_every_line_in_both_formats() {
        let dir = std::env::temp_dir().join(format!("quaid-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let panels = [
            Panel { title: "return".into(), lines: vec![Line { label: "a".into(), points: vec![(0.0, -5.0), (10.0, 5.0)] }, Line { label: "b".into(), points: vec![(0.0, 1.0), (10.0, f64::NAN)] }] },
            Panel { title: "distance_m".into(), lines: vec![Line { label: "a".into(), points: vec![(0.0, 0.0), (10.0, 1.0)] }] },
        ];
        let [svg, png] = curves(&dir.join("curve"), "training steps", &panels).unwrap();
        let svg = std::fs::read_to_string(svg).unwrap();
        // Line a in both panels and its legend swatch (one legend: only the first panel has two lines).
        assert_eq!(svg.matches(r##"stroke="#1F77B4""##).count(), 3, "{svg}");
        assert!(svg.contains("training steps") && svg.contains("distance_m") && !svg.contains("NaN"));
        let (w, h, rgb) = pixels(&png);
        assert_eq!((w, h), (760, 480));
        // The first line's colour is on the picture.
        let c = colour(0);
        assert!(rgb.chunks(3).any(|p| p == [c.0, c.1, c.2]));
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_trajectory_is_drawn_where_it_lies_on_the_platform() {
        let dir = std::env::temp_dir().join(format!("quaid-traj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let course = Course::builtin("line").unwrap();
        // A path along the top half only: its colour is above the picture's middle, never below.
        let path = Path2 { label: "walker".into(), points: (0..=20).map(|k| [-1.4 + 0.14 * f64::from(k), 0.8]).collect(), stalls: vec![[0.0, 0.8]] };
        let [_, png] = trajectory(&dir.join("t"), "line", &course, &[path]).unwrap();
        let (w, h, rgb) = pixels(&png);
        let c = colour(0);
        let rows: Vec<u32> = (0..h).filter(|&y| (0..w).any(|x| rgb[3 * (y * w + x) as usize..][..3] == [c.0, c.1, c.2])).collect();
        assert!(!rows.is_empty() && rows.iter().all(|&y| y < h / 2), "path rows {rows:?}");
        assert!(rgb.chunks(3).any(|p| p == [255, 0, 0]), "the stall is marked in red");
        std::fs::remove_dir_all(dir).ok();
    }
}
