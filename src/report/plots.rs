//! The figures of `vln report`, drawn with `plotters` as SVG: an episode's top-down plot
//! (drawn over its scene's navigability map, which the page embeds once per scene as a PNG,
//! so 2,000 plots do not carry 2,000 copies of it) and the run's distributions.
//!
//! Top-down plots use Habitat's top-down-map orientation: x to the right, z downwards
//! (habitat-lab `maps.to_grid` puts z on the rows), which is also the navmap's row order.

use crate::geometry::Point3;
use crate::nav::NavMap;
use plotters::coord::Shift;
use plotters::prelude::*;

#[derive(Debug, thiserror::Error)]
#[error("drawing {what}")]
pub struct PlotError {
    pub what: String,
    #[source]
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

fn plot_err<E: std::error::Error + Send + Sync + 'static>(what: &str) -> impl FnOnce(E) -> PlotError + '_ {
    move |e| PlotError { what: what.to_string(), source: Box::new(e) }
}

/// The colours of a top-down plot, also the page's legend.
pub const REFERENCE: RGBColor = RGBColor(31, 119, 180);
pub const AGENT: RGBColor = RGBColor(255, 127, 14);
pub const START: RGBColor = RGBColor(44, 160, 44);
pub const GOAL: RGBColor = RGBColor(214, 39, 40);
pub const STOP: RGBColor = RGBColor(20, 20, 20);
pub const COLLISION: RGBColor = RGBColor(227, 119, 194);
pub const VISITED: RGBColor = RGBColor(148, 103, 189);
pub const GHOST: RGBColor = RGBColor(127, 127, 127);

/// The world rectangle a scene's plots show: the navmap's extent, x and z in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extent {
    pub x0: f64,
    pub z0: f64,
    pub x1: f64,
    pub z1: f64,
}

impl Extent {
    pub fn of(map: &NavMap) -> Self {
        Self { x0: map.origin[0], z0: map.origin[1], x1: map.origin[0] + map.width as f64 * map.resolution, z1: map.origin[1] + map.height as f64 * map.resolution }
    }

    /// Plot size in pixels for a plot `width` wide, keeping the map's aspect (height capped).
    pub fn pixels(&self, width: u32) -> (u32, u32) {
        let aspect = (self.z1 - self.z0) / (self.x1 - self.x0).max(1e-9);
        (width, ((width as f64 * aspect).round() as u32).clamp(40, 3 * width))
    }
}

/// The topological map of a graph agent at its last planning step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GraphLayer {
    pub nodes: Vec<Point3>,
    pub ghosts: Vec<(Point3, Vec<usize>)>,
    pub edges: Vec<(usize, usize)>,
}

/// What one episode's top-down plot shows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpisodePlot {
    pub reference: Vec<Point3>,
    pub trajectory: Vec<Point3>,
    pub start: Option<Point3>,
    pub goal: Option<(Point3, f64)>,
    pub collisions: Vec<Point3>,
    pub graph: Option<GraphLayer>,
}

fn xz(p: &Point3) -> (f64, f64) {
    // Screen y grows downwards with z: plot -z on plotters' upward axis.
    (p[0], -p[2])
}

/// One episode's plot as SVG, its background transparent (the page lays it over the map).
pub fn episode_svg(plot: &EpisodePlot, extent: Extent, size: (u32, u32)) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw_episode(&root, plot, extent).map_err(plot_err("an episode plot"))?;
        root.present().map_err(plot_err("an episode plot"))?;
    }
    Ok(svg)
}

fn draw_episode<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, plot: &EpisodePlot, e: Extent) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let mut chart = ChartBuilder::on(root).build_cartesian_2d(e.x0..e.x1, -e.z1..-e.z0)?;
    if let Some(g) = &plot.graph {
        let edge = GHOST.mix(0.6).stroke_width(1);
        chart.draw_series(g.edges.iter().filter_map(|&(a, b)| Some(PathElement::new(vec![xz(g.nodes.get(a)?), xz(g.nodes.get(b)?)], edge))))?;
        // A ghost hangs off the nodes it was seen from.
        chart.draw_series(g.ghosts.iter().flat_map(|(p, fronts)| fronts.iter().filter_map(|&f| Some(PathElement::new(vec![xz(p), xz(g.nodes.get(f)?)], GHOST.mix(0.4).stroke_width(1))))))?;
        chart.draw_series(g.ghosts.iter().map(|(p, _)| Circle::new(xz(p), 3, GHOST.stroke_width(1))))?;
        chart.draw_series(g.nodes.iter().map(|p| Circle::new(xz(p), 3, VISITED.filled())))?;
    }
    if let Some((goal, radius)) = plot.goal {
        let circle: Vec<(f64, f64)> = (0..=64).map(|i| {
            let a = i as f64 / 64.0 * std::f64::consts::TAU;
            (goal[0] + radius * a.cos(), -(goal[2] + radius * a.sin()))
        }).collect();
        chart.draw_series(std::iter::once(PathElement::new(circle, GOAL.mix(0.7).stroke_width(1))))?;
    }
    chart.draw_series(LineSeries::new(plot.reference.iter().map(xz), REFERENCE.stroke_width(3)))?;
    chart.draw_series(LineSeries::new(plot.trajectory.iter().map(xz), AGENT.stroke_width(2)))?;
    chart.draw_series(plot.collisions.iter().map(|p| Cross::new(xz(p), 3, COLLISION.stroke_width(2))))?;
    if let Some(s) = plot.start {
        chart.draw_series(std::iter::once(Circle::new(xz(&s), 5, START.filled())))?;
    }
    if let Some((goal, _)) = plot.goal {
        chart.draw_series(std::iter::once(TriangleMarker::new(xz(&goal), 6, GOAL.filled())))?;
    }
    if let Some(stop) = plot.trajectory.last() {
        let (x, y) = xz(stop);
        chart.draw_series(std::iter::once(Cross::new((x, y), 5, STOP.stroke_width(2))))?;
    }
    Ok(())
}

/// One bar of a bar chart: the interval it covers, its height and its label.
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    pub from: f64,
    pub to: f64,
    pub value: f64,
    pub label: String,
}

/// A bar chart (histograms and binned rates) as SVG with axes and titles.
pub fn bar_chart_svg(title: &str, x_desc: &str, y_desc: &str, bars: &[Bar], y_max: Option<f64>, size: (u32, u32)) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw_bars(&root, title, x_desc, y_desc, bars, y_max).map_err(plot_err(title))?;
        root.present().map_err(plot_err(title))?;
    }
    Ok(svg)
}

fn draw_bars<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, x_desc: &str, y_desc: &str, bars: &[Bar], y_max: Option<f64>) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let x0 = bars.iter().map(|b| b.from).fold(f64::INFINITY, f64::min);
    let x1 = bars.iter().map(|b| b.to).fold(f64::NEG_INFINITY, f64::max);
    let (x0, x1) = if x0.is_finite() && x1 > x0 { (x0, x1) } else { (0.0, 1.0) };
    let top = y_max.unwrap_or_else(|| bars.iter().map(|b| b.value).fold(0.0, f64::max) * 1.15).max(1.0);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(44)
        .build_cartesian_2d(x0..x1, 0.0..top)?;
    chart.configure_mesh().disable_x_mesh().x_desc(x_desc).y_desc(y_desc).label_style(("sans-serif", 12)).x_label_formatter(&|v| tick(*v)).y_label_formatter(&|v| tick(*v)).draw()?;
    chart.draw_series(bars.iter().map(|b| {
        let pad = (b.to - b.from) * 0.06;
        Rectangle::new([(b.from + pad, 0.0), (b.to - pad, b.value)], REFERENCE.mix(0.8).filled())
    }))?;
    chart.draw_series(bars.iter().filter(|b| !b.label.is_empty()).map(|b| {
        Text::new(b.label.clone(), ((b.from + b.to) / 2.0, (b.value + top * 0.02).min(top * 0.95)), ("sans-serif", 11).into_font().color(&BLACK).pos(plotters::style::text_anchor::Pos::new(plotters::style::text_anchor::HPos::Center, plotters::style::text_anchor::VPos::Bottom)))
    }))?;
    Ok(())
}

/// One line of a line chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

const SERIES_COLOURS: [RGBColor; 6] = [REFERENCE, AGENT, START, GOAL, VISITED, GHOST];

/// A line chart with markers and a legend, as SVG.
pub fn line_chart_svg(title: &str, x_desc: &str, y_desc: &str, series: &[Series], size: (u32, u32)) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw_lines(&root, title, x_desc, y_desc, series).map_err(plot_err(title))?;
        root.present().map_err(plot_err(title))?;
    }
    Ok(svg)
}

fn draw_lines<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, x_desc: &str, y_desc: &str, series: &[Series]) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    let (x0, x1) = if x0.is_finite() && x1 > x0 { (x0 - 0.05 * (x1 - x0), x1 + 0.05 * (x1 - x0)) } else { (0.0, 1.0) };
    // headroom above the lines for the legend in the upper left
    let top = series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).fold(0.0, f64::max).max(1.0) * 1.6;
    let mut chart = ChartBuilder::on(root).caption(title, ("sans-serif", 16)).margin(10).x_label_area_size(36).y_label_area_size(44).build_cartesian_2d(x0..x1, 0.0..top)?;
    chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).label_style(("sans-serif", 12)).x_label_formatter(&|v| tick(*v)).y_label_formatter(&|v| tick(*v)).draw()?;
    for (i, s) in series.iter().enumerate() {
        let c = SERIES_COLOURS[i % SERIES_COLOURS.len()];
        let style = c.stroke_width(2);
        let drawn = if s.dashed {
            chart.draw_series(DashedLineSeries::new(s.points.iter().copied(), 6, 4, style))?
        } else {
            chart.draw_series(LineSeries::new(s.points.iter().copied(), style))?
        };
        drawn.label(s.name.clone()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
    }
    chart.configure_series_labels().position(SeriesLabelPosition::UpperLeft).background_style(WHITE.mix(0.9)).border_style(BLACK.mix(0.3)).label_font(("sans-serif", 12)).draw()?;
    Ok(())
}

/// An axis label: whole numbers without decimals, others with one.
fn tick(v: f64) -> String {
    if (v - v.round()).abs() < 1e-9 { format!("{v:.0}") } else { format!("{v:.1}") }
}

/// Equal-width bins from `lo` to `hi` (`n` of them): each value's bin index, the last bin
/// closed so `hi` itself lands in it.
pub fn bin_index(v: f64, lo: f64, hi: f64, n: usize) -> Option<usize> {
    if !(v.is_finite() && v >= lo && v <= hi) || n == 0 || hi <= lo {
        return None;
    }
    Some((((v - lo) / (hi - lo) * n as f64) as usize).min(n - 1))
}

/// The navigability map as a PNG, one pixel per cell (navigable light, the rest dark), rows
/// in z order as the plots draw them.
pub fn navmap_png(map: &NavMap) -> Result<Vec<u8>, PlotError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, map.width as u32, map.height as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(plot_err("a navigability map"))?;
        let pixels: Vec<u8> = map.cells.iter().map(|&c| if c != 0 { 236 } else { 150 }).collect();
        w.write_image_data(&pixels).map_err(plot_err("a navigability map"))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room() -> NavMap {
        let mut m = NavMap::new_blocked(0, 0.0, [-2.0, -3.0], 0.1, 40, 60, 0.1);
        m.cells.iter_mut().for_each(|c| *c = 1);
        m
    }

    #[test]
    fn extent_and_pixels_keep_the_maps_aspect() {
        let e = Extent::of(&room());
        assert_eq!(e, Extent { x0: -2.0, z0: -3.0, x1: 2.0, z1: 3.0 });
        assert_eq!(e.pixels(200), (200, 300));
    }

    #[test]
    fn an_episode_plot_draws_every_layer() {
        let plot = EpisodePlot {
            reference: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 1.0]],
            trajectory: vec![[0.0, 0.0, 0.0], [0.5, 0.0, 0.5], [1.2, 0.0, 1.1]],
            start: Some([0.0, 0.0, 0.0]),
            goal: Some(([1.0, 0.0, 1.0], 3.0)),
            collisions: vec![[0.5, 0.0, 0.5]],
            graph: Some(GraphLayer { nodes: vec![[0.0, 0.0, 0.0], [0.5, 0.0, 0.5]], ghosts: vec![([1.0, 0.0, 0.0], vec![0, 1])], edges: vec![(0, 1)] }),
        };
        let svg = episode_svg(&plot, Extent::of(&room()), (200, 300)).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        // 2 nodes + 1 ghost + start as circles; the agent's and the reference path as polylines
        assert!(svg.matches("<circle").count() >= 4, "{svg}");
        assert!(svg.matches("<polyline").count() >= 2, "{svg}");
        let empty = episode_svg(&EpisodePlot::default(), Extent::of(&room()), (200, 300)).unwrap();
        assert!(empty.len() < svg.len());
    }

    #[test]
    fn bar_charts_label_their_bars() {
        let bars = vec![Bar { from: 0.0, to: 2.0, value: 5.0, label: "n=5".into() }, Bar { from: 2.0, to: 4.0, value: 1.0, label: String::new() }];
        let svg = bar_chart_svg("NE", "NE (m)", "episodes", &bars, None, (300, 200)).unwrap();
        assert!(svg.contains("n=5") && svg.contains("NE (m)"));
        assert!(svg.matches("<rect").count() >= 3, "background + 2 bars");
    }

    #[test]
    fn ticks_drop_the_decimals_of_whole_numbers_only() {
        assert_eq!((tick(2.0), tick(0.5), tick(12.25)), ("2".into(), "0.5".into(), "12.2".into()));
    }

    #[test]
    fn line_charts_draw_a_line_and_a_legend_entry_per_series() {
        let series = vec![
            Series { name: "|ΔSR|".into(), points: vec![(0.25, 0.0), (0.5, 1.7), (1.0, 5.0)], dashed: false },
            Series { name: "|ΔSPL|".into(), points: vec![(0.25, 0.4), (0.5, 1.1), (1.0, 3.9)], dashed: true },
        ];
        let svg = line_chart_svg("fidelity", "spacing (m)", "points", &series, (500, 300)).unwrap();
        assert!(svg.contains("|ΔSR|") && svg.contains("|ΔSPL|") && svg.contains("spacing (m)"));
        assert!(svg.matches("<circle").count() >= 6, "a marker per point");
    }

    #[test]
    fn bins_are_closed_at_the_top() {
        assert_eq!(bin_index(0.0, 0.0, 10.0, 5), Some(0));
        assert_eq!(bin_index(9.99, 0.0, 10.0, 5), Some(4));
        assert_eq!(bin_index(10.0, 0.0, 10.0, 5), Some(4));
        assert_eq!(bin_index(10.1, 0.0, 10.0, 5), None);
        assert_eq!(bin_index(f64::NAN, 0.0, 10.0, 5), None);
    }

    #[test]
    fn the_navmap_png_has_one_pixel_per_cell() {
        let mut m = room();
        m.cells[0] = 0;
        let bytes = navmap_png(&m).unwrap();
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (40, 60));
        assert_eq!((buf[0], buf[1]), (150, 236));
    }
}
