//! Dependency-free SVG figures for reports: line plots of time histories, overlaid histograms
//! of per-sample metrics, and a grid that stacks several figures into one file. It owns layout,
//! axes, ticks, legends and XML escaping; it does not compute the statistics it draws (callers
//! pass the values) and does not write files (it returns `String`s).
//!
//! Figures are fixed-size (720 × 440 px) and styled like paper figures: a framed plot area,
//! light grid at "nice" 1-2-5 ticks, outside tick marks, a boxed legend inside the plot where
//! it covers no data (else in the right margin), the colour-blind-safe Okabe–Ito palette,
//! limit lines dotted in dark red. Every number that
//! reaches an attribute goes through one formatter that maps non-finite values to 0, so the
//! output never contains `NaN` or `inf`; all text goes through [`escape`].

use std::fmt::Write as _;

// Writing into a `String` cannot fail, so the `fmt::Result` of `write!` is discarded
// throughout (`let _ = write!(..)`).

/// Width of every figure, px.
const WIDTH_PX: f64 = 720.0;
/// Height of every figure, px.
const HEIGHT_PX: f64 = 440.0;
/// Series longer than this are reduced to first/min/max/last per pixel column, which is
/// visually lossless at 1 px and keeps a 40 000-step history to a few thousand vertices.
const DOWNSAMPLE_ABOVE: usize = 4000;
/// Okabe & Ito (2008) colour-blind-safe palette, ordered so that the first colours are the
/// most distinct on white; yellow comes last because it is faint on a white background.
const PALETTE: [&str; 8] =
    ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442"];
/// Limit lines: a dark red that stays distinct from the palette's vermillion.
const LIMIT_COLOUR: &str = "#B2182B";
const AXIS_COLOUR: &str = "#333333";
const GRID_COLOUR: &str = "#E6E6E6";
const ZERO_COLOUR: &str = "#BDBDBD";
const TEXT_COLOUR: &str = "#222222";
const NOTE_COLOUR: &str = "#666666";
const FONT_FAMILY: &str = "Helvetica, Arial, 'DejaVu Sans', sans-serif";
const TITLE_FONT_PX: f64 = 15.5;
const LABEL_FONT_PX: f64 = 13.5;
const TICK_FONT_PX: f64 = 12.0;
const LEGEND_FONT_PX: f64 = 12.5;
const NOTE_FONT_PX: f64 = 11.5;
const TICK_LEN_PX: f64 = 4.0;
const LEGEND_ROW_PX: f64 = 20.0;
const LEGEND_PAD_PX: f64 = 8.0;
const LEGEND_FRAME_COLOUR: &str = "#CCCCCC";
const LINE_WIDTH_PX: f64 = 1.8;
/// Fill opacity of histogram bars, low enough that three overlaid groups stay readable.
const BAR_OPACITY: f64 = 0.32;

/// One line of a [`LinePlot`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Legend text; an empty label leaves the series out of the legend.
    pub label: String,
    /// Abscissae (e.g. time, s). Points pair `x[i]` with `y[i]`; extra entries of the longer
    /// vector are ignored.
    pub x: Vec<f64>,
    /// Ordinates. A non-finite x or y breaks the line there.
    pub y: Vec<f64>,
    /// Draw dashed (e.g. a command or reference next to the response).
    pub dashed: bool,
}

impl Series {
    /// A solid series.
    pub fn new(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Self { label: label.into(), x, y, dashed: false }
    }

    /// The same series drawn dashed.
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
}

/// A line plot of one or more series against a shared x axis.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinePlot {
    /// Title above the plot area (may be empty).
    pub title: String,
    /// x-axis label, with unit (e.g. `"time (s)"`).
    pub x_label: String,
    /// y-axis label, with unit.
    pub y_label: String,
    /// Lines, drawn in order (later on top) with palette colours in order.
    pub series: Vec<Series>,
    /// Horizontal limit lines (value, label), e.g. `(0.5, "δ_max")`: dotted dark red, labelled
    /// at the right end; the y range always includes them.
    pub hlines: Vec<(f64, String)>,
}

impl LinePlot {
    /// An empty plot with the given title and axis labels.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            hlines: Vec::new(),
        }
    }

    /// The figure as a standalone SVG document.
    ///
    /// The x range is the finite data range (tight, as usual for time axes, extended to a
    /// tick within 2 %); the y range covers the finite data and the limit lines with a 5 %
    /// margin. A constant series or a single point gets a symmetric range around its value
    /// (a lone point between gaps is drawn as a dot); a plot with no finite point shows empty
    /// axes and a note. Series longer than 4000 points are reduced per pixel column to their
    /// first, minimum, maximum and last points.
    pub fn render(&self) -> String {
        let mut xs = Extent::default();
        let mut ys = Extent::default();
        for s in &self.series {
            for (&x, &y) in s.x.iter().zip(&s.y) {
                if x.is_finite() && y.is_finite() {
                    xs.add(x);
                    ys.add(y);
                }
            }
        }
        let has_data = xs.is_set();
        for (v, _) in &self.hlines {
            if v.is_finite() {
                ys.add(*v);
            }
        }
        let (x_lo, x_hi) = widen_degenerate(xs.range().unwrap_or((0.0, 1.0)));
        let (y_lo, y_hi) = with_margin(widen_degenerate(ys.range().unwrap_or((0.0, 1.0))), 0.05);

        let legend: Vec<LegendEntry> = self
            .series
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.label.is_empty())
            .map(|(i, s)| LegendEntry {
                label: s.label.clone(),
                colour: colour(i),
                style: if s.dashed { Swatch::Dashed } else { Swatch::Line },
            })
            .collect();
        let spec = LayoutSpec {
            title: &self.title,
            y_label: &self.y_label,
            legend: &legend,
            caption_lines: 0,
            x_range: (x_lo, x_hi),
            y_range: (y_lo, y_hi),
            integer_y: false,
        };
        let (frame, legend_spot) = spec.place(|frame| {
            let mut occupied = Vec::new();
            for s in &self.series {
                series_pixels(frame, s, &mut occupied);
            }
            for (v, label) in self.hlines.iter().filter(|(v, _)| v.is_finite()) {
                frame.hline_pixels(*v, label, &mut occupied);
            }
            if !has_data {
                frame.centre_note_pixels(&mut occupied);
            }
            occupied
        });

        let mut out = String::with_capacity(16 * 1024);
        open_svg(&mut out, WIDTH_PX, HEIGHT_PX);
        frame.grid(&mut out);
        for (i, s) in self.series.iter().enumerate() {
            draw_series(&mut out, &frame, s, colour(i));
        }
        for (v, label) in &self.hlines {
            if v.is_finite() {
                frame.hline(&mut out, *v, label);
            }
        }
        frame.axes(&mut out, &self.title, &self.x_label, &self.y_label);
        frame.legend(&mut out, &legend, legend_spot);
        if !has_data {
            frame.centre_note(&mut out, "no finite data");
        }
        out.push_str("</svg>\n");
        out
    }
}

/// A heat map of a value on a 2-D grid (an envelope: the spectral radius over two plant
/// parameters), with the contour at `level` drawn (the stability boundary ρ = 1).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HeatMap {
    /// Title above the plot area.
    pub title: String,
    /// x-axis label, with unit.
    pub x_label: String,
    /// y-axis label, with unit.
    pub y_label: String,
    /// Grid points along x, ascending (cell centres).
    pub x: Vec<f64>,
    /// Grid points along y, ascending.
    pub y: Vec<f64>,
    /// Values, row-major: `values[iy * x.len() + ix]`.
    pub values: Vec<f64>,
    /// The contour level (drawn as a black line) and the white point of the colours: below
    /// it blue, deeper with distance; at or above it red; non-finite cells grey.
    pub level: f64,
    /// Legend text of the contour.
    pub level_label: String,
}

/// Stable side of a [`HeatMap`] (below the level).
const BELOW_COLOUR: (f64, f64, f64) = (33.0, 102.0, 172.0);
/// Unstable side of a [`HeatMap`] (at or above the level).
const ABOVE_COLOUR: (f64, f64, f64) = (178.0, 24.0, 43.0);

impl HeatMap {
    /// The figure as a standalone SVG document. Cells extend half-way to their neighbours;
    /// colour intensity is the distance from the level relative to the largest distance on
    /// that side; the contour is traced by marching squares with linear interpolation
    /// between grid points (a saddle square is split by its centre value).
    pub fn render(&self) -> String {
        let (nx, ny) = (self.x.len(), self.y.len());
        let edges = |g: &[f64]| -> Vec<f64> {
            let mut e = Vec::with_capacity(g.len() + 1);
            let half = |i: usize| 0.5 * (g[i + 1] - g[i]);
            let first = if g.len() > 1 { half(0) } else { 0.5 };
            e.push(g[0] - first);
            e.extend(g.windows(2).map(|w| 0.5 * (w[0] + w[1])));
            let last = if g.len() > 1 { half(g.len() - 2) } else { 0.5 };
            e.push(g[g.len() - 1] + last);
            e
        };
        let empty = nx == 0 || ny == 0 || self.values.len() != nx * ny;
        let (xe, ye) =
            if empty { (vec![0.0, 1.0], vec![0.0, 1.0]) } else { (edges(&self.x), edges(&self.y)) };
        let legend = vec![LegendEntry {
            label: self.level_label.clone(),
            colour: "#000000",
            style: Swatch::Line,
        }];
        let spec = LayoutSpec {
            title: &self.title,
            y_label: &self.y_label,
            legend: &legend,
            caption_lines: 0,
            x_range: (xe[0], xe[xe.len() - 1]),
            y_range: (ye[0], ye[ye.len() - 1]),
            integer_y: false,
        };
        // The cells cover the whole plot area: the legend goes outside.
        let frame = Frame::layout(&spec, true);
        let mut out = String::with_capacity(64 * 1024);
        open_svg(&mut out, WIDTH_PX, HEIGHT_PX);
        if !empty {
            let (below, above) = self.values.iter().filter(|v| v.is_finite()).fold(
                (0.0f64, 0.0f64),
                |(b, a), &v| {
                    if v < self.level {
                        (b.max(self.level - v), a)
                    } else {
                        (b, a.max(v - self.level))
                    }
                },
            );
            for iy in 0..ny {
                for ix in 0..nx {
                    let v = self.values[iy * nx + ix];
                    let fill = if !v.is_finite() {
                        "#BDBDBD".to_string()
                    } else {
                        let (c, span) = if v < self.level {
                            (BELOW_COLOUR, below)
                        } else {
                            (ABOVE_COLOUR, above)
                        };
                        let t = if span > 0.0 {
                            ((v - self.level).abs() / span).clamp(0.0, 1.0)
                        } else {
                            1.0
                        };
                        // From a light tint at the level to the full colour, so that the
                        // side of the boundary stays visible next to it.
                        let t = 0.25 + 0.75 * t;
                        let mix = |c: f64| (255.0 + (c - 255.0) * t).round() as u8;
                        format!("#{:02X}{:02X}{:02X}", mix(c.0), mix(c.1), mix(c.2))
                    };
                    let (x0, x1) = (frame.sx(xe[ix]), frame.sx(xe[ix + 1]));
                    let (y0, y1) = (frame.sy(ye[iy + 1]), frame.sy(ye[iy]));
                    let _ = writeln!(
                        out,
                        r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{fill}" shape-rendering="crispEdges"/>"#,
                        num(x0),
                        num(y0),
                        num((x1 - x0) + 0.5),
                        num((y1 - y0) + 0.5)
                    );
                }
            }
            let mut d = String::new();
            for (a, b) in contour_segments(&self.x, &self.y, &self.values, self.level) {
                let _ = write!(
                    d,
                    "M{} {}L{} {}",
                    num(frame.sx(a.0)),
                    num(frame.sy(a.1)),
                    num(frame.sx(b.0)),
                    num(frame.sy(b.1))
                );
            }
            if !d.is_empty() {
                let _ = writeln!(
                    out,
                    r##"<path d="{d}" stroke="#000000" stroke-width="{}" fill="none" stroke-linecap="round"/>"##,
                    num(LINE_WIDTH_PX + 0.4)
                );
            }
        }
        frame.axes(&mut out, &self.title, &self.x_label, &self.y_label);
        frame.legend(&mut out, &legend, None);
        if empty {
            frame.centre_note(&mut out, "no data");
        }
        out.push_str("</svg>\n");
        out
    }
}

/// Segments of the contour `values = level` on a grid (marching squares, linear
/// interpolation along cell edges), in data coordinates. Squares with a non-finite corner
/// are skipped.
pub fn contour_segments(
    x: &[f64],
    y: &[f64],
    values: &[f64],
    level: f64,
) -> Vec<((f64, f64), (f64, f64))> {
    let (nx, ny) = (x.len(), y.len());
    let mut out = Vec::new();
    if values.len() != nx * ny {
        return out;
    }
    let v = |ix: usize, iy: usize| values[iy * nx + ix];
    for iy in 0..ny.saturating_sub(1) {
        for ix in 0..nx.saturating_sub(1) {
            // Corners counter-clockwise from bottom left.
            let c = [
                (x[ix], y[iy], v(ix, iy)),
                (x[ix + 1], y[iy], v(ix + 1, iy)),
                (x[ix + 1], y[iy + 1], v(ix + 1, iy + 1)),
                (x[ix], y[iy + 1], v(ix, iy + 1)),
            ];
            if c.iter().any(|p| !p.2.is_finite()) {
                continue;
            }
            // Crossing points on the four edges (edge k from corner k to k+1).
            let cross: Vec<(usize, (f64, f64))> = (0..4)
                .filter_map(|k| {
                    let (a, b) = (c[k], c[(k + 1) % 4]);
                    let (sa, sb) = (a.2 >= level, b.2 >= level);
                    (sa != sb).then(|| {
                        let t = (level - a.2) / (b.2 - a.2);
                        (k, (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)))
                    })
                })
                .collect();
            match cross.len() {
                2 => out.push((cross[0].1, cross[1].1)),
                4 => {
                    // Saddle: the centre value decides which corners connect.
                    let centre = 0.25 * c.iter().map(|p| p.2).sum::<f64>();
                    let corner0_high = c[0].2 >= level;
                    if (centre >= level) == corner0_high {
                        out.push((cross[0].1, cross[1].1));
                        out.push((cross[2].1, cross[3].1));
                    } else {
                        out.push((cross[0].1, cross[3].1));
                        out.push((cross[1].1, cross[2].1));
                    }
                }
                _ => {}
            }
        }
    }
    out
}

/// Overlaid histograms of one metric, one group per controller (or variant).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Histogram {
    /// Title above the plot area (may be empty).
    pub title: String,
    /// x-axis label, with unit (e.g. `"peak root bending moment (kN m)"`).
    pub x_label: String,
    /// (label, values) per group; groups share the bin edges and are drawn semi-transparent
    /// with an outline, in palette order.
    pub groups: Vec<(String, Vec<f64>)>,
    /// Number of bins; 0 chooses Freedman–Diaconis over all groups' finite values (Sturges
    /// when the interquartile range is zero), clamped to [1, 100]. A given count is clamped to
    /// [1, 1000].
    pub bins: usize,
    /// Vertical reference lines (value, label), e.g. a requirement; dotted dark red.
    pub vlines: Vec<(f64, String)>,
}

impl Histogram {
    /// An empty histogram with automatic binning.
    pub fn new(title: impl Into<String>, x_label: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            groups: Vec::new(),
            bins: 0,
            vlines: Vec::new(),
        }
    }

    /// Shared bin edges over all groups' finite values (`bins + 1` ascending values), or
    /// `None` when there is no finite value. Constant data get one unit-wide range centred on
    /// the value, as numpy does.
    pub fn bin_edges(&self) -> Option<Vec<f64>> {
        let mut pooled: Vec<f64> = self
            .groups
            .iter()
            .flat_map(|(_, v)| v.iter().copied())
            .filter(|v| v.is_finite())
            .collect();
        if pooled.is_empty() {
            return None;
        }
        pooled.sort_by(f64::total_cmp);
        let lo = pooled[0];
        let hi = pooled[pooled.len() - 1];
        let constant = hi - lo <= 1e-12 * lo.abs().max(hi.abs());
        let (lo, hi) = if constant { (lo - 0.5, lo + 0.5) } else { (lo, hi) };
        let bins = if self.bins > 0 {
            self.bins.min(1000)
        } else if constant {
            // Any automatic split of the padding range would put the value off-centre.
            1
        } else {
            auto_bins(&pooled, hi - lo)
        };
        let width = (hi - lo) / bins as f64;
        Some((0..=bins).map(|i| if i == bins { hi } else { lo + width * i as f64 }).collect())
    }

    /// The figure as a standalone SVG document. Values that are not finite are counted per
    /// group and named in a caption under the plot.
    pub fn render(&self) -> String {
        let edges = self.bin_edges();
        let counts: Vec<Vec<usize>> = self
            .groups
            .iter()
            .map(|(_, values)| edges.as_deref().map(|e| bin_counts(values, e)).unwrap_or_default())
            .collect();
        let max_count = counts.iter().flatten().copied().max().unwrap_or(0);

        let mut xs = Extent::default();
        if let Some(e) = &edges {
            xs.add(e[0]);
            xs.add(e[e.len() - 1]);
        }
        for (v, _) in &self.vlines {
            if v.is_finite() {
                xs.add(*v);
            }
        }
        let x_range = with_margin(widen_degenerate(xs.range().unwrap_or((0.0, 1.0))), 0.03);
        let y_range = (0.0, (max_count.max(1) as f64) * 1.08);

        let legend: Vec<LegendEntry> = self
            .groups
            .iter()
            .enumerate()
            .map(|(i, (label, values))| {
                let n = values.iter().filter(|v| v.is_finite()).count();
                LegendEntry {
                    label: format!("{label} (n = {n})"),
                    colour: colour(i),
                    style: Swatch::Bar,
                }
            })
            .collect();

        let mut notes = Vec::new();
        if let Some(e) = &edges {
            let bins = e.len() - 1;
            let how = if self.bins > 0 { "given" } else { "Freedman–Diaconis" };
            notes.push(format!(
                "{bins} bin{} of width {} ({how})",
                if bins == 1 { "" } else { "s" },
                format_compact(e[1] - e[0])
            ));
        }
        let dropped: Vec<String> = self
            .groups
            .iter()
            .filter_map(|(label, values)| {
                let n = values.iter().filter(|v| !v.is_finite()).count();
                (n > 0).then(|| format!("{label}: {n}"))
            })
            .collect();
        if !dropped.is_empty() {
            notes.push(format!("non-finite values not shown — {}", dropped.join(", ")));
        }
        let caption = notes.join(";  ");

        let spec = LayoutSpec {
            title: &self.title,
            y_label: "count",
            legend: &legend,
            caption_lines: usize::from(!caption.is_empty()),
            x_range,
            y_range,
            integer_y: true,
        };
        let (frame, legend_spot) = spec.place(|frame| {
            let mut occupied = Vec::new();
            if let Some(e) = &edges {
                for c in &counts {
                    bar_pixels(frame, e, c, &mut occupied);
                }
            } else {
                frame.centre_note_pixels(&mut occupied);
            }
            for (v, label) in self.vlines.iter().filter(|(v, _)| v.is_finite()) {
                frame.vline_pixels(*v, label, &mut occupied);
            }
            occupied
        });
        let mut out = String::with_capacity(16 * 1024);
        open_svg(&mut out, WIDTH_PX, HEIGHT_PX);
        frame.grid(&mut out);
        if let Some(e) = &edges {
            for (i, c) in counts.iter().enumerate() {
                draw_bars(&mut out, &frame, e, c, colour(i));
            }
        }
        for (v, label) in &self.vlines {
            if v.is_finite() {
                frame.vline(&mut out, *v, label);
            }
        }
        frame.axes(&mut out, &self.title, &self.x_label, "count");
        frame.legend(&mut out, &legend, legend_spot);
        if edges.is_none() {
            frame.centre_note(&mut out, "no finite data");
        }
        if !caption.is_empty() {
            let _ = write!(
                out,
                r#"<text x="{}" y="{}" font-size="{}" fill="{NOTE_COLOUR}">{}</text>"#,
                num(frame.left),
                num(HEIGHT_PX - 8.0),
                num(NOTE_FONT_PX),
                escape(&caption)
            );
            out.push('\n');
        }
        out.push_str("</svg>\n");
        out
    }
}

/// Stacks rendered figures into one SVG, `columns` per row (0 is taken as 1), each nested as
/// an `<svg>` at its grid offset. Cells are as large as the largest panel. Panels are expected
/// to be outputs of this module (a root `<svg>` with `width`/`height`); anything that does not
/// start with `<svg` (after an optional XML declaration) is skipped so the result stays valid.
pub fn small_multiples(panels: &[String], columns: usize) -> String {
    let columns = columns.max(1);
    let parsed: Vec<(&str, f64, f64)> = panels
        .iter()
        .filter_map(|p| {
            let body = strip_prolog(p);
            body.starts_with("<svg").then(|| {
                let (w, h) = root_size(body);
                (body, w, h)
            })
        })
        .collect();
    let cell_w = parsed.iter().map(|p| p.1).fold(0.0, f64::max).max(1.0);
    let cell_h = parsed.iter().map(|p| p.2).fold(0.0, f64::max).max(1.0);
    let rows = parsed.len().div_ceil(columns).max(1);
    let used_columns = parsed.len().clamp(1, columns);
    let width = cell_w * used_columns as f64;
    let height = cell_h * rows as f64;
    let mut out = String::with_capacity(parsed.iter().map(|p| p.0.len()).sum::<usize>() + 512);
    open_svg(&mut out, width, height);
    for (i, (body, _, _)) in parsed.iter().enumerate() {
        let x = cell_w * (i % columns) as f64;
        let y = cell_h * (i / columns) as f64;
        let _ = write!(out, r#"<svg x="{}" y="{}""#, num(x), num(y));
        out.push_str(body["<svg".len()..].trim_end());
        out.push('\n');
    }
    out.push_str("</svg>\n");
    out
}

/// Escapes text for XML content and attribute values (`&`, `<`, `>`, `"`, `'`); control
/// characters that XML 1.0 forbids become spaces.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for ch in text.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            '\t' | '\n' | '\r' => out.push(ch),
            c if (c as u32) < 0x20 => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Numbers and ticks

/// An attribute number: at most two decimals, no trailing zeros, and 0 for a non-finite value
/// so that no `NaN`/`inf` can reach the document.
fn num(v: f64) -> String {
    if !v.is_finite() {
        return "0".to_string();
    }
    let mut s = format!("{v:.2}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" { "0".to_string() } else { s }
}

/// Running min/max of finite values.
#[derive(Debug, Default, Clone, Copy)]
struct Extent {
    range: Option<(f64, f64)>,
}

impl Extent {
    fn add(&mut self, v: f64) {
        self.range = Some(match self.range {
            None => (v, v),
            Some((lo, hi)) => (lo.min(v), hi.max(v)),
        });
    }

    fn is_set(&self) -> bool {
        self.range.is_some()
    }

    fn range(&self) -> Option<(f64, f64)> {
        self.range
    }
}

/// Gives an empty or round-off-thin range a symmetric span around its value (±10 % of the
/// value, ±1 at zero) so ticks stay sensible and nothing divides by zero.
fn widen_degenerate((lo, hi): (f64, f64)) -> (f64, f64) {
    let scale = lo.abs().max(hi.abs());
    if hi - lo > 1e-9 * scale && hi > lo {
        return (lo, hi);
    }
    let centre = 0.5 * (lo + hi);
    let pad = if centre.abs() > 0.0 { 0.1 * centre.abs() } else { 1.0 };
    (centre - pad, centre + pad)
}

fn with_margin((lo, hi): (f64, f64), fraction: f64) -> (f64, f64) {
    let pad = fraction * (hi - lo);
    (lo - pad, hi + pad)
}

/// Freedman–Diaconis bin count for sorted values spanning `span`: width 2 IQR n^(−1/3);
/// Sturges (⌈log2 n⌉ + 1) when the IQR is zero. Clamped to [1, 100] so outliers cannot make
/// thousands of empty bins.
fn auto_bins(sorted: &[f64], span: f64) -> usize {
    let n = sorted.len();
    let sturges = (n as f64).log2().ceil() as usize + 1;
    let iqr = quantile(sorted, 0.75) - quantile(sorted, 0.25);
    let width = 2.0 * iqr / (n as f64).cbrt();
    let bins = if width > 0.0 && span > 0.0 { (span / width).ceil() as usize } else { sturges };
    bins.clamp(1, 100)
}

/// Linear-interpolation quantile of sorted data (numpy's default).
fn quantile(sorted: &[f64], p: f64) -> f64 {
    let pos = p * (sorted.len() - 1) as f64;
    let i = pos.floor() as usize;
    let frac = pos - i as f64;
    match sorted.get(i + 1) {
        Some(next) => sorted[i] + frac * (next - sorted[i]),
        None => sorted[i],
    }
}

/// Counts of finite values per bin; the last bin includes its right edge.
fn bin_counts(values: &[f64], edges: &[f64]) -> Vec<usize> {
    let bins = edges.len() - 1;
    let lo = edges[0];
    let hi = edges[bins];
    let mut counts = vec![0; bins];
    for &v in values.iter().filter(|v| v.is_finite()) {
        if v < lo || v > hi {
            continue;
        }
        let i = (((v - lo) / (hi - lo)) * bins as f64).floor() as usize;
        counts[i.min(bins - 1)] += 1;
    }
    counts
}

/// Tick positions at a 1-2-5 step giving about `target` intervals over [lo, hi], and the step.
/// With `integer`, the step is at least 1 (counts).
fn nice_ticks(lo: f64, hi: f64, target: usize, integer: bool) -> (Vec<f64>, f64) {
    let raw = (hi - lo) / target.max(1) as f64;
    if !(raw.is_finite() && raw > 0.0) {
        return (Vec::new(), 1.0);
    }
    let magnitude = 10f64.powf(raw.log10().floor());
    let mantissa = raw / magnitude;
    let nice = if mantissa < 1.5 {
        1.0
    } else if mantissa < 3.0 {
        2.0
    } else if mantissa < 7.0 {
        5.0
    } else {
        10.0
    };
    let mut step = nice * magnitude;
    if integer {
        step = step.max(1.0);
    }
    // Integer multiples of the step (not accumulated sums) keep 0.1·3 from printing as
    // 0.30000000000000004 and put 0 exactly on zero.
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let ticks = (first..=last).map(|k| k as f64 * step).collect();
    (ticks, step)
}

/// Compact labels for ticks at `step`: uniform decimals, U+2212 minus, no "−0", and a
/// mantissa-exponent form (`1.5e6`, `2e−4`) for very large or very small magnitudes.
fn tick_labels(ticks: &[f64], step: f64) -> Vec<String> {
    let max_abs = ticks.iter().fold(0.0_f64, |m, t| m.max(t.abs()));
    // The epsilon keeps a step of 1.0 computed as 10 × 0.1 from counting as 10⁻¹.
    let decade = |v: f64| (v.log10() + 1e-9).floor() as i32;
    let step_exp = decade(step);
    let scientific = max_abs >= 1e6 || (max_abs > 0.0 && max_abs < 1e-3);
    ticks
        .iter()
        .map(|&t| {
            if t.abs() < 1e-9 * step {
                return "0".to_string();
            }
            let text = if scientific {
                let exp = decade(max_abs);
                let decimals = (exp - step_exp).max(0) as usize;
                let mantissa = t / 10f64.powi(exp);
                format!("{mantissa:.decimals$}e{exp}")
            } else {
                let decimals = (-step_exp).max(0) as usize;
                format!("{t:.decimals$}")
            };
            text.replace('-', "\u{2212}")
        })
        .collect()
}

/// A short human number for captions (4 significant digits, trailing zeros trimmed).
fn format_compact(v: f64) -> String {
    if !v.is_finite() {
        return "?".to_string();
    }
    if v == 0.0 {
        return "0".to_string();
    }
    let exp = v.abs().log10().floor() as i32;
    if !(-3..6).contains(&exp) {
        return format!("{v:.3e}");
    }
    let decimals = (3 - exp).max(0) as usize;
    let mut s = format!("{v:.decimals$}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    s
}

/// Rough rendered width of `text` in a sans-serif font: 0.62 em per character, the average of
/// DejaVu Sans (the widest common fallback) so that labels never collide; Helvetica and Arial
/// come out a little narrower.
fn text_width(text: &str, font_px: f64) -> f64 {
    0.62 * font_px * text.chars().count() as f64
}

/// Series colours before they repeat.
pub const PALETTE_LEN: usize = PALETTE.len();

fn colour(i: usize) -> &'static str {
    PALETTE[i % PALETTE.len()]
}

// ---------------------------------------------------------------------------------------------
// Layout and drawing

fn open_svg(out: &mut String, width: f64, height: f64) {
    let (w, h) = (num(width), num(height));
    let _ = write!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="{FONT_FAMILY}" fill="{TEXT_COLOUR}">"#
    );
    out.push('\n');
    let _ = writeln!(out, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Swatch {
    Line,
    Dashed,
    Bar,
}

#[derive(Debug, Clone)]
struct LegendEntry {
    label: String,
    colour: &'static str,
    style: Swatch,
}

struct Axis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    labels: Vec<String>,
}

impl Axis {
    fn new((lo, hi): (f64, f64), target: usize, integer: bool) -> Self {
        let (ticks, step) = nice_ticks(lo, hi, target, integer);
        let labels = tick_labels(&ticks, step);
        Self { lo, hi, ticks, labels }
    }
}

/// What a figure needs from the layout: texts that take room and the data ranges.
#[derive(Clone, Copy)]
struct LayoutSpec<'a> {
    title: &'a str,
    y_label: &'a str,
    legend: &'a [LegendEntry],
    caption_lines: usize,
    x_range: (f64, f64),
    y_range: (f64, f64),
    integer_y: bool,
}

impl LayoutSpec<'_> {
    /// Lays the figure out with the legend inside the plot area if some position leaves all
    /// pixels that `occupied` reports for that layout uncovered, else in the right margin.
    fn place(&self, occupied: impl Fn(&Frame) -> Vec<(f64, f64)>) -> (Frame, Option<(f64, f64)>) {
        let inside = Frame::layout(self, false);
        if self.legend.is_empty() {
            return (inside, None);
        }
        match inside.free_legend_spot(self.legend, &occupied(&inside)) {
            Some(spot) => (inside, Some(spot)),
            None => (Frame::layout(self, true), None),
        }
    }
}

/// Row pitch and number of entries shown of an `n`-entry legend in the right margin, whose
/// rows must fit `room` px: the usual pitch where they fit, closer rows down to the font's
/// height, then as many entries as fit with one row left for the count of the rest.
fn outside_rows(n: usize, room: f64) -> (f64, usize) {
    let min_pitch = LEGEND_FONT_PX + 1.5;
    let pitch =
        if n == 0 { LEGEND_ROW_PX } else { (room / n as f64).clamp(min_pitch, LEGEND_ROW_PX) };
    let fit = (room / pitch).floor().max(1.0) as usize;
    (pitch, if n <= fit { n } else { fit - 1 })
}

/// Width and height of a boxed legend.
fn legend_size(entries: &[LegendEntry]) -> (f64, f64) {
    let text = entries.iter().map(|e| text_width(&e.label, LEGEND_FONT_PX)).fold(0.0, f64::max);
    (2.0 * LEGEND_PAD_PX + 26.0 + 6.0 + text, LEGEND_ROW_PX * entries.len() as f64 + 8.0)
}

/// Appends points every 4 px along a segment (the occupancy test checks points, so long
/// segments crossing a legend box must leave some inside it).
fn sample_segment(a: (f64, f64), b: (f64, f64), occupied: &mut Vec<(f64, f64)>) {
    let len = (b.0 - a.0).hypot(b.1 - a.1);
    let n = (len / 4.0).ceil().clamp(1.0, 10_000.0) as usize;
    for k in 0..=n {
        let f = k as f64 / n as f64;
        occupied.push((a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)));
    }
}

/// Appends a 4 px grid of points covering a box.
fn sample_box(x: f64, y: f64, w: f64, h: f64, occupied: &mut Vec<(f64, f64)>) {
    let nx = (w / 4.0).ceil().clamp(1.0, 1000.0) as usize;
    let ny = (h / 4.0).ceil().clamp(1.0, 1000.0) as usize;
    for i in 0..=nx {
        for j in 0..=ny {
            occupied.push((x + w * i as f64 / nx as f64, y + h * j as f64 / ny as f64));
        }
    }
}

/// Extends a tight data range to the neighbouring tick when that is within 2 % of the span,
/// so an axis over [0, 39.999] ends on its "40" tick.
fn snap_to_ticks((lo, hi): (f64, f64), target: usize) -> (f64, f64) {
    let (_, step) = nice_ticks(lo, hi, target, false);
    let slack = 0.02 * (hi - lo);
    let up = (hi / step).ceil() * step;
    let down = (lo / step).floor() * step;
    let hi = if up - hi <= slack { up } else { hi };
    let lo = if lo - down <= slack { down } else { lo };
    (lo, hi)
}

/// The plot area in pixels and the data ranges it maps.
struct Frame {
    left: f64,
    top: f64,
    width: f64,
    height: f64,
    x: Axis,
    y: Axis,
}

impl Frame {
    /// Places the plot area: the left margin fits the y tick labels, the right margin the
    /// legend, the bottom margin the x labels plus `caption_lines` lines of notes.
    fn layout(spec: &LayoutSpec<'_>, legend_outside: bool) -> Self {
        let LayoutSpec { title, y_label, legend, caption_lines, x_range, y_range, integer_y } =
            *spec;
        let top = if title.is_empty() { 16.0 } else { 40.0 };
        let bottom = 50.0 + 22.0 * caption_lines as f64;
        let height = HEIGHT_PX - top - bottom;
        // One tick per ~55 px vertically and ~95 px horizontally reads well at these fonts.
        let y = Axis::new(y_range, (height / 55.0).round().max(2.0) as usize, integer_y);
        let tick_w = y.labels.iter().map(|l| text_width(l, TICK_FONT_PX)).fold(0.0, f64::max);
        let label_room = if y_label.is_empty() { 0.0 } else { LABEL_FONT_PX + 12.0 };
        let left = 14.0 + label_room + tick_w + TICK_LEN_PX + 6.0;
        let legend_w = legend
            .iter()
            .map(|e| text_width(&e.label, LEGEND_FONT_PX))
            .fold(None, |m: Option<f64>, w| Some(m.map_or(w, |m| m.max(w))));
        let right = match legend_w {
            Some(w) if legend_outside => 14.0 + 26.0 + 6.0 + w + 12.0,
            _ => 20.0,
        };
        // Never let a long legend squeeze the plot below half the figure.
        let right = right.min(WIDTH_PX * 0.5 - left).max(20.0);
        let width = WIDTH_PX - left - right;
        let x_target = (width / 95.0).round().max(2.0) as usize;
        let x = Axis::new(snap_to_ticks(x_range, x_target), x_target, false);
        Self { left, top, width, height, x, y }
    }

    /// The first of nine inside positions (corners first, as matplotlib's "best") where the
    /// legend box covers none of the `occupied` pixels, or `None` to put it outside.
    fn free_legend_spot(
        &self,
        entries: &[LegendEntry],
        occupied: &[(f64, f64)],
    ) -> Option<(f64, f64)> {
        let (w, h) = legend_size(entries);
        if w > self.width - 16.0 || h > self.height - 16.0 {
            return None;
        }
        let xs = [self.right() - 8.0 - w, self.left + 8.0, self.left + 0.5 * (self.width - w)];
        let ys = [self.top + 8.0, self.bottom() - 8.0 - h, self.top + 0.5 * (self.height - h)];
        let order = [(0, 0), (1, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 0), (2, 1), (2, 2)];
        // A few pixels of clearance so the box does not touch a line.
        let pad = 4.0;
        order.iter().map(|&(i, j)| (xs[i], ys[j])).find(|&(x, y)| {
            !occupied.iter().any(|&(px, py)| {
                px >= x - pad && px <= x + w + pad && py >= y - pad && py <= y + h + pad
            })
        })
    }

    /// Pixels covered by a horizontal limit line and its label.
    fn hline_pixels(&self, v: f64, label: &str, occupied: &mut Vec<(f64, f64)>) {
        let y = self.sy(v);
        sample_segment((self.left, y), (self.right(), y), occupied);
        if !label.is_empty() {
            let (x_end, baseline) = self.hline_label_at(y);
            let w = text_width(label, NOTE_FONT_PX);
            sample_box(x_end - w, baseline - NOTE_FONT_PX, w, NOTE_FONT_PX + 2.0, occupied);
        }
    }

    /// Pixels covered by a vertical reference line and its label.
    fn vline_pixels(&self, v: f64, label: &str, occupied: &mut Vec<(f64, f64)>) {
        let x = self.sx(v);
        sample_segment((x, self.top), (x, self.bottom()), occupied);
        if !label.is_empty() {
            let (tx, anchor_start, baseline) = self.vline_label_at(x, label);
            let w = text_width(label, NOTE_FONT_PX);
            let x0 = if anchor_start { tx } else { tx - w };
            sample_box(x0, baseline - NOTE_FONT_PX, w, NOTE_FONT_PX + 2.0, occupied);
        }
    }

    /// Right end and baseline of a limit-line label: above the line unless that leaves the
    /// plot area.
    fn hline_label_at(&self, y: f64) -> (f64, f64) {
        let baseline =
            if y - self.top > NOTE_FONT_PX + 6.0 { y - 5.0 } else { y + NOTE_FONT_PX + 3.0 };
        (self.right() - 6.0, baseline)
    }

    /// x, whether the label starts there (else ends there), and baseline of a vertical-line
    /// label: right of the line, or left of it near the right edge.
    fn vline_label_at(&self, x: f64, label: &str) -> (f64, bool, f64) {
        let baseline = self.top + NOTE_FONT_PX + 4.0;
        if self.right() - x > text_width(label, NOTE_FONT_PX) + 10.0 {
            (x + 5.0, true, baseline)
        } else {
            (x - 5.0, false, baseline)
        }
    }

    fn sx(&self, v: f64) -> f64 {
        self.left + (v - self.x.lo) / (self.x.hi - self.x.lo) * self.width
    }

    fn sy(&self, v: f64) -> f64 {
        self.top + self.height - (v - self.y.lo) / (self.y.hi - self.y.lo) * self.height
    }

    fn right(&self) -> f64 {
        self.left + self.width
    }

    fn bottom(&self) -> f64 {
        self.top + self.height
    }

    /// Grid lines at the ticks, and a slightly darker line at y = 0 when it is inside.
    fn grid(&self, out: &mut String) {
        let mut d = String::new();
        for &t in &self.x.ticks {
            let x = crisp(self.sx(t));
            let _ = write!(d, "M{} {}V{}", num(x), num(self.top), num(self.bottom()));
        }
        for &t in &self.y.ticks {
            let y = crisp(self.sy(t));
            let _ = write!(d, "M{} {}H{}", num(self.left), num(y), num(self.right()));
        }
        let _ =
            writeln!(out, r#"<path d="{d}" stroke="{GRID_COLOUR}" stroke-width="1" fill="none"/>"#);
        if self.y.lo < 0.0 && self.y.hi > 0.0 {
            let y = crisp(self.sy(0.0));
            let _ = writeln!(
                out,
                r#"<path d="M{} {}H{}" stroke="{ZERO_COLOUR}" stroke-width="1" fill="none"/>"#,
                num(self.left),
                num(y),
                num(self.right())
            );
        }
    }

    /// Frame, tick marks, tick labels, axis labels and title (drawn over the data).
    fn axes(&self, out: &mut String, title: &str, x_label: &str, y_label: &str) {
        let mut d = String::new();
        for &t in &self.x.ticks {
            let x = crisp(self.sx(t));
            let _ = write!(d, "M{} {}v{}", num(x), num(self.bottom()), num(TICK_LEN_PX));
        }
        for &t in &self.y.ticks {
            let y = crisp(self.sy(t));
            let _ = write!(d, "M{} {}h{}", num(self.left), num(y), num(-TICK_LEN_PX));
        }
        let _ =
            writeln!(out, r#"<path d="{d}" stroke="{AXIS_COLOUR}" stroke-width="1" fill="none"/>"#);
        let _ = writeln!(
            out,
            r#"<rect x="{}" y="{}" width="{}" height="{}" stroke="{AXIS_COLOUR}" stroke-width="1" fill="none"/>"#,
            num(crisp(self.left)),
            num(crisp(self.top)),
            num(self.width.round()),
            num(self.height.round())
        );
        let _ = write!(out, r#"<g font-size="{}" text-anchor="middle">"#, num(TICK_FONT_PX));
        for (t, label) in self.x.ticks.iter().zip(&self.x.labels) {
            let _ = write!(
                out,
                r#"<text x="{}" y="{}">{}</text>"#,
                num(self.sx(*t)),
                num(self.bottom() + TICK_LEN_PX + TICK_FONT_PX + 2.0),
                escape(label)
            );
        }
        out.push_str("</g>\n");
        let _ = write!(out, r#"<g font-size="{}" text-anchor="end">"#, num(TICK_FONT_PX));
        for (t, label) in self.y.ticks.iter().zip(&self.y.labels) {
            let _ = write!(
                out,
                r#"<text x="{}" y="{}">{}</text>"#,
                num(self.left - TICK_LEN_PX - 4.0),
                // Baseline a third of the font below the tick centres the digits on it.
                num(self.sy(*t) + TICK_FONT_PX * 0.35),
                escape(label)
            );
        }
        out.push_str("</g>\n");
        if !x_label.is_empty() {
            let _ = writeln!(
                out,
                r#"<text x="{}" y="{}" font-size="{}" text-anchor="middle">{}</text>"#,
                num(self.left + 0.5 * self.width),
                num(self.bottom() + TICK_LEN_PX + TICK_FONT_PX + LABEL_FONT_PX + 12.0),
                num(LABEL_FONT_PX),
                escape(x_label)
            );
        }
        if !y_label.is_empty() {
            let (x, y) = (14.0 + LABEL_FONT_PX * 0.8, self.top + 0.5 * self.height);
            let _ = writeln!(
                out,
                r#"<text x="{}" y="{}" font-size="{}" text-anchor="middle" transform="rotate(-90 {} {})">{}</text>"#,
                num(x),
                num(y),
                num(LABEL_FONT_PX),
                num(x),
                num(y),
                escape(y_label)
            );
        }
        if !title.is_empty() {
            let _ = writeln!(
                out,
                r#"<text x="{}" y="{}" font-size="{}" font-weight="bold" text-anchor="middle">{}</text>"#,
                num(self.left + 0.5 * self.width),
                num(self.top - 14.0),
                num(TITLE_FONT_PX),
                escape(title)
            );
        }
    }

    /// Draws the legend inside the plot at `spot` (top-left of a boxed legend) or, for
    /// `None`, in the right margin.
    fn legend(&self, out: &mut String, entries: &[LegendEntry], spot: Option<(f64, f64)>) {
        if entries.is_empty() {
            return;
        }
        let (x0, y0) = match spot {
            Some((x, y)) => {
                let (w, h) = legend_size(entries);
                let _ = writeln!(
                    out,
                    r#"<rect x="{}" y="{}" width="{}" height="{}" rx="2" fill="white" fill-opacity="0.9" stroke="{LEGEND_FRAME_COLOUR}" stroke-width="1"/>"#,
                    num(x),
                    num(y),
                    num(w),
                    num(h)
                );
                (x + LEGEND_PAD_PX, y + 4.0)
            }
            None => (self.right() + 14.0, self.top),
        };
        // In the margin the rows close up to fit the figure's height; what still does not fit
        // is counted in a last row instead of being cut off at the edge.
        let (pitch, shown) = match spot {
            Some(_) => (LEGEND_ROW_PX, entries.len()),
            None => outside_rows(entries.len(), HEIGHT_PX - y0 - 10.0),
        };
        let _ = write!(out, r#"<g font-size="{}">"#, num(LEGEND_FONT_PX));
        for (i, e) in entries.iter().enumerate().take(shown) {
            let y = y0 + 10.0 + pitch * i as f64;
            match e.style {
                Swatch::Line | Swatch::Dashed => {
                    let dash =
                        if e.style == Swatch::Dashed { r#" stroke-dasharray="6 3.5""# } else { "" };
                    let _ = write!(
                        out,
                        r#"<path d="M{} {}h26" stroke="{}" stroke-width="{}"{dash} fill="none"/>"#,
                        num(x0),
                        num(y),
                        e.colour,
                        num(LINE_WIDTH_PX + 0.4)
                    );
                }
                Swatch::Bar => {
                    let _ = write!(
                        out,
                        r#"<rect x="{}" y="{}" width="26" height="11" fill="{c}" fill-opacity="{}" stroke="{c}" stroke-width="1.4"/>"#,
                        num(x0),
                        num(y - 5.5),
                        num(BAR_OPACITY + 0.1),
                        c = e.colour
                    );
                }
            }
            let _ = write!(
                out,
                r#"<text x="{}" y="{}">{}</text>"#,
                num(x0 + 32.0),
                num(y + LEGEND_FONT_PX * 0.35),
                escape(&e.label)
            );
        }
        if shown < entries.len() {
            let _ = write!(
                out,
                r#"<text x="{}" y="{}">… {} more</text>"#,
                num(x0),
                num(y0 + 10.0 + pitch * shown as f64 + LEGEND_FONT_PX * 0.35),
                entries.len() - shown
            );
        }
        out.push_str("</g>\n");
    }

    /// A dotted limit line across the plot, labelled at its right end. The label sits above
    /// the line unless that would leave the plot area; a white halo keeps it readable over
    /// data.
    fn hline(&self, out: &mut String, v: f64, label: &str) {
        let y = self.sy(v);
        let _ = writeln!(
            out,
            r#"<path d="M{} {}H{}" stroke="{LIMIT_COLOUR}" stroke-width="1.4" stroke-dasharray="1.5 3" stroke-linecap="round" fill="none"/>"#,
            num(self.left),
            num(y),
            num(self.right())
        );
        if label.is_empty() {
            return;
        }
        let (tx, ty) = self.hline_label_at(y);
        let _ = writeln!(
            out,
            r#"<text x="{}" y="{}" font-size="{}" text-anchor="end" fill="{LIMIT_COLOUR}" stroke="white" stroke-width="3" stroke-linejoin="round" paint-order="stroke">{}</text>"#,
            num(tx),
            num(ty),
            num(NOTE_FONT_PX),
            escape(label)
        );
    }

    /// A dotted vertical reference line, labelled at the top (to its right, or to its left
    /// near the right edge).
    fn vline(&self, out: &mut String, v: f64, label: &str) {
        let x = self.sx(v);
        let _ = writeln!(
            out,
            r#"<path d="M{} {}V{}" stroke="{LIMIT_COLOUR}" stroke-width="1.4" stroke-dasharray="1.5 3" stroke-linecap="round" fill="none"/>"#,
            num(x),
            num(self.top),
            num(self.bottom())
        );
        if label.is_empty() {
            return;
        }
        let (tx, starts, ty) = self.vline_label_at(x, label);
        let anchor = if starts { "start" } else { "end" };
        let _ = writeln!(
            out,
            r#"<text x="{}" y="{}" font-size="{}" text-anchor="{anchor}" fill="{LIMIT_COLOUR}" stroke="white" stroke-width="3" stroke-linejoin="round" paint-order="stroke">{}</text>"#,
            num(tx),
            num(ty),
            num(NOTE_FONT_PX),
            escape(label)
        );
    }

    /// The middle third of the plot, where [`Self::centre_note`] writes.
    fn centre_note_pixels(&self, occupied: &mut Vec<(f64, f64)>) {
        let (w, h) = (self.width / 3.0, self.height / 3.0);
        sample_box(self.left + w, self.top + h, w, h, occupied);
    }

    fn centre_note(&self, out: &mut String, note: &str) {
        let _ = writeln!(
            out,
            r#"<text x="{}" y="{}" font-size="{}" text-anchor="middle" fill="{NOTE_COLOUR}">{}</text>"#,
            num(self.left + 0.5 * self.width),
            num(self.top + 0.5 * self.height),
            num(LABEL_FONT_PX),
            escape(note)
        );
    }
}

/// Moves a 1 px line onto a half-pixel so it renders crisp instead of blurred over two rows.
fn crisp(v: f64) -> f64 {
    v.floor() + 0.5
}

/// Builds a polyline path that restarts (`M`) after every non-finite point and remembers
/// points that ended up alone between breaks, which a path would not show.
struct PathBuilder {
    d: String,
    run_len: usize,
    run_start: (f64, f64),
    isolated: Vec<(f64, f64)>,
}

impl PathBuilder {
    fn new() -> Self {
        Self { d: String::new(), run_len: 0, run_start: (0.0, 0.0), isolated: Vec::new() }
    }

    fn point(&mut self, (x, y): (f64, f64)) {
        let cmd = if self.run_len == 0 { 'M' } else { 'L' };
        if self.run_len == 0 {
            self.run_start = (x, y);
        }
        let _ = write!(self.d, "{cmd}{} {}", num(x), num(y));
        self.run_len += 1;
    }

    fn break_line(&mut self) {
        if self.run_len == 1 {
            self.isolated.push(self.run_start);
        }
        self.run_len = 0;
    }
}

/// Consecutive points inside one pixel column, reduced to first, lowest, highest and last
/// (in their original order) — the envelope a 1 px renderer would draw anyway.
struct ColumnBucket {
    column: i64,
    first: (usize, (f64, f64)),
    low: (usize, (f64, f64)),
    high: (usize, (f64, f64)),
    last: (usize, (f64, f64)),
}

impl ColumnBucket {
    fn new(i: usize, p: (f64, f64)) -> Self {
        Self { column: p.0.floor() as i64, first: (i, p), low: (i, p), high: (i, p), last: (i, p) }
    }

    fn add(&mut self, i: usize, p: (f64, f64)) {
        // Screen y grows downwards: "low" is the largest pixel y.
        if p.1 > self.low.1.1 {
            self.low = (i, p);
        }
        if p.1 < self.high.1.1 {
            self.high = (i, p);
        }
        self.last = (i, p);
    }

    fn flush(&self, path: &mut PathBuilder) {
        let mut pts = [self.first, self.low, self.high, self.last];
        pts.sort_by_key(|(i, _)| *i);
        let mut previous = None;
        for (i, p) in pts {
            if previous != Some(i) {
                path.point(p);
                previous = Some(i);
            }
        }
    }
}

fn draw_series(out: &mut String, frame: &Frame, s: &Series, colour: &str) {
    let downsample = s.x.len().min(s.y.len()) > DOWNSAMPLE_ABOVE;
    let mut path = PathBuilder::new();
    let mut bucket: Option<ColumnBucket> = None;
    for (i, (&x, &y)) in s.x.iter().zip(&s.y).enumerate() {
        if !(x.is_finite() && y.is_finite()) {
            if let Some(b) = bucket.take() {
                b.flush(&mut path);
            }
            path.break_line();
            continue;
        }
        let p = (frame.sx(x), frame.sy(y));
        if !downsample {
            path.point(p);
            continue;
        }
        match &mut bucket {
            Some(b) if b.column == p.0.floor() as i64 => b.add(i, p),
            _ => {
                if let Some(b) = bucket.replace(ColumnBucket::new(i, p)) {
                    b.flush(&mut path);
                }
            }
        }
    }
    if let Some(b) = bucket.take() {
        b.flush(&mut path);
    }
    path.break_line();
    let dash = if s.dashed { r#" stroke-dasharray="6 3.5""# } else { "" };
    if !path.d.is_empty() {
        let _ = writeln!(
            out,
            r#"<path d="{}" stroke="{colour}" stroke-width="{}"{dash} stroke-linejoin="round" stroke-linecap="round" fill="none"/>"#,
            path.d,
            num(LINE_WIDTH_PX)
        );
    }
    for (x, y) in &path.isolated {
        let _ =
            writeln!(out, r#"<circle cx="{}" cy="{}" r="2.6" fill="{colour}"/>"#, num(*x), num(*y));
    }
}

/// Pixels a series covers: its vertices and points along each segment between them.
fn series_pixels(frame: &Frame, s: &Series, occupied: &mut Vec<(f64, f64)>) {
    let mut previous: Option<(f64, f64)> = None;
    for (&x, &y) in s.x.iter().zip(&s.y) {
        if !(x.is_finite() && y.is_finite()) {
            previous = None;
            continue;
        }
        let p = (frame.sx(x), frame.sy(y));
        match previous {
            Some(q) if (p.0 - q.0).abs() + (p.1 - q.1).abs() > 4.0 => {
                sample_segment(q, p, occupied)
            }
            _ => occupied.push(p),
        }
        previous = Some(p);
    }
}

/// Pixels a group's bars cover.
fn bar_pixels(frame: &Frame, edges: &[f64], counts: &[usize], occupied: &mut Vec<(f64, f64)>) {
    let base = frame.sy(0.0);
    for (i, &c) in counts.iter().enumerate().filter(|(_, c)| **c > 0) {
        let (x0, x1) = (frame.sx(edges[i]), frame.sx(edges[i + 1]));
        let top = frame.sy(c as f64);
        sample_box(x0, top, x1 - x0, base - top, occupied);
    }
}

/// One group's bars: translucent filled columns plus an opaque step outline, so overlapping
/// groups stay distinguishable by their edges.
fn draw_bars(out: &mut String, frame: &Frame, edges: &[f64], counts: &[usize], colour: &str) {
    let base = frame.sy(0.0);
    let mut fill = String::new();
    let mut outline = String::new();
    let mut drawing = false;
    for (i, &c) in counts.iter().enumerate() {
        let (x0, x1) = (frame.sx(edges[i]), frame.sx(edges[i + 1]));
        if c == 0 {
            if drawing {
                let _ = write!(outline, "V{}", num(base));
                drawing = false;
            }
            continue;
        }
        let y = frame.sy(c as f64);
        let _ = write!(fill, "M{} {}V{}H{}V{}Z", num(x0), num(base), num(y), num(x1), num(base));
        if drawing {
            let _ = write!(outline, "V{}H{}", num(y), num(x1));
        } else {
            let _ = write!(outline, "M{} {}V{}H{}", num(x0), num(base), num(y), num(x1));
            drawing = true;
        }
    }
    if drawing {
        let _ = write!(outline, "V{}", num(base));
    }
    if fill.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        r#"<path d="{fill}" fill="{colour}" fill-opacity="{}" stroke="none"/>"#,
        num(BAR_OPACITY)
    );
    let _ = writeln!(
        out,
        r#"<path d="{outline}" stroke="{colour}" stroke-width="1.5" stroke-linejoin="miter" fill="none"/>"#
    );
}

/// Skips an XML declaration, doctype or comments and leading whitespace before the root.
fn strip_prolog(doc: &str) -> &str {
    let mut rest = doc.trim_start();
    loop {
        if let Some(after) = rest.strip_prefix("<?") {
            rest = after.find("?>").map_or("", |i| &after[i + 2..]).trim_start();
        } else if let Some(after) = rest.strip_prefix("<!--") {
            rest = after.find("-->").map_or("", |i| &after[i + 3..]).trim_start();
        } else if rest.starts_with("<!") {
            rest = rest.find('>').map_or("", |i| &rest[i + 1..]).trim_start();
        } else {
            return rest;
        }
    }
}

/// `width`/`height` of the root `<svg>` tag, defaulting to the figure size.
fn root_size(body: &str) -> (f64, f64) {
    let tag = body.find('>').map_or(body, |i| &body[..i]);
    let attr = |name: &str| -> Option<f64> {
        let key = format!(" {name}=\"");
        let start = tag.find(&key)? + key.len();
        let len = tag[start..].find('"')?;
        tag[start..start + len].trim_end_matches("px").parse().ok().filter(|v: &f64| *v > 0.0)
    };
    (attr("width").unwrap_or(WIDTH_PX), attr("height").unwrap_or(HEIGHT_PX))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "a failed unwrap is a failed test")]
mod tests {
    use super::*;

    /// A tiny XML well-formedness checker: balanced and properly nested tags, one root,
    /// quoted attributes without duplicates, only known entities, no raw `<` in text. Returns
    /// every attribute value for further checks.
    fn check_xml(doc: &str) -> Result<Vec<(String, String)>, String> {
        let mut stack: Vec<String> = Vec::new();
        let mut attrs = Vec::new();
        let mut roots = 0;
        let mut rest = doc;
        let check_entities = |text: &str| -> Result<(), String> {
            let mut t = text;
            while let Some(i) = t.find('&') {
                let after = &t[i + 1..];
                let end = after.find(';').ok_or_else(|| format!("unterminated entity in {t:?}"))?;
                let name = &after[..end];
                let ok = matches!(name, "amp" | "lt" | "gt" | "quot" | "apos")
                    || (name.starts_with('#') && name[1..].chars().all(|c| c.is_ascii_digit()));
                if !ok {
                    return Err(format!("unknown entity &{name};"));
                }
                t = &after[end + 1..];
            }
            Ok(())
        };
        while let Some(open) = rest.find('<') {
            let text = &rest[..open];
            if !text.trim().is_empty() && stack.is_empty() {
                return Err(format!("text outside the root: {text:?}"));
            }
            check_entities(text)?;
            rest = &rest[open..];
            if rest.starts_with("<?") {
                let end = rest.find("?>").ok_or("unterminated declaration")?;
                rest = &rest[end + 2..];
                continue;
            }
            if rest.starts_with("<!--") {
                let end = rest.find("-->").ok_or("unterminated comment")?;
                rest = &rest[end + 3..];
                continue;
            }
            let close = rest.find('>').ok_or("unterminated tag")?;
            let tag = &rest[1..close];
            rest = &rest[close + 1..];
            if tag.contains('<') {
                return Err(format!("'<' inside tag {tag:?}"));
            }
            if let Some(name) = tag.strip_prefix('/') {
                let top = stack.pop().ok_or_else(|| format!("</{name}> without opening"))?;
                if top != name.trim() {
                    return Err(format!("</{name}> closes <{top}>"));
                }
                continue;
            }
            let self_closing = tag.ends_with('/');
            let body = tag.trim_end_matches('/');
            let name_end = body.find(char::is_whitespace).unwrap_or(body.len());
            let name = &body[..name_end];
            if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
                return Err(format!("bad tag name {name:?}"));
            }
            // attributes: name="value" pairs separated by whitespace
            let mut a = body[name_end..].trim_start();
            let mut seen = Vec::new();
            while !a.is_empty() {
                let eq =
                    a.find('=').ok_or_else(|| format!("attribute without value in <{name}>"))?;
                let key = a[..eq].trim();
                if key.is_empty() || key.contains(char::is_whitespace) {
                    return Err(format!("bad attribute name {key:?} in <{name}>"));
                }
                let after = &a[eq + 1..];
                let quote = after.chars().next().ok_or("missing attribute value")?;
                if quote != '"' && quote != '\'' {
                    return Err(format!("unquoted attribute {key} in <{name}>"));
                }
                let vend = after[1..].find(quote).ok_or("unterminated attribute value")?;
                let value = &after[1..1 + vend];
                check_entities(value)?;
                if seen.contains(&key) {
                    return Err(format!("duplicate attribute {key} in <{name}>"));
                }
                seen.push(key);
                attrs.push((key.to_string(), value.to_string()));
                a = after[1 + vend + 1..].trim_start();
            }
            if stack.is_empty() {
                roots += 1;
            }
            if !self_closing {
                stack.push(name.to_string());
            }
        }
        if !rest.trim().is_empty() {
            return Err(format!("trailing text {rest:?}"));
        }
        if let Some(open) = stack.pop() {
            return Err(format!("<{open}> never closed"));
        }
        if roots != 1 {
            return Err(format!("{roots} root elements"));
        }
        Ok(attrs)
    }

    /// Well-formed, an `<svg>` root, and no NaN/inf in any attribute.
    fn assert_valid_svg(doc: &str) {
        let attrs = check_xml(doc).unwrap_or_else(|e| panic!("not well-formed: {e}\n{doc}"));
        assert!(doc.starts_with("<svg "));
        for (k, v) in attrs {
            let lower = v.to_ascii_lowercase();
            assert!(!lower.contains("nan") && !lower.contains("inf"), "{k}=\"{v}\"");
        }
    }

    fn step_response(n: usize) -> Series {
        let dt = 40.0 / n as f64;
        let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
        let y = t.iter().map(|t| 1.0 - (-0.1 * t).exp() * (2.0 * t).cos()).collect();
        Series::new("response", t, y)
    }

    #[test]
    fn checker_rejects_malformed_documents() {
        assert!(check_xml("<svg><g></svg>").is_err());
        assert!(check_xml("<svg a=1/>").is_err());
        assert!(check_xml("<svg>a & b</svg>").is_err());
        assert!(check_xml("<svg a=\"1\" a=\"2\"/>").is_err());
        assert!(check_xml("<svg/><svg/>").is_err());
        assert!(check_xml("<svg x=\"&amp;\">&lt;ok&gt;</svg>").is_ok());
    }

    #[test]
    fn escape_handles_markup_characters() {
        assert_eq!(escape(r#"a<b & "c" 'd'>"#), "a&lt;b &amp; &quot;c&quot; &#39;d&#39;&gt;");
        assert_eq!(escape("bell\u{7}"), "bell ");
    }

    #[test]
    fn nice_ticks_use_one_two_five_steps() {
        let (t, step) = nice_ticks(0.0, 1.0, 5, false);
        assert!((step - 0.2).abs() < 1e-15);
        assert_eq!(tick_labels(&t, step), ["0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
        let (t, step) = nice_ticks(-0.53, 0.53, 6, false);
        assert!((step - 0.2).abs() < 1e-15);
        assert_eq!(tick_labels(&t, step), ["−0.4", "−0.2", "0", "0.2", "0.4"]);
        let (t, step) = nice_ticks(0.0, 40.0, 6, false);
        assert!((step - 5.0).abs() < 1e-12);
        assert_eq!(t.len(), 9);
        // counts never get fractional steps
        let (_, step) = nice_ticks(0.0, 2.0, 8, true);
        assert!(step >= 1.0);
        assert!(nice_ticks(1.0, 1.0, 5, false).0.is_empty());
    }

    #[test]
    fn tick_labels_are_compact_for_large_and_small_magnitudes() {
        let (t, step) = nice_ticks(0.0, 3.0e6, 3, false);
        assert_eq!(tick_labels(&t, step), ["0", "1e6", "2e6", "3e6"]);
        let (t, step) = nice_ticks(1.2e6, 1.6e6, 2, false);
        assert_eq!(tick_labels(&t, step), ["1.2e6", "1.4e6", "1.6e6"]);
        let (t, step) = nice_ticks(-4e-4, 4e-4, 4, false);
        assert_eq!(tick_labels(&t, step), ["−4e−4", "−2e−4", "0", "2e−4", "4e−4"]);
        let (t, step) = nice_ticks(0.0, 120_000.0, 6, false);
        assert_eq!(tick_labels(&t, step)[1], "20000");
        // a step of 1 reached through mantissa 10 × 0.1 still prints without decimals
        let (t, step) = nice_ticks(0.0, 0.8, 1, false);
        assert_eq!(tick_labels(&t, step), ["0"]);
        let (t, step) = nice_ticks(0.0, 8.0, 1, false);
        assert_eq!(tick_labels(&t, step), ["0"]);
        assert_eq!(tick_labels(&[0.0, 0.1, 0.2], 10.0 * 0.01), ["0", "0.1", "0.2"]);
    }

    #[test]
    fn line_plot_is_valid_and_contains_labels_legend_and_limits() {
        let mut plot = LinePlot::new("Step <response> & limits", "time (s)", "pitch (rad)");
        plot.series.push(step_response(400));
        plot.series.push(Series::new("command", vec![0.0, 40.0], vec![1.0, 1.0]).dashed());
        plot.hlines.push((0.5, "δ_max = 0.5 rad".into()));
        plot.hlines.push((-0.5, "δ_min".into()));
        let svg = plot.render();
        assert_valid_svg(&svg);
        assert!(svg.contains("Step &lt;response&gt; &amp; limits"));
        assert!(svg.contains(">response</text>") && svg.contains(">command</text>"));
        assert!(svg.contains("δ_max = 0.5 rad") && svg.contains(LIMIT_COLOUR));
        assert!(svg.contains("stroke-dasharray=\"6 3.5\""));
        assert!(svg.contains(PALETTE[0]) && svg.contains(PALETTE[1]));
        // y range includes −0.5 even though the data do not go below 0: a tick at −0.5
        assert!(svg.contains(">−0.5</text>"), "{svg}");
    }

    #[test]
    fn line_plot_breaks_at_non_finite_points_and_marks_isolated_ones() {
        let x = vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let y = vec![0.0, 1.0, f64::NAN, 2.0, f64::INFINITY, 1.0, 0.5];
        let mut plot = LinePlot::new("gaps", "x", "y");
        plot.series.push(Series::new("gappy", x, y));
        let svg = plot.render();
        assert_valid_svg(&svg);
        let path = svg.lines().find(|l| l.contains(PALETTE[0]) && l.starts_with("<path")).unwrap();
        // three runs: [0,1], [3], [5,6] → three M commands, one isolated point as a circle
        assert_eq!(path.matches('M').count(), 3, "{path}");
        assert_eq!(svg.matches("<circle").count(), 1);
    }

    #[test]
    fn line_plot_handles_constant_single_point_and_empty_inputs() {
        let mut constant = LinePlot::new("constant", "t", "y");
        constant.series.push(Series::new("c", vec![0.0, 1.0, 2.0], vec![3.0; 3]));
        assert_valid_svg(&constant.render());

        let mut zero = LinePlot::new("", "", "");
        zero.series.push(Series::new("", vec![0.0, 1.0], vec![0.0, 0.0]));
        assert_valid_svg(&zero.render());

        let mut single = LinePlot::new("single", "t", "y");
        single.series.push(Series::new("p", vec![2.0], vec![-7.0]));
        let svg = single.render();
        assert_valid_svg(&svg);
        assert_eq!(svg.matches("<circle").count(), 1);

        let mut all_nan = LinePlot::new("nan", "t", "y");
        all_nan.series.push(Series::new("n", vec![0.0, 1.0], vec![f64::NAN, f64::NAN]));
        let svg = all_nan.render();
        assert_valid_svg(&svg);
        assert!(svg.contains("no finite data"));

        let empty = LinePlot::default();
        assert_valid_svg(&empty.render());

        let mut mismatched = LinePlot::new("m", "t", "y");
        mismatched.series.push(Series::new("m", vec![0.0, 1.0, 2.0], vec![1.0]));
        assert_valid_svg(&mismatched.render());
    }

    /// x of the boxed (inside) legend, if the figure has one.
    fn inside_legend_x(svg: &str) -> Option<f64> {
        let line = svg.lines().find(|l| l.contains(LEGEND_FRAME_COLOUR))?;
        let start = line.find(" x=\"")? + 4;
        let len = line[start..].find('"')?;
        line[start..start + len].parse().ok()
    }

    #[test]
    fn legend_goes_inside_where_free_and_outside_when_crowded() {
        // A rising diagonal crosses the top-right corner, so the first free spot is top-left.
        let mut diagonal = LinePlot::new("d", "x", "y");
        diagonal.series.push(Series::new("y = x", vec![0.0, 1.0], vec![0.0, 1.0]));
        let x = inside_legend_x(&diagonal.render()).expect("legend inside");
        assert!(x < 150.0, "legend at x = {x}, expected top-left");

        // Noise over the whole plot area leaves no free spot: legend in the right margin.
        let mut crowded = LinePlot::new("c", "x", "y");
        let t: Vec<f64> = (0..3000).map(f64::from).collect();
        let y = t.iter().map(|t| (t * 12.9898).sin().fract()).collect();
        crowded.series.push(Series::new("noise", t, y));
        let svg = crowded.render();
        assert!(inside_legend_x(&svg).is_none());
        assert!(svg.contains(">noise</text>"));
    }

    #[test]
    fn a_long_legend_in_the_margin_stays_inside_the_figure() {
        // gla_weights plots 22 controllers: the 20 px rows would run past the bottom edge.
        let text_ys = |svg: &str| -> Vec<f64> {
            svg.split("<text x=\"")
                .skip(1)
                .filter_map(|t| t.split('"').nth(2)?.parse().ok())
                .collect()
        };
        for n in [22usize, 40] {
            let mut plot = LinePlot::new("many", "x", "y");
            let t: Vec<f64> = (0..3000).map(f64::from).collect();
            for i in 0..n {
                let y = t.iter().map(|t| (t * 12.9898 + i as f64).sin().fract()).collect();
                plot.series.push(Series::new(format!("law {i}"), t.clone(), y));
            }
            let svg = plot.render();
            assert_valid_svg(&svg);
            assert!(inside_legend_x(&svg).is_none(), "{n} entries: expected the margin");
            let bottom = text_ys(&svg).into_iter().fold(0.0, f64::max);
            assert!(bottom < HEIGHT_PX - 4.0, "{n} entries: text at y = {bottom}");
            let shown = (0..n).filter(|i| svg.contains(&format!(">law {i}</text>"))).count();
            if n == 22 {
                // Closer rows fit them all.
                assert_eq!(shown, n);
                assert!(!svg.contains(" more</text>"));
            } else {
                // The rest counted, nothing lost silently; the first entries shown.
                assert!(shown >= 20, "{shown} shown");
                assert!(
                    svg.contains(&format!(">… {} more</text>", n - shown)),
                    "count of the rest"
                );
                assert!((0..shown).all(|i| svg.contains(&format!(">law {i}</text>"))));
            }
        }
    }

    #[test]
    fn long_series_are_downsampled_per_pixel_column() {
        let mut plot = LinePlot::new("long", "time (s)", "y");
        plot.series.push(step_response(40_000));
        let svg = plot.render();
        assert_valid_svg(&svg);
        let path = svg.lines().find(|l| l.contains(PALETTE[0]) && l.starts_with("<path")).unwrap();
        let vertices = path.matches(['M', 'L']).count();
        // at most 4 vertices per pixel column of a < 720 px wide plot area
        assert!(vertices <= 4 * 720, "{vertices} vertices");
        assert!(vertices > 500, "{vertices} vertices: envelope lost");
        assert!(svg.len() < 120_000, "{} bytes", svg.len());
        // the envelope keeps the true extremes: the first overshoot peak y ≈ 1.855 at t ≈ π/2
        let short = {
            let mut p = LinePlot::new("long", "time (s)", "y");
            p.series.push(step_response(3000));
            p.render()
        };
        let y_ticks = |s: &str| s.matches("text-anchor=\"end\"").count();
        assert_eq!(y_ticks(&svg), y_ticks(&short));
    }

    #[test]
    fn histogram_shares_edges_and_counts_every_finite_value() {
        let a: Vec<f64> = (0..100).map(|i| f64::from(i) / 100.0).collect();
        let b: Vec<f64> = (0..50).map(|i| 0.5 + f64::from(i) / 50.0).collect();
        let hist = Histogram {
            title: "peak".into(),
            x_label: "x".into(),
            groups: vec![("A".into(), a.clone()), ("B".into(), b.clone())],
            bins: 10,
            vlines: vec![(1.2, "limit".into())],
        };
        let edges = hist.bin_edges().unwrap();
        assert_eq!(edges.len(), 11);
        assert!((edges[0] - 0.0).abs() < 1e-15 && (edges[10] - 1.48).abs() < 1e-15);
        assert_eq!(bin_counts(&a, &edges).iter().sum::<usize>(), 100);
        assert_eq!(bin_counts(&b, &edges).iter().sum::<usize>(), 50);
        let svg = hist.render();
        assert_valid_svg(&svg);
        assert!(svg.contains("A (n = 100)") && svg.contains("B (n = 50)"));
        assert!(svg.contains(">limit</text>"));
        assert!(svg.contains("10 bins of width 0.148 (given)"), "{svg}");
    }

    #[test]
    fn histogram_notes_non_finite_values_in_caption() {
        let hist = Histogram {
            title: "with gaps".into(),
            x_label: "x".into(),
            groups: vec![
                ("LQG".into(), vec![1.0, 2.0, f64::NAN, f64::INFINITY, 2.5]),
                ("MPC".into(), vec![1.5, 1.7, 2.1]),
                ("MPC_LQG".into(), vec![f64::NEG_INFINITY, 1.0]),
            ],
            bins: 0,
            vlines: vec![],
        };
        let svg = hist.render();
        assert_valid_svg(&svg);
        assert!(svg.contains("non-finite values not shown — LQG: 2, MPC_LQG: 1"), "{svg}");
        assert!(svg.contains("LQG (n = 3)") && svg.contains("Freedman–Diaconis"));
    }

    #[test]
    fn histogram_handles_constant_empty_and_all_nan_groups() {
        let constant = Histogram {
            groups: vec![("c".into(), vec![2.0; 20])],
            ..Histogram::new("constant", "x")
        };
        let edges = constant.bin_edges().unwrap();
        assert_eq!(edges.len(), 2, "automatic binning of constant data uses one bin");
        assert!((edges[0] - 1.5).abs() < 1e-15 && (edges[1] - 2.5).abs() < 1e-15);
        assert_valid_svg(&constant.render());

        let none = Histogram {
            groups: vec![("e".into(), vec![]), ("n".into(), vec![f64::NAN])],
            ..Histogram::new("none", "x")
        };
        assert!(none.bin_edges().is_none());
        let svg = none.render();
        assert_valid_svg(&svg);
        assert!(svg.contains("no finite data"));
        assert_valid_svg(&Histogram::default().render());
    }

    #[test]
    fn auto_bins_follow_freedman_diaconis() {
        // 1000 uniform values on [0, 1): IQR = 0.4995, width = 2·IQR/10 = 0.0999,
        // span 1 / 0.0999 = 10.01 → 11 bins
        let v: Vec<f64> = (0..1000).map(|i| f64::from(i) / 1000.0).collect();
        assert_eq!(auto_bins(&v, 1.0), 11);
        // zero IQR → Sturges: ⌈log2 64⌉ + 1 = 7
        let mut spiky = vec![1.0; 64];
        spiky[0] = 0.0;
        assert_eq!(auto_bins(&spiky, 1.0), 7);
    }

    #[test]
    fn contour_segments_lie_on_the_level_set_and_heat_maps_render() {
        // v = x + y on a 5 × 4 grid: every contour point satisfies x + y = 1, and the
        // contour crosses the grid from one side to the other.
        let x: Vec<f64> = (0..5).map(|i| i as f64 * 0.25).collect();
        let y: Vec<f64> = (0..4).map(|i| i as f64 / 3.0).collect();
        let values: Vec<f64> = y.iter().flat_map(|&b| x.iter().map(move |&a| a + b)).collect();
        let seg = contour_segments(&x, &y, &values, 1.0);
        assert!(!seg.is_empty());
        for (a, b) in &seg {
            assert!((a.0 + a.1 - 1.0).abs() < 1e-12 && (b.0 + b.1 - 1.0).abs() < 1e-12);
        }
        // Constant below the level: no contour.
        assert!(contour_segments(&x, &y, &[0.5; 20], 1.0).is_empty());
        let map = HeatMap {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            x,
            y,
            values,
            level: 1.0,
            level_label: "ρ = 1".into(),
        };
        let svg = map.render();
        assert!(svg.matches("<rect").count() >= 20);
        assert!(!svg.contains("NaN") && svg.contains("stroke=\"#000000\""));
    }

    #[test]
    fn small_multiples_nest_panels_in_a_grid() {
        let mut plot = LinePlot::new("a", "t", "y");
        plot.series.push(step_response(100));
        let panels = vec![plot.render(), Histogram::default().render(), plot.render()];
        let svg = small_multiples(&panels, 2);
        assert_valid_svg(&svg);
        assert!(
            svg.starts_with(r#"<svg xmlns="http://www.w3.org/2000/svg" width="1440" height="880""#)
        );
        assert!(svg.contains(r#"<svg x="720" y="0""#) && svg.contains(r#"<svg x="0" y="440""#));
        assert_eq!(svg.matches("<svg").count(), 4);
        // junk panels are skipped, a declaration is tolerated, zero columns means one
        let odd = vec!["not svg".to_string(), format!("<?xml version=\"1.0\"?>\n{}", panels[0])];
        let svg = small_multiples(&odd, 0);
        assert_valid_svg(&svg);
        assert_eq!(svg.matches("<svg").count(), 2);
        assert_valid_svg(&small_multiples(&[], 3));
    }

    #[test]
    fn attribute_numbers_never_print_non_finite() {
        assert_eq!(num(f64::NAN), "0");
        assert_eq!(num(f64::INFINITY), "0");
        assert_eq!(num(-0.001), "0");
        assert_eq!(num(12.5), "12.5");
        assert_eq!(num(3.0), "3");
    }
}
