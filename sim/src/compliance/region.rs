//! The stable region of the shared compliance in `(K_v, k_c)`, for the
//! stiff and the compliant arm, and its plot in the report.
//!
//! For each `K_v` of a log grid (paper-compliant's law otherwise) and each
//! arm, two boundaries over `k_c` in [10, 1e6] N/m:
//!
//! - the linear certificate's: the stable intervals of
//!   [`super::certify::stable_range`];
//! - the touch's: the largest `k_c` at which the linear response to the
//!   `wall` scenario's touch keeps pushing
//!   ([`super::certify::touch_response`]), found by bisection (the push's
//!   minimum falls with `k_c` on this grid).

use super::certify::{K_C_MAX_N_PER_M, K_C_MIN_N_PER_M};
use super::{certify_config, wall_touch, ArmAlongNormal, ComplianceError};
use apm_core::paper::PaperConfig;
use apm_plant::PlantConfig;

/// `K_v` grid of the plot, N/m.
pub const KV_GRID: [f64; 13] = [
    1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 25.0, 40.0, 60.0, 100.0, 200.0, 300.0,
];

/// One arm's boundaries along [`KV_GRID`].
#[derive(Clone, Debug, PartialEq)]
pub struct Boundaries {
    /// `"stiff"` or `"compliant"`.
    pub arm: &'static str,
    /// Per `K_v`: the stable intervals of k_c.
    pub stable: Vec<Vec<[f64; 2]>>,
    /// Per `K_v`: the largest k_c at which the touch keeps contact (None:
    /// not even at 10 N/m).
    pub touch_holds_up_to: Vec<Option<f64>>,
}

fn touch_holds(
    config: &PaperConfig<f64>,
    plant: &PlantConfig<f64>,
    k_c: f64,
) -> Result<bool, ComplianceError> {
    let geometry = config
        .manipulator
        .geometry
        .build()
        .map_err(|e| ComplianceError::Arm(format!("{e:?}")))?;
    let arm = ArmAlongNormal::new(&geometry, &config.manipulator.default_pose, plant)?;
    let cap = config.manipulator.torque_cap_nm[0];
    Ok(wall_touch(config, plant, &arm, cap, k_c)?
        .opens_at_s
        .is_none())
}

/// The boundaries for paper-compliant's law with the stiff or compliant
/// caps.
pub fn boundaries(
    stiff_arm: bool,
    plant: &PlantConfig<f64>,
) -> Result<Boundaries, ComplianceError> {
    let mut out = Boundaries {
        arm: if stiff_arm { "stiff" } else { "compliant" },
        stable: Vec::new(),
        touch_holds_up_to: Vec::new(),
    };
    for k_v in KV_GRID {
        let mut c = PaperConfig::<f64>::compliant().with_stiff_arm(stiff_arm);
        c.translational_admittance.params.stiffness = [k_v; 3];
        out.stable
            .push(certify_config("grid", &c, plant, 1000.0)?.stable_contact_stiffness_n_per_m);
        let (lo, hi) = (K_C_MIN_N_PER_M.ln(), K_C_MAX_N_PER_M.ln());
        let holds = if !touch_holds(&c, plant, lo.exp())? {
            None
        } else if touch_holds(&c, plant, hi.exp())? {
            Some(K_C_MAX_N_PER_M)
        } else {
            let (mut a, mut b) = (lo, hi);
            for _ in 0..30 {
                let m = 0.5 * (a + b);
                if touch_holds(&c, plant, m.exp())? {
                    a = m;
                } else {
                    b = m;
                }
            }
            Some(a.exp())
        };
        out.touch_holds_up_to.push(holds);
    }
    Ok(out)
}

/// Whether every `K_v` of `b` is stable over the whole k_c range.
pub fn stable_throughout(b: &Boundaries) -> bool {
    b.stable
        .iter()
        .all(|iv| iv.as_slice() == [[K_C_MIN_N_PER_M, K_C_MAX_N_PER_M]])
}
