//! The compliance region plot of `report.md` ([`apm_sim::compliance::region`]'s
//! boundaries, drawn).

use super::plot::{self, PlotError};
use apm_plant::PlantConfig;
use apm_sim::compliance::certify::{K_C_MAX_N_PER_M, K_C_MIN_N_PER_M};
use apm_sim::compliance::region::*;
use apm_sim::compliance::ComplianceError;
use std::path::Path;

/// Why the region plot failed.
#[derive(Debug, thiserror::Error)]
pub enum RegionError {
    /// The model.
    #[error("{0}")]
    Model(#[from] ComplianceError),
    /// The plot.
    #[error("{0}")]
    Plot(#[from] PlotError),
}

/// Writes the region plot to `path` (log10 K_v against log10 k_c; the
/// paper's configurations, `K_v` 5 and 25 on the 1000 N/m wall, marked by
/// short bars) and returns the boundaries.
pub fn plot_region(path: &Path, plant: &PlantConfig<f64>) -> Result<Vec<Boundaries>, RegionError> {
    let arms = [boundaries(true, plant)?, boundaries(false, plant)?];
    let lg = f64::log10;
    let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for b in &arms {
        let touch: Vec<(f64, f64)> = KV_GRID
            .iter()
            .zip(&b.touch_holds_up_to)
            .filter_map(|(k, h)| h.map(|h| (lg(*k), lg(h))))
            .collect();
        series.push((format!("touch keeps contact below, {} arm", b.arm), touch));
        // The linear boundaries: the ends of the stable intervals inside
        // the range (none where the loop is stable throughout).
        let edges: Vec<(f64, f64)> = KV_GRID
            .iter()
            .zip(&b.stable)
            .flat_map(|(k, iv)| {
                iv.iter()
                    .flat_map(|[a, c]| [*a, *c])
                    .filter(|e| *e > K_C_MIN_N_PER_M && *e < K_C_MAX_N_PER_M)
                    .map(move |e| (lg(*k), lg(e)))
            })
            .collect();
        if !edges.is_empty() {
            series.push((format!("linear stability boundary, {} arm", b.arm), edges));
        }
    }
    for (name, k_v) in [
        ("paper-soft (K_v 5, 1000 N/m)", 5.0),
        ("paper-compliant (K_v 25, 1000 N/m)", 25.0),
    ] {
        let (x, y, d) = (lg(k_v), 3.0, 0.05);
        series.push((name.to_string(), vec![(x - d, y), (x, y), (x + d, y)]));
    }
    let refs: Vec<(&str, &[(f64, f64)])> = series
        .iter()
        .map(|(n, p)| (n.as_str(), p.as_slice()))
        .collect();
    let everywhere = arms.iter().all(stable_throughout);
    let title = if everywhere {
        "shared compliance in (K_v, k_c): linear loop stable on the whole grid (both arms)"
    } else {
        "shared compliance in (K_v, k_c): linear stability and touch boundaries"
    };
    plot::line_chart(path, title, "log10 K_v [N/m]", "log10 k_c [N/m]", &refs)?;
    Ok(arms.into())
}
