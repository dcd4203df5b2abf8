//! The ablation's figures as PNG: IoU and clusters against a swept key (the paper's
//! Fig. 6), each scene's IoU after each stage, the accuracy matrices as heat maps, the
//! reliability diagram of each variant's prediction, and a grid of overlays. Text uses the Ubuntu font shipped in `epaint_default_fonts`, so
//! no system font is needed.

use std::path::Path;
use std::sync::Once;

use image::{RgbImage, imageops};
use imost_core::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::FinishedRun;
use super::summary::{Summary, SummaryRow};

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

const FONT: &str = "sans-serif";

/// Makes the shipped font the plots' `sans-serif` (once; every plot calls it).
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a font shipped with the crate; failing to parse them is a bug
        // in that crate, and text would then be missing, not the plots.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT);
    });
}

/// Draws onto a white `width`×`height` canvas and saves it as PNG at `path`.
fn draw(path: &Path, width: u32, height: u32, paint: impl FnOnce(&Area) -> DrawResult) -> Result<()> {
    register_font();
    let mut buffer = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (width, height)).into_drawing_area();
        paint(&root).map_err(|e| Error::InvalidInput(format!("cannot draw {}: {e}", path.display())))?;
        root.present().map_err(|e| Error::InvalidInput(format!("cannot draw {}: {e}", path.display())))?;
    }
    save(path, RgbImage::from_raw(width, height, buffer))
}

fn save(path: &Path, image: Option<RgbImage>) -> Result<()> {
    let image = image.ok_or_else(|| Error::InvalidInput(format!("{}: canvas of the wrong size", path.display())))?;
    image.save(path).map_err(|e| Error::parse(path, None, None, format!("cannot write the plot: {e}")))
}

fn palette(i: usize) -> RGBColor {
    const COLOURS: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    COLOURS[i % COLOURS.len()]
}

/// Every figure, into `out/plots/`, `out/overlays.png` (test frames), `out/probes.png`
/// (probe frames) and `out/look-at.png` (the pictures looked at).
pub fn write_all(out: &Path, summary: &Summary, runs: &[FinishedRun]) -> Result<()> {
    let plots = out.join("plots");
    std::fs::create_dir_all(&plots).map_err(|e| Error::io(&plots, e))?;
    let mut keys: Vec<&String> = summary.rows.iter().filter_map(|r| r.sweep.as_ref().map(|(k, _)| k)).collect();
    keys.dedup();
    for key in keys {
        sweep_plot(&plots.join(format!("sweep-{}.png", super::file_part(key))), summary, key)?;
    }
    let base: Vec<&SummaryRow> =
        summary.rows.iter().filter(|r| r.point == "base" && !r.iou_matrix.is_empty()).collect();
    if !base.is_empty() {
        over_time_plot(&plots.join("iou-over-time.png"), &base)?;
        for row in &base {
            matrix_plot(&plots.join(format!("matrix-{}.png", super::file_part(&row.variant))), row)?;
        }
    }
    reliability_plot(&plots.join("reliability.png"), runs)?;
    let test = Tiles {
        folder: "overlays",
        probes: false,
        caption: "image | ground truth | prediction | confidence, per scene",
    };
    overlay_grid(&out.join("overlays.png"), summary, runs, &test)?;
    let probes = Tiles {
        probes: true,
        caption: "never seen: image | ground truth | prediction | confidence, per scene",
        ..test
    };
    overlay_grid(&out.join("probes.png"), summary, runs, &probes)?;
    let look_at = Tiles { folder: "look-at", probes: false, caption: "image | prediction | confidence, per picture" };
    overlay_grid(&out.join("look-at.png"), summary, runs, &look_at)
}

/// Which overlays of a run a grid shows: those in `folder`, probe frames' (`probe_`) or
/// the others.
#[derive(Clone, Copy)]
struct Tiles {
    folder: &'static str,
    probes: bool,
    caption: &'static str,
}

/// One reliability bin pooled over runs: Σ pixels, Σ score, Σ traversable.
type BinSums = (u64, f64, f64);

/// Share of traversable pixels against the mean predicted score, per score bin, pooled
/// over each variant's base runs (every seed and walk): on the diagonal, a score of 0.7
/// means traversable 70 % of the time. Runs written before the metrics had bins add nothing.
fn reliability_plot(path: &Path, runs: &[FinishedRun]) -> Result<()> {
    let mut variants: Vec<(&str, Vec<BinSums>)> = Vec::new();
    for run in runs.iter().filter(|r| r.plan.point == "base") {
        let bins = &run.report.overall.reliability;
        if bins.is_empty() {
            continue;
        }
        let at = match variants.iter().position(|(v, _)| *v == run.plan.variant) {
            Some(at) => at,
            None => {
                variants.push((&run.plan.variant, vec![(0, 0.0, 0.0); bins.len()]));
                variants.len() - 1
            }
        };
        for (sum, bin) in variants[at].1.iter_mut().zip(bins) {
            let n = bin.pixels as f64;
            sum.0 += bin.pixels;
            sum.1 += bin.mean_score.unwrap_or(0.0) * n;
            sum.2 += bin.traversable_share.unwrap_or(0.0) * n;
        }
    }
    if variants.is_empty() {
        return Ok(());
    }
    draw(path, 560, 520, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption("reliability of the prediction (test pixels)", (FONT, 18))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(48)
            .build_cartesian_2d(0.0f64..1.0, 0.0f64..1.0)?;
        chart
            .configure_mesh()
            .x_desc("predicted traversability (bin mean)")
            .y_desc("share traversable")
            .label_style((FONT, 13))
            .draw()?;
        chart.draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], BLACK.mix(0.4).stroke_width(1)))?;
        for (i, (variant, sums)) in variants.iter().enumerate() {
            let colour = palette(i);
            let points: Vec<(f64, f64)> =
                sums.iter().filter(|s| s.0 > 0).map(|s| (s.1 / s.0 as f64, s.2 / s.0 as f64)).collect();
            chart
                .draw_series(LineSeries::new(points.iter().copied(), colour.stroke_width(2)))?
                .label(*variant)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 13))
            .draw()?;
        Ok(())
    })
}

/// IoU (mean ± std over seeds) and the number of clusters against the swept value.
fn sweep_plot(path: &Path, summary: &Summary, key: &str) -> Result<()> {
    let mut variants: Vec<&str> = Vec::new();
    for row in &summary.rows {
        if row.sweep.as_ref().is_some_and(|(k, _)| k == key) && !variants.contains(&row.variant.as_str()) {
            variants.push(&row.variant);
        }
    }
    let series = |variant: &str, metric: &str| -> Vec<(f64, f64, f64)> {
        let mut points: Vec<(f64, f64, f64)> = summary
            .rows
            .iter()
            .filter(|r| r.variant == variant)
            .filter_map(|r| {
                let (k, x) = r.sweep.as_ref()?;
                let m = r.metric(metric)?;
                (k == key).then_some((*x, m.mean, m.std))
            })
            .collect();
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        points
    };
    let xs: Vec<f64> = variants.iter().flat_map(|v| series(v, "iou")).map(|p| p.0).collect();
    let (x_min, x_max) = xs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    if !x_min.is_finite() {
        return Ok(());
    }
    let pad = ((x_max - x_min) * 0.05).max(1e-3);
    let max_clusters = variants.iter().flat_map(|v| series(v, "clusters")).map(|p| p.1 + p.2).fold(1.0f64, f64::max);
    draw(path, 1000, 420, |root| {
        let panels = root.split_evenly((1, 2));
        for (panel, (metric, y_max, y_desc)) in
            panels.iter().zip([("iou", 1.0, "IoU (test frames)"), ("clusters", max_clusters * 1.1, "memory clusters")])
        {
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{y_desc} vs {key}"), (FONT, 18))
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(48)
                .build_cartesian_2d((x_min - pad)..(x_max + pad), 0.0..y_max)?;
            chart.configure_mesh().x_desc(key).y_desc(y_desc).label_style((FONT, 13)).draw()?;
            for (i, variant) in variants.iter().enumerate() {
                let colour = palette(i);
                let points = series(variant, metric);
                chart
                    .draw_series(LineSeries::new(points.iter().map(|p| (p.0, p.1)), colour.stroke_width(2)))?
                    .label(*variant)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
                chart.draw_series(
                    points.iter().map(|p| ErrorBar::new_vertical(p.0, p.1 - p.2, p.1, p.1 + p.2, colour.filled(), 8)),
                )?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font((FONT, 13))
                .draw()?;
        }
        Ok(())
    })
}

/// Each scene's IoU after each stage, one panel per variant.
fn over_time_plot(path: &Path, rows: &[&SummaryRow]) -> Result<()> {
    let width = 420 * rows.len().min(4) as u32;
    let lines = rows.len().div_ceil(4) as u32;
    draw(path, width, 380 * lines, |root| {
        let panels = root.split_evenly((lines as usize, rows.len().min(4)));
        for (panel, row) in panels.iter().zip(rows) {
            let stages = row.stages.len();
            let mut chart = ChartBuilder::on(panel)
                .caption(&row.variant, (FONT, 18))
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(44)
                .build_cartesian_2d(-0.2f64..(stages as f64 - 0.8), 0.0f64..1.0)?;
            let stage_names = row.stages.clone();
            chart
                .configure_mesh()
                .x_labels(stages)
                .x_label_formatter(&|x| {
                    let i = x.round();
                    if (x - i).abs() < 1e-6 && i >= 0.0 {
                        stage_names.get(i as usize).cloned().unwrap_or_default()
                    } else {
                        String::new()
                    }
                })
                .x_desc("after the stage of")
                .y_desc("IoU")
                .label_style((FONT, 12))
                .draw()?;
            for (i, scene) in row.scenes.iter().enumerate() {
                let colour = palette(i);
                let points: Vec<(f64, f64)> = row
                    .iou_matrix
                    .iter()
                    .enumerate()
                    .filter_map(|(j, cells)| Some((j as f64, cells.get(i).copied().flatten()?)))
                    .collect();
                chart
                    .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
                    .label(scene.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
                chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font((FONT, 12))
                .draw()?;
        }
        Ok(())
    })
}

/// The mean IoU accuracy matrix as a heat map with its values.
fn matrix_plot(path: &Path, row: &SummaryRow) -> Result<()> {
    let (rows, cols) = (row.stages.len(), row.scenes.len());
    let cell = 90u32;
    let (left, top) = (130u32, 60u32);
    let (width, height) = (left + cell * cols as u32 + 20, top + cell * rows as u32 + 50);
    draw(path, width, height, |root| {
        let title = format!("{}: IoU after stage (rows) on scene (columns)", row.variant);
        root.draw(&Text::new(title, (10, 10), (FONT, 18).into_font()))?;
        for (i, scene) in row.scenes.iter().enumerate() {
            let x = (left + cell * i as u32 + 6) as i32;
            root.draw(&Text::new(scene.clone(), (x, (top - 22) as i32), (FONT, 14).into_font()))?;
        }
        for (j, stage) in row.stages.iter().enumerate() {
            let y = (top + cell * j as u32 + cell / 2 - 8) as i32;
            root.draw(&Text::new(format!("after {stage}"), (6, y), (FONT, 14).into_font()))?;
            for i in 0..cols {
                let value = row.iou_matrix.get(j).and_then(|r| r.get(i)).copied().flatten();
                let (x0, y0) = ((left + cell * i as u32) as i32, (top + cell * j as u32) as i32);
                let colour = value.map_or(RGBColor(220, 220, 220), heat);
                root.draw(&Rectangle::new([(x0, y0), (x0 + cell as i32 - 2, y0 + cell as i32 - 2)], colour.filled()))?;
                let text = value.map_or("–".to_owned(), |v| format!("{v:.2}"));
                root.draw(&Text::new(text, (x0 + 26, y0 + cell as i32 / 2 - 9), (FONT, 17).into_font()))?;
            }
        }
        Ok(())
    })
}

/// A light colour ramp from red (0) through yellow to green (1), readable under black text.
fn heat(value: f64) -> RGBColor {
    let v = value.clamp(0.0, 1.0);
    let (r, g) = if v < 0.5 { (1.0, 2.0 * v) } else { (2.0 * (1.0 - v), 1.0) };
    let light = |c: f64| (155.0 + 100.0 * c) as u8;
    RGBColor(light(r), light(g), 150)
}

/// One row per variant (first seed, base point): the first overlay of each scene (each
/// picture, for `look-at`), at half size, labelled with the variant.
fn overlay_grid(path: &Path, summary: &Summary, runs: &[FinishedRun], which: &Tiles) -> Result<()> {
    let seed = summary.seeds.first().copied();
    let mut rows: Vec<(String, Vec<RgbImage>)> = Vec::new();
    for run in runs.iter().filter(|r| r.plan.point == "base" && Some(r.plan.seed) == seed) {
        let dir = run.plan.dir.join(which.folder);
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut files: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        files.sort();
        // One per scene: overlay names are `<scene>_<frame>.png` (`probe_<scene>_<frame>.png`).
        let mut seen: Vec<String> = Vec::new();
        let mut tiles = Vec::new();
        for file in files {
            let name = file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            if name.starts_with("probe_") != which.probes {
                continue;
            }
            let scene = match which.folder {
                "look-at" => name.clone(),
                _ => name.rsplit_once('_').map_or(name.clone(), |(s, _)| s.to_owned()),
            };
            if seen.contains(&scene) {
                continue;
            }
            seen.push(scene);
            let tile = image::open(&file)
                .map_err(|e| Error::parse(&file, None, None, format!("cannot read the overlay: {e}")))?
                .to_rgb8();
            tiles.push(imageops::resize(&tile, tile.width() / 2, tile.height() / 2, imageops::FilterType::Triangle));
        }
        if !tiles.is_empty() {
            rows.push((run.plan.variant.clone(), tiles));
        }
    }
    if rows.is_empty() {
        return Ok(());
    }
    let label_height = 24u32;
    let width = rows.iter().map(|(_, t)| t.iter().map(RgbImage::width).sum::<u32>()).max().unwrap_or(1);
    let row_height = rows.iter().flat_map(|(_, t)| t.iter().map(RgbImage::height)).max().unwrap_or(1) + label_height;
    let height = row_height * rows.len() as u32;
    let mut grid = RgbImage::from_pixel(width, height, image::Rgb([255, 255, 255]));
    for (r, (_, tiles)) in rows.iter().enumerate() {
        let mut x = 0;
        for tile in tiles {
            imageops::overlay(&mut grid, tile, i64::from(x), i64::from(r as u32 * row_height + label_height));
            x += tile.width();
        }
    }
    register_font();
    let mut buffer = grid.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (width, height)).into_drawing_area();
        let label = |root: &Area| -> DrawResult {
            for (r, (variant, _)) in rows.iter().enumerate() {
                let text = format!("{variant}: {}", which.caption);
                root.draw(&Text::new(text, (6, (r as u32 * row_height + 4) as i32), (FONT, 16).into_font()))?;
            }
            Ok(())
        };
        label(&root).map_err(|e| Error::InvalidInput(format!("cannot draw {}: {e}", path.display())))?;
        root.present().map_err(|e| Error::InvalidInput(format!("cannot draw {}: {e}", path.display())))?;
    }
    save(path, RgbImage::from_raw(width, height, buffer))
}
