//! PNG plots of a run (plotters' bitmap backend): the scan-to-brake latency histogram; TTC,
//! warning index and level over time per track; the working areas and the tracks seen from
//! above; the ground-truth volume per dig.
//!
//! Text needs a TrueType font: the first of `EXC_PLOT_FONT` and Debian's `fonts-dejavu-core`
//! (`/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf`) that exists is registered. Without one
//! the plots are drawn without labels and the run says so.

use crate::scenario::Scenario;
use crate::status::{StatusSummary, TrackSample};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

const W: u32 = 1000;
const H: u32 = 700;

/// Whether a font was registered (once per process).
fn font_ok() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let candidates = [
            std::env::var("EXC_PLOT_FONT").unwrap_or_default(),
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf".to_string(),
        ];
        for c in candidates.iter().filter(|c| !c.is_empty()) {
            if let Ok(bytes) = std::fs::read(c) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        log::warn!("no TrueType font found (set EXC_PLOT_FONT or install fonts-dejavu-core): plots have no labels");
        false
    })
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

fn caption(ok: bool, s: &str) -> String {
    if ok {
        s.to_string()
    } else {
        String::new()
    }
}

/// Histogram of scan-to-brake latencies, ms, with the target.
pub fn latency_histogram(path: &Path, samples_ms: &[f64], target_ms: f64) -> DrawResult {
    let ok = font_ok();
    let root = BitMapBackend::new(path, (W, H)).into_drawing_area();
    root.fill(&WHITE)?;
    let max = samples_ms.iter().copied().fold(target_ms, f64::max) * 1.1;
    let bins = 60usize;
    let bw = max / bins as f64;
    let mut counts = vec![0u32; bins];
    for s in samples_ms {
        let k = ((s / bw) as usize).min(bins - 1);
        counts[k] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            caption(ok, "scan-to-brake latency (worst placement in the window)"),
            ("sans-serif", 24),
        )
        .margin(20)
        .x_label_area_size(if ok { 45 } else { 5 })
        .y_label_area_size(if ok { 60 } else { 5 })
        .build_cartesian_2d(0f64..max, 0u32..top + top / 10 + 1)?;
    let mut mesh = chart.configure_mesh();
    if ok {
        mesh.x_desc("ms").y_desc("chains");
    } else {
        mesh.disable_x_mesh()
            .disable_y_mesh()
            .x_labels(0)
            .y_labels(0);
    }
    mesh.draw()?;
    chart.draw_series(counts.iter().enumerate().map(|(k, c)| {
        let x0 = k as f64 * bw;
        Rectangle::new([(x0, 0), (x0 + bw * 0.9, *c)], BLUE.filled())
    }))?;
    chart.draw_series(LineSeries::new(
        [(target_ms, 0), (target_ms, top)],
        RED.stroke_width(2),
    ))?;
    root.present()?;
    Ok(())
}

/// TTC, warning index and level over time for the tracks that were rated (up to six).
pub fn tracks_over_time(
    path: &Path,
    tracks: &[TrackSample],
    levels: &[(f64, u8, u8)],
) -> DrawResult {
    let ok = font_ok();
    let root = BitMapBackend::new(path, (W, H + 200)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((3, 1));
    let t_max = tracks
        .iter()
        .map(|t| t.t_s)
        .chain(levels.iter().map(|l| l.0))
        .fold(1.0f64, f64::max);
    let mut ids: Vec<u32> = Vec::new();
    for t in tracks.iter().filter(|t| t.rating == 0) {
        if !ids.contains(&t.id) && ids.len() < 6 {
            ids.push(t.id);
        }
    }
    let clamp = |v: f32| {
        if v.is_finite() {
            f64::from(v).min(10.0)
        } else {
            10.0
        }
    };
    for (k, (title, pick)) in [
        ("TTC now per track, s (10 = not closing)", 0usize),
        ("warning index per track (10 = not closing)", 1usize),
    ]
    .into_iter()
    .enumerate()
    {
        let mut chart = ChartBuilder::on(&panels[k])
            .caption(caption(ok, title), ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(if ok { 30 } else { 5 })
            .y_label_area_size(if ok { 40 } else { 5 })
            .build_cartesian_2d(0f64..t_max, 0f64..10.5)?;
        chart.configure_mesh().draw()?;
        for (n, id) in ids.iter().enumerate() {
            let color = Palette99::pick(n).to_rgba();
            let pts = tracks.iter().filter(|t| t.id == *id).map(|t| {
                let v = if pick == 0 { t.ttc_s } else { t.warning_index };
                (t.t_s, clamp(v))
            });
            let s = chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?;
            if ok {
                s.label(format!("T{id}"))
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 15, y)], color));
            }
        }
        if ok && !ids.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
    }
    let mut chart = ChartBuilder::on(&panels[2])
        .caption(
            caption(
                ok,
                "level: overall (black), predicted (red); 0 SAFE, 1 WARNING, 2 EMERGENCY",
            ),
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(if ok { 30 } else { 5 })
        .y_label_area_size(if ok { 40 } else { 5 })
        .build_cartesian_2d(0f64..t_max, -0.2f64..2.4)?;
    chart.configure_mesh().draw()?;
    chart.draw_series(LineSeries::new(
        levels.iter().map(|l| (l.0, f64::from(l.1))),
        BLACK.stroke_width(2),
    ))?;
    chart.draw_series(LineSeries::new(
        levels.iter().map(|l| (l.0, f64::from(l.2) + 0.05)),
        RED.stroke_width(1),
    ))?;
    root.present()?;
    Ok(())
}

/// Working areas (max, and the largest predicted reach seen) and the tracks from above, with the
/// actors' true paths.
pub fn top_view(path: &Path, st: &StatusSummary, sc: &Scenario) -> DrawResult {
    let ok = font_ok();
    let root = BitMapBackend::new(path, (H + 100, H + 100)).into_drawing_area();
    root.fill(&WHITE)?;
    let r = 12.0f64;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            caption(
                ok,
                "from above: working areas (max blue, predicted green), tracks, true paths (grey)",
            ),
            ("sans-serif", 18),
        )
        .margin(15)
        .x_label_area_size(if ok { 30 } else { 5 })
        .y_label_area_size(if ok { 40 } else { 5 })
        .build_cartesian_2d(-r..r, -r..r)?;
    chart.configure_mesh().draw()?;
    let circle = |rad: f64| {
        (0..=72).map(move |k| {
            let a = f64::from(k) * std::f64::consts::TAU / 72.0;
            (rad * a.cos(), rad * a.sin())
        })
    };
    let max_reach = st.areas.first().map_or(0.0, |a| f64::from(a[1]));
    let pred = st.areas.iter().map(|a| f64::from(a[3])).fold(0.0, f64::max);
    chart.draw_series(LineSeries::new(circle(max_reach), BLUE.stroke_width(2)))?;
    chart.draw_series(LineSeries::new(circle(pred), GREEN.stroke_width(2)))?;
    for a in &sc.actor {
        let pts: Vec<(f64, f64)> = a
            .path
            .iter()
            .map(|w| (f64::from(w[1]), f64::from(w[2])))
            .collect();
        chart.draw_series(LineSeries::new(
            pts,
            RGBColor(160, 160, 160).stroke_width(3),
        ))?;
    }
    let mut ids: Vec<u32> = st.tracks.iter().map(|t| t.id).collect();
    ids.sort_unstable();
    ids.dedup();
    for (n, id) in ids.iter().enumerate() {
        let color = Palette99::pick(n).to_rgba();
        chart.draw_series(
            st.tracks
                .iter()
                .filter(|t| t.id == *id)
                .step_by(5)
                .map(|t| Circle::new((f64::from(t.x_m), f64::from(t.y_m)), 2, color.filled())),
        )?;
    }
    root.present()?;
    Ok(())
}

/// Ground-truth volume cut per dig, m³.
pub fn volume_per_dig(path: &Path, cut_m3: &[f64]) -> DrawResult {
    let ok = font_ok();
    let root = BitMapBackend::new(path, (W, H)).into_drawing_area();
    root.fill(&WHITE)?;
    let top = cut_m3.iter().copied().fold(0.01, f64::max) * 1.2;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            caption(ok, "ground truth: volume removed per dig, m³"),
            ("sans-serif", 24),
        )
        .margin(20)
        .x_label_area_size(if ok { 40 } else { 5 })
        .y_label_area_size(if ok { 70 } else { 5 })
        .build_cartesian_2d(0f64..cut_m3.len().max(1) as f64, 0f64..top)?;
    chart.configure_mesh().x_desc("dig").draw()?;
    chart.draw_series(cut_m3.iter().enumerate().map(|(k, v)| {
        Rectangle::new(
            [(k as f64 + 0.15, 0.0), (k as f64 + 0.85, *v)],
            BLUE.filled(),
        )
    }))?;
    root.present()?;
    Ok(())
}

/// The coverage grid from above: each position a dot, green where a confirmed track was on the
/// test body, red where not; the rings, the machine's upper structure, and the scenario's piles
/// and pits as circles.
pub fn coverage(
    path: &Path,
    rows: &[crate::coverage::PositionResult],
    sc: &Scenario,
) -> DrawResult {
    let ok = font_ok();
    let root = BitMapBackend::new(path, (H + 100, H + 100)).into_drawing_area();
    root.fill(&WHITE)?;
    let r = rows.iter().map(|p| f64::from(p.ring_m)).fold(2.0, f64::max) + 1.0;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            caption(
                ok,
                "detection coverage from above: detected (green), not detected (red)",
            ),
            ("sans-serif", 18),
        )
        .margin(15)
        .x_label_area_size(if ok { 30 } else { 5 })
        .y_label_area_size(if ok { 40 } else { 5 })
        .build_cartesian_2d(-r..r, -r..r)?;
    chart.configure_mesh().draw()?;
    let circle = |cx: f64, cy: f64, rad: f64| {
        (0..=72).map(move |k| {
            let a = f64::from(k) * std::f64::consts::TAU / 72.0;
            (cx + rad * a.cos(), cy + rad * a.sin())
        })
    };
    let mut rings: Vec<f32> = rows.iter().map(|p| p.ring_m).collect();
    rings.sort_by(f32::total_cmp);
    rings.dedup();
    for ring in rings {
        chart.draw_series(LineSeries::new(
            circle(0.0, 0.0, f64::from(ring)),
            RGBColor(200, 200, 200).stroke_width(1),
        ))?;
    }
    chart.draw_series(LineSeries::new(
        circle(0.0, 0.0, 0.8),
        BLACK.stroke_width(2),
    ))?;
    for f in &sc.ground.feature {
        chart.draw_series(LineSeries::new(
            circle(
                f64::from(f.center_m[0]),
                f64::from(f.center_m[1]),
                f64::from(f.radius_m),
            ),
            RGBColor(139, 90, 43).stroke_width(2),
        ))?;
    }
    chart.draw_series(rows.iter().map(|p| {
        let c = if p.detected { GREEN } else { RED };
        Circle::new((f64::from(p.x_m), f64::from(p.y_m)), 5, c.filled())
    }))?;
    root.present()?;
    Ok(())
}
