//! Static plots for reports: the object-recovery curve of a comparison, as PNG.
//!
//! Drawn with plotters' bitmap backend; the text uses a font compiled into the binary (egui's Ubuntu
//! Light, from `epaint_default_fonts`), so plotting works on machines without system fonts.

use std::path::Path;
use std::sync::Once;

use crate::error::Result;
use obm_models::OnFile;
use obm_models::report::MethodResult;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

/// Objects per point below which a point of the curve is too noisy to draw.
const MIN_OBJECTS: usize = 30;

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is valid TrueType shipped by the crate; registration only fails on invalid data.
        let _ = register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT);
    });
}

/// The share of objects recovered (right table) against steps since each was last seen, one line per
/// method, written to `path` (PNG, 900 x 560).
pub fn recovery_plot(path: &Path, title: &str, methods: &[MethodResult]) -> Result<()> {
    register_fonts();
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).on_file("draw", path)?;
    let longest = methods
        .iter()
        .flat_map(|m| m.recovery.iter().filter(|p| p.objects >= MIN_OBJECTS).map(|p| p.steps_since_seen))
        .max()
        .unwrap_or(1)
        .max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(0..longest, 0.0..1.0)
        .on_file("draw", path)?;
    chart
        .configure_mesh()
        .x_desc("steps since the object was last seen")
        .y_desc("objects on the right table")
        .label_style(("sans-serif", 15))
        .draw()
        .on_file("draw", path)?;
    for (i, m) in methods.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let points: Vec<(usize, f64)> = m
            .recovery
            .iter()
            .filter(|p| p.objects >= MIN_OBJECTS)
            .map(|p| (p.steps_since_seen, p.table_accuracy))
            .collect();
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(2)))
            .on_file("draw", path)?
            .label(m.method.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .on_file("draw", path)?;
    root.present().on_file("write", path)?;
    Ok(())
}
