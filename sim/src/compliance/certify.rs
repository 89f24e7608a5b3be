//! The stability certificate: the eigenvalues of the sampled loop of
//! [`super::model`] (by faer), and the range of contact stiffness over
//! which it stays stable.

use super::model::{LoopModel, SampledLoop};
use super::ComplianceError;
use faer::linalg::solvers::Eigen;
use faer::Mat;

/// Lowest contact stiffness the range search covers, N/m.
pub const K_C_MIN_N_PER_M: f64 = 10.0;
/// Highest contact stiffness the range search covers, N/m.
pub const K_C_MAX_N_PER_M: f64 = 1e6;
/// Grid points (log-spaced) the range search brackets boundaries on.
pub const K_C_GRID: usize = 81;
/// Bisection steps per boundary (on log k_c: a relative width of
/// `(1e5)^(1/80) ^ 2^-40`, far below any figure printed).
pub const BISECTION_STEPS: usize = 40;

/// One eigenvalue `μ` of the sampled loop and what it means in continuous
/// time, `s = ln(μ) / h`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Mode {
    /// `Re μ`.
    pub re: f64,
    /// `Im μ`.
    pub im: f64,
    /// `|μ|`; the loop is stable when every mode has `|μ| < 1`.
    pub modulus: f64,
    /// `|Im s| / 2π`, Hz (0 for a real positive μ; the Nyquist frequency
    /// for a real negative one).
    pub frequency_hz: f64,
    /// `−Re s / |s|` (1 for μ = 0).
    pub damping_ratio: f64,
    /// `normal` or `lateral`.
    pub channel: &'static str,
    /// The state with the largest share of the mode's eigenvector.
    pub state: &'static str,
}

impl Mode {
    fn new(re: f64, im: f64, dt_s: f64, channel: &'static str, state: &'static str) -> Self {
        let modulus = re.hypot(im);
        let (frequency_hz, damping_ratio) = if modulus <= f64::MIN_POSITIVE {
            (0.0, 1.0)
        } else {
            let s_re = modulus.ln() / dt_s;
            let s_im = im.atan2(re) / dt_s;
            let s_abs = s_re.hypot(s_im);
            (
                s_im.abs() / std::f64::consts::TAU,
                if s_abs > 0.0 { -s_re / s_abs } else { 0.0 },
            )
        };
        Self {
            re,
            im,
            modulus,
            frequency_hz,
            damping_ratio,
            channel,
            state,
        }
    }
}

/// The eigenvalues of the whole loop (both channels).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Spectrum {
    /// Every mode, largest modulus first.
    pub modes: Vec<Mode>,
}

impl Spectrum {
    /// The largest `|μ|`.
    pub fn spectral_radius(&self) -> f64 {
        self.modes.first().map_or(0.0, |m| m.modulus)
    }
    /// Every `|μ| < 1`.
    pub fn stable(&self) -> bool {
        self.spectral_radius() < 1.0
    }
    /// The smallest damping ratio over the modes.
    pub fn min_damping_ratio(&self) -> f64 {
        self.modes
            .iter()
            .map(|m| m.damping_ratio)
            .fold(f64::INFINITY, f64::min)
    }
    /// The mode of largest modulus.
    pub fn dominant(&self) -> Option<&Mode> {
        self.modes.first()
    }
}

fn modes_of(
    sampled: &SampledLoop,
    dt_s: f64,
    channel: &'static str,
) -> Result<Vec<Mode>, ComplianceError> {
    let n = sampled.a.nrows();
    if let Some(bad) = sampled.a.iter().find(|v| !v.is_finite()) {
        return Err(ComplianceError::NonFiniteModel { value: *bad });
    }
    let m = Mat::<f64>::from_fn(n, n, |i, j| sampled.a[(i, j)]);
    let eig =
        Eigen::new_from_real(m.as_ref()).map_err(|e| ComplianceError::Eigen(format!("{e:?}")))?;
    let s = eig.S();
    let u = eig.U();
    let values = s.column_vector();
    Ok((0..n)
        .map(|k| {
            let mu = values[k];
            let state = (0..n)
                .map(|i| (i, u[(i, k)].re.hypot(u[(i, k)].im)))
                .fold((0, -1.0), |best, c| if c.1 > best.1 { c } else { best })
                .0;
            Mode::new(mu.re, mu.im, dt_s, channel, sampled.states[state])
        })
        .collect())
}

/// The eigenvalues of `model`'s two channels, by faer.
pub fn spectrum(model: &LoopModel) -> Result<Spectrum, ComplianceError> {
    let mut modes = modes_of(&model.normal(), model.dt_s, "normal")?;
    modes.extend(modes_of(&model.lateral(), model.dt_s, "lateral")?);
    modes.sort_by(|a, b| b.modulus.total_cmp(&a.modulus));
    Ok(Spectrum { modes })
}

/// Stable or not at contact stiffness `k_c` (the rest of `model` kept;
/// the damping scaled to keep the surface's damping ratio, see
/// [`with_contact_stiffness`]).
fn stable_at(model: &LoopModel, k_c: f64) -> Result<bool, ComplianceError> {
    Ok(spectrum(&with_contact_stiffness(model, k_c))?.stable())
}

/// `model` against a surface of stiffness `k_c`: the normal damping keeps
/// the model's damping ratio against the plant's mass
/// (`c_c ∝ √k_c`, as [`apm_plant::contact::Plane::new`] sizes its
/// 60 N·s/m for 1000 N/m), the tangential stick keeps its ratio to k_c.
pub fn with_contact_stiffness(model: &LoopModel, k_c: f64) -> LoopModel {
    let mut m = *model;
    let ratio = k_c / model.contact_stiffness_n_per_m;
    m.contact_stiffness_n_per_m = k_c;
    m.contact_damping_ns_per_m = model.contact_damping_ns_per_m * ratio.sqrt();
    m.tangential_stiffness_n_per_m = model.tangential_stiffness_n_per_m * ratio;
    m.tangential_damping_ns_per_m = model.tangential_damping_ns_per_m * ratio.sqrt();
    m
}

/// The intervals of `[K_C_MIN, K_C_MAX]` N/m on which the loop is stable:
/// stability on a log grid of [`K_C_GRID`] points, each change of it
/// refined by [`BISECTION_STEPS`] bisections on log k_c. An interval that
/// reaches an end of the range is closed there (the search says nothing
/// beyond it).
pub fn stable_range(model: &LoopModel) -> Result<Vec<[f64; 2]>, ComplianceError> {
    let (lo, hi) = (K_C_MIN_N_PER_M.ln(), K_C_MAX_N_PER_M.ln());
    let at = |i: usize| lo + (hi - lo) * i as f64 / (K_C_GRID - 1) as f64;
    let mut flags = Vec::with_capacity(K_C_GRID);
    for i in 0..K_C_GRID {
        flags.push(stable_at(model, at(i).exp())?);
    }
    let boundary = |a: f64, b: f64, stable_at_a: bool| -> Result<f64, ComplianceError> {
        let (mut a, mut b) = (a, b);
        for _ in 0..BISECTION_STEPS {
            let mid = 0.5 * (a + b);
            if stable_at(model, mid.exp())? == stable_at_a {
                a = mid;
            } else {
                b = mid;
            }
        }
        Ok((0.5 * (a + b)).exp())
    };
    let mut out = Vec::new();
    let mut start = flags[0].then_some(K_C_MIN_N_PER_M);
    for i in 1..K_C_GRID {
        if flags[i] != flags[i - 1] {
            let k = boundary(at(i - 1), at(i), flags[i - 1])?;
            match start.take() {
                Some(s) => out.push([s, k]),
                None => start = Some(k),
            }
        }
    }
    if let Some(s) = start {
        out.push([s, K_C_MAX_N_PER_M]);
    }
    Ok(out)
}

/// The `wall` scenario's touch through the linear normal channel: what the
/// unilateral contact, which the linear model treats as bilateral, makes
/// of it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Touch {
    /// The largest push on the wall after the touch, N.
    pub peak_push_n: f64,
    /// The smallest push after the first step, N: negative means the
    /// linear loop would have to *pull* on the wall, so the real contact
    /// opens there and the tip bounces.
    pub min_push_n: f64,
    /// When the push first turns negative, s after the touch (`None`: the
    /// contact holds throughout).
    pub opens_at_s: Option<f64>,
}

/// The linear response to the `wall` scenario's touch: the base reaches
/// the wall at `speed_mps` tracking the setpoint, which goes on at that
/// speed for `travel_m` and then holds; `duration_s` of it. The origin is
/// the touch with zero force, so the push is the linear model's contact
/// force itself.
pub fn touch_response(model: &LoopModel, speed_mps: f64, travel_m: f64, duration_s: f64) -> Touch {
    let sampled = model.normal();
    let h = model.dt_s;
    let nz = sampled.a.nrows();
    let mut z = nalgebra::DVector::zeros(nz);
    let mut lag = 0.0;
    for (i, name) in sampled.states.iter().enumerate() {
        match *name {
            "base vx" | "measured vx" => z[i] = speed_mps,
            "measured x" => {
                lag += 1.0;
                z[i] = -speed_mps * h * lag;
            }
            _ => {}
        }
    }
    let (kp, kd) = (model.kp_n_per_m[0], model.kd_ns_per_m[0]);
    let steps = (duration_s / h).ceil().max(1.0) as usize;
    let (mut peak, mut min, mut opens) = (0.0f64, f64::INFINITY, None);
    for k in 0..steps {
        let t = k as f64 * h;
        let (p_d, v_d) = if speed_mps * t < travel_m {
            (speed_mps * t, speed_mps)
        } else {
            (travel_m, 0.0)
        };
        let w = kp * p_d + kd * v_d;
        z = &sampled.a * &z + &sampled.setpoint_input * w;
        let push = -sampled.contact_force.dot(&z);
        peak = peak.max(push);
        min = min.min(push);
        if push < 0.0 && opens.is_none() {
            opens = Some(t + h);
        }
    }
    Touch {
        peak_push_n: peak,
        min_push_n: min,
        opens_at_s: opens,
    }
}
