//! The closed loop about hover in contact, linearised and sampled at the
//! controller's rate.
//!
//! # What is in it
//!
//! Two decoupled channels (at first order about a hover with the tool tip
//! on the body x axis pushing a wall whose normal is −x, the normal and the
//! lateral motions do not mix):
//!
//! - **normal**: base x, pitch, the contact along x;
//! - **lateral**: base y, roll, yaw, the contact's tangential stick.
//!
//! The vertical channel (z, thrust, the wall's vertical friction) is left
//! out: the wall loads it only through friction, and no compliance law
//! acts on it in the paper's wall experiment.
//!
//! Each channel has a continuous plant part, sampled exactly under a
//! zero-order hold of the controller's output over one step `h`, and a
//! discrete controller part that is already a sampled law.
//!
//! ## Plant (continuous, deviations from the equilibrium)
//!
//! Normal channel, states `x, v, θ, q, η_θ, a_θ, w_θ, [δ], I_F`:
//!
//! ```text
//! ẋ = v
//! m v̇ = λ₀ θ + F_x                      eq. 5, Λ = λ R e3 ≈ (λ₀ θ, ·, λ₀), λ₀ = m g
//! θ̇ = q
//! q̇ = a_θ + d_z F_x / I_yy               eq. 6 with eq. 8's τ_y = d_z F_x
//! ω_sp = k_att (θ_sp − θ)                 inner loop, attitude P
//! η̇_θ = k_i (ω_sp − q)                   rate integral
//! ȧ_θ = (k_p (ω_sp − q) + η_θ − k_d w_θ − a_θ) / τ_r   rate PID through the rotor lag
//! ẇ_θ = ω_c (q̇ − w_θ)                    the rate loop's filtered derivative
//! İ_F = F_x                                the accelerometer's sum over the step
//! ```
//!
//! Contact along x: the tip moves with the base, `p = x + d_z θ` (the pitch
//! term is `ω × d`'s x component). The arm is a spring `k_a` with the
//! servos' back-EMF damper `c_a` in series with the surface `k_c, c_c`; the
//! node between them, the surface's penetration `δ`, is massless:
//!
//! ```text
//! k_a (p − δ) + c_a (ṗ − δ̇) = k_c δ + c_c δ̇     (force balance at the tip)
//! F_x = −(k_c δ + c_c δ̇)                        (the wall pushes the base back)
//! ```
//!
//! so `δ̇ = (k_a (p − δ) + c_a ṗ − k_c δ) / (c_a + c_c)`. A rigid arm drops
//! `δ` and gives `F_x = −(k_c p + c_c ṗ)`; a yielded arm (servo load at its
//! cap, see [`ArmAlongNormal::at_operating_point`](super::ArmAlongNormal::at_operating_point)) has `k_a = 0`.
//!
//! Lateral channel, states `y, v_y, φ, p_φ, η_φ, a_φ, w_φ, ψ, r, η_ψ, a_ψ,
//! w_ψ, I_Fy`, the same inner loop per axis, with roll's sign
//! (`R_x(φ) e3 = (0, −sin φ, cos φ)`, so `m v̇_y = −λ₀ φ + F_y` and the
//! roll setpoint is `φ_sp = −Λ_y / (m g)`) and the torques of eq. 8,
//! `τ = d × (0, F_y, 0) = (−d_z F_y, 0, d_x F_y)`. The tip's lateral
//! displacement is `y + d_x ψ − d_z φ` (`ω × d`'s y component), held by the
//! surface's tangential stick spring `k_t, c_t` (the arm taken rigid
//! sideways): `F_y = −(k_t s + c_t ṡ)`.
//!
//! ## Sensing
//!
//! Motion capture: position, velocity and yaw reach the controller
//! `N = latency / h` steps late (a delay chain of `N` states per signal).
//! The accelerometer: the controller reads the mean specific force over the
//! last step; along the channel's axis, at first order, that is the mean
//! contact force over the step divided by `m` (the thrust's part cancels
//! against `λ R e3` in the estimator, section IV-A-2), so `F̄ = I_F / h`
//! with `I_F` restarted at every sample.
//!
//! ## Controller (discrete, one step `k`)
//!
//! ```text
//! f̃_k = α F̄_k + (1 − α) f̃_{k−1}                               estimator low-pass (IV-A-2)
//! [e, ė]_k = Φ_a [e, ė]_{k−1} + Γ_a f̃_k                          eq. 10, exact ZOH
//! ë_k = (f̃_k − B_v ė_k − K_v e_k) / M_v
//! Λ_x = m ë_k − K_d (v_m − ė_k) − K_p (x_m − e_k)                  eq. 9 on p_r = p_d + e
//! θ_sp = Λ_x / (m g)                                               the decomposition, linearised
//! ```
//!
//! Laterally the same for `y` (with `φ_sp = −Λ_y/(m g)`), and the yaw
//! reference `ψ_sp = ψ_d + e_ψ` from one of:
//!
//! - yaw admittance (eq. 10 on ψ): input `τ̃_z = d_x f̃_y` (eq. 8);
//! - yaw shaping (eq. 12): input the measured yaw `ψ_m`.
//!
//! `Φ_a, Γ_a` are the controller's own ([`SecondOrderParams::discretise`]),
//! so the model samples the filters exactly as they run.

use apm_core::laws::second_order::SecondOrderParams;
use nalgebra::{DMatrix, DVector};
use std::ops::AddAssign;

/// The inner attitude loop of one axis as the plant models it
/// ([`apm_plant::attitude`]), linearised: no clamps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InnerAxis {
    /// Attitude P, 1/s.
    pub attitude_p: f64,
    /// Rate P, 1/s.
    pub rate_p: f64,
    /// Rate I, 1/s².
    pub rate_i: f64,
    /// Rate D, dimensionless.
    pub rate_d: f64,
    /// Inertia about the axis, kg·m².
    pub inertia: f64,
}

/// The yaw law of the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum YawLaw {
    /// ψ_r = ψ_d.
    Off,
    /// Eq. 10 on yaw, driven by the torque estimate (eq. 8).
    Admittance(SecondOrderParams<f64>),
    /// Eq. 12, driven by the measured yaw.
    Shaping(SecondOrderParams<f64>),
}

/// The arm along the contact normal, as a spring-damper from the base to
/// the tip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmSpring {
    /// Tip stiffness along the normal, N/m; `None`: rigid.
    pub stiffness_n_per_m: Option<f64>,
    /// Tip damping along the normal, N·s/m.
    pub damping_ns_per_m: f64,
}

/// Everything the linear model needs. Built from a controller's and the
/// plant's configuration by [`super::certify`]; every field is SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopModel {
    /// Controller step `h`, s.
    pub dt_s: f64,
    /// The controller's mass `m` in eq. 9, kg.
    pub controller_mass_kg: f64,
    /// The plant's mass, kg.
    pub plant_mass_kg: f64,
    /// Gravity, m/s².
    pub gravity_mps2: f64,
    /// `K_p` of eq. 9 on x and y, N/m.
    pub kp_n_per_m: [f64; 2],
    /// `K_d` of eq. 9 on x and y, N·s/m.
    pub kd_ns_per_m: [f64; 2],
    /// The estimator's α per step.
    pub alpha: f64,
    /// Translational admittance on x and y (eq. 10), if on.
    pub translational: Option<[SecondOrderParams<f64>; 2]>,
    /// The yaw law.
    pub yaw: YawLaw,
    /// Inner loop: roll, pitch, yaw.
    pub inner: [InnerAxis; 3],
    /// Rotor lag, s.
    pub rotor_time_constant_s: f64,
    /// Cut-off of the rate loop's derivative filter, Hz.
    pub derivative_cutoff_hz: f64,
    /// Motion-capture latency in controller steps.
    pub latency_steps: usize,
    /// Tool tip relative to the CoM, body frame, m (`d` of eq. 8).
    pub lever_body_m: [f64; 3],
    /// The arm along the normal.
    pub arm: ArmSpring,
    /// Surface normal stiffness `k_c`, N/m.
    pub contact_stiffness_n_per_m: f64,
    /// Surface normal damping `c_c`, N·s/m.
    pub contact_damping_ns_per_m: f64,
    /// Tangential stick stiffness `k_t`, N/m.
    pub tangential_stiffness_n_per_m: f64,
    /// Tangential damping `c_t`, N·s/m.
    pub tangential_damping_ns_per_m: f64,
}

/// The sampled closed loop of one channel: `z_{k+1} = A z_k`.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledLoop {
    /// The transition matrix.
    pub a: DMatrix<f64>,
    /// A name per state, for the dominant mode's label.
    pub states: Vec<&'static str>,
    /// The input column of `w = K_p p_d + K_d ṗ_d` (N), the setpoint's
    /// part of eq. 9: `z_{k+1} = A z_k + b w_k`.
    pub setpoint_input: DVector<f64>,
    /// The contact force on the base along the channel's axis at a sample,
    /// as a row over `z` (N; negative: the wall pushes the base back).
    pub contact_force: DVector<f64>,
}

/// A growing list of named states.
#[derive(Default)]
struct Layout {
    names: Vec<&'static str>,
}

impl Layout {
    fn add(&mut self, name: &'static str) -> usize {
        self.names.push(name);
        self.names.len() - 1
    }
}

/// A linear expression over a state vector of known length.
type Row = DVector<f64>;

fn unit(n: usize, i: usize) -> Row {
    let mut r = Row::zeros(n);
    r[i] = 1.0;
    r
}

/// The inner loop's states of one axis.
#[derive(Clone, Copy)]
struct AxisStates {
    angle: usize,
    rate: usize,
    integral: usize,
    accel: usize,
    deriv: usize,
}

fn add_axis(l: &mut Layout, names: [&'static str; 5]) -> AxisStates {
    AxisStates {
        angle: l.add(names[0]),
        rate: l.add(names[1]),
        integral: l.add(names[2]),
        accel: l.add(names[3]),
        deriv: l.add(names[4]),
    }
}

/// Writes the inner loop of one axis into `a` (continuous, `n` plant
/// states plus one input column at `n`): `setpoint` is the angle setpoint
/// as a row over `[states, u]`, `ext` the external angular acceleration
/// (torque / inertia) as a row over the states.
fn write_axis(
    a: &mut DMatrix<f64>,
    ax: AxisStates,
    g: &InnerAxis,
    tau_r: f64,
    omega_c: f64,
    setpoint: &Row,
    ext: &Row,
) {
    let n = setpoint.len();
    // θ̇ = q
    a[(ax.angle, ax.rate)] += 1.0;
    // q̇ = a + ext
    let mut qdot = unit(n, ax.accel);
    qdot.rows_mut(0, ext.len()).add_assign(ext);
    a.row_mut(ax.rate).add_assign(&qdot.transpose());
    // ω_sp − q = k_att (sp − θ) − q
    let mut err = setpoint * g.attitude_p;
    err[ax.angle] -= g.attitude_p;
    err[ax.rate] -= 1.0;
    // η̇ = k_i err
    a.row_mut(ax.integral)
        .add_assign(&(&err * g.rate_i).transpose());
    // ȧ = (k_p err + η − k_d w − a)/τ_r
    let mut cmd = &err * g.rate_p;
    cmd[ax.integral] += 1.0;
    cmd[ax.deriv] -= g.rate_d;
    cmd[ax.accel] -= 1.0;
    a.row_mut(ax.accel).add_assign(&(cmd / tau_r).transpose());
    // ẇ = ω_c (q̇ − w)
    let mut w = qdot * omega_c;
    w[ax.deriv] -= omega_c;
    a.row_mut(ax.deriv).add_assign(&w.transpose());
}

/// Exact zero-order-hold sampling of `ṡ = A s + B u` over `h`:
/// `exp([[A, B], [0, 0]] h) = [[Φ, Γ], [0, 1]]`.
fn zoh(a_aug: &DMatrix<f64>, n: usize, h: f64) -> (DMatrix<f64>, DVector<f64>) {
    let e = (a_aug * h).exp();
    let phi = e.view((0, 0), (n, n)).into_owned();
    let gamma = e.view((0, n), (n, 1)).column(0).into_owned();
    (phi, gamma)
}

/// One controller filter (eq. 10 or 12) in the discrete state.
struct Filter {
    params: SecondOrderParams<f64>,
    value: usize,
    rate: usize,
}

impl Filter {
    /// `(e_k, ė_k, ë_k)` as rows over the discrete state, for the input
    /// `input` (a row).
    fn advance(&self, nz: usize, h: f64, input: &Row) -> (Row, Row, Row) {
        let d = self.params.discretise(h);
        let (e0, r0) = (unit(nz, self.value), unit(nz, self.rate));
        let e = &e0 * d.phi[0][0] + &r0 * d.phi[0][1] + input * d.gamma[0];
        let r = &e0 * d.phi[1][0] + &r0 * d.phi[1][1] + input * d.gamma[1];
        let p = &self.params;
        let acc = (input - &r * p.damping - &e * p.stiffness) / p.mass;
        (e, r, acc)
    }
}

/// A measured signal and its delay chain: `taps[j]` holds the signal `j + 1`
/// steps ago; the controller reads `taps[N − 1]` (or the state itself when
/// `N = 0`).
struct Delayed {
    source: usize,
    taps: Vec<usize>,
}

impl Delayed {
    fn new(l: &mut Layout, source: usize, name: &'static str, n: usize) -> Self {
        Self {
            source,
            taps: (0..n).map(|_| l.add(name)).collect(),
        }
    }
    fn read(&self) -> usize {
        self.taps.last().copied().unwrap_or(self.source)
    }
    /// Writes the shift into the discrete transition.
    fn shift(&self, a: &mut DMatrix<f64>) {
        let mut from = self.source;
        for &t in &self.taps {
            a[(t, from)] = 1.0;
            from = t;
        }
    }
}

impl LoopModel {
    fn omega_c(&self) -> f64 {
        std::f64::consts::TAU * self.derivative_cutoff_hz
    }

    /// The normal channel (x, pitch, the contact along x), sampled.
    pub fn normal(&self) -> SampledLoop {
        let mut l = Layout::default();
        let x = l.add("base x");
        let v = l.add("base vx");
        let th = add_axis(
            &mut l,
            [
                "pitch",
                "pitch rate",
                "pitch integral",
                "pitch accel",
                "pitch deriv",
            ],
        );
        let node = self.arm.stiffness_n_per_m.map(|_| l.add("contact node"));
        let i_f = l.add("force sum");
        let np = l.names.len();
        // Continuous part: rows over [states, u].
        let n1 = np + 1;
        let mut ac = DMatrix::zeros(n1, n1);
        let dz = self.lever_body_m[2];
        // Tip position and rate along x: p = x + d_z θ, ṗ = v + d_z q.
        let mut p = unit(n1, x);
        p[th.angle] += dz;
        let mut pdot = unit(n1, v);
        pdot[th.rate] += dz;
        let (kc, cc) = (
            self.contact_stiffness_n_per_m,
            self.contact_damping_ns_per_m,
        );
        // F_x as a row over the states.
        let force = match (node, self.arm.stiffness_n_per_m) {
            (Some(d), Some(ka)) => {
                let ca = self.arm.damping_ns_per_m;
                // δ̇ = (k_a (p − δ) + c_a ṗ − k_c δ)/(c_a + c_c)
                let mut ddot = &p * ka + &pdot * ca;
                ddot[d] -= ka + kc;
                ddot /= ca + cc;
                ac.row_mut(d).add_assign(&ddot.transpose());
                // F_x = −(k_c δ + c_c δ̇)
                let mut f = &ddot * (-cc);
                f[d] -= kc;
                f
            }
            _ => -(&p * kc + &pdot * cc),
        };
        ac[(x, v)] = 1.0;
        let m = self.plant_mass_kg;
        let lam0 = m * self.gravity_mps2;
        let mut vdot = &force / m;
        vdot[th.angle] += lam0 / m;
        ac.row_mut(v).add_assign(&vdot.transpose());
        let ext = &force * (dz / self.inner[1].inertia);
        let sp = unit(n1, np);
        write_axis(
            &mut ac,
            th,
            &self.inner[1],
            self.rotor_time_constant_s,
            self.omega_c(),
            &sp,
            &ext,
        );
        ac.row_mut(i_f).add_assign(&force.transpose());
        let h = self.dt_s;
        let (mut phi, gamma) = zoh(&ac, np, h);
        // The sum restarts at every sample.
        phi.column_mut(i_f).fill(0.0);

        // Discrete state: plant, delay taps, estimator, admittance.
        let n = self.latency_steps;
        let xm = Delayed::new(&mut l, x, "measured x", n);
        let vm = Delayed::new(&mut l, v, "measured vx", n);
        let f_est = l.add("force estimate");
        let adm = self.translational.map(|t| Filter {
            params: t[0],
            value: l.add("admittance e"),
            rate: l.add("admittance de"),
        });
        let nz = l.names.len();
        // Controller at step k.
        let fbar = unit(nz, i_f) / h;
        let f_new = &fbar * self.alpha + unit(nz, f_est) * (1.0 - self.alpha);
        let (e, ed, edd) = match &adm {
            Some(a) => a.advance(nz, h, &f_new),
            None => (Row::zeros(nz), Row::zeros(nz), Row::zeros(nz)),
        };
        let (kp, kd, mc) = (
            self.kp_n_per_m[0],
            self.kd_ns_per_m[0],
            self.controller_mass_kg,
        );
        let lam = &edd * mc - (unit(nz, vm.read()) - &ed) * kd - (unit(nz, xm.read()) - &e) * kp;
        let u = lam / (mc * self.gravity_mps2);
        let mut a = DMatrix::zeros(nz, nz);
        a.view_mut((0, 0), (np, np)).copy_from(&phi);
        for i in 0..np {
            a.row_mut(i).add_assign(&(&u * gamma[i]).transpose());
        }
        xm.shift(&mut a);
        vm.shift(&mut a);
        a.row_mut(f_est).copy_from(&f_new.transpose());
        if let Some(f) = &adm {
            a.row_mut(f.value).copy_from(&e.transpose());
            a.row_mut(f.rate).copy_from(&ed.transpose());
        }
        let mut setpoint_input = DVector::zeros(nz);
        setpoint_input
            .rows_mut(0, np)
            .copy_from(&(&gamma / (mc * self.gravity_mps2)));
        let mut contact_force = DVector::zeros(nz);
        contact_force.rows_mut(0, np).copy_from(&force.rows(0, np));
        SampledLoop {
            a,
            states: l.names,
            setpoint_input,
            contact_force,
        }
    }

    /// The lateral channel (y, roll, yaw, the tangential stick), sampled.
    pub fn lateral(&self) -> SampledLoop {
        let mut l = Layout::default();
        let y = l.add("base y");
        let v = l.add("base vy");
        let ph = add_axis(
            &mut l,
            [
                "roll",
                "roll rate",
                "roll integral",
                "roll accel",
                "roll deriv",
            ],
        );
        let ps = add_axis(
            &mut l,
            ["yaw", "yaw rate", "yaw integral", "yaw accel", "yaw deriv"],
        );
        let i_f = l.add("lateral force sum");
        let np = l.names.len();
        // Two inputs: φ_sp at np, ψ_sp at np + 1.
        let n2 = np + 2;
        let mut ac = DMatrix::zeros(n2, n2);
        let (dx, dz) = (self.lever_body_m[0], self.lever_body_m[2]);
        // s = y + d_x ψ − d_z φ
        let mut s = unit(n2, y);
        s[ps.angle] += dx;
        s[ph.angle] -= dz;
        let mut sdot = unit(n2, v);
        sdot[ps.rate] += dx;
        sdot[ph.rate] -= dz;
        let force =
            -(&s * self.tangential_stiffness_n_per_m + &sdot * self.tangential_damping_ns_per_m);
        ac[(y, v)] = 1.0;
        let m = self.plant_mass_kg;
        let lam0 = m * self.gravity_mps2;
        let mut vdot = &force / m;
        vdot[ph.angle] -= lam0 / m;
        ac.row_mut(v).add_assign(&vdot.transpose());
        let (tr, oc) = (self.rotor_time_constant_s, self.omega_c());
        let ext_roll = &force * (-dz / self.inner[0].inertia);
        write_axis(
            &mut ac,
            ph,
            &self.inner[0],
            tr,
            oc,
            &unit(n2, np),
            &ext_roll,
        );
        let ext_yaw = &force * (dx / self.inner[2].inertia);
        write_axis(
            &mut ac,
            ps,
            &self.inner[2],
            tr,
            oc,
            &unit(n2, np + 1),
            &ext_yaw,
        );
        ac.row_mut(i_f).add_assign(&force.transpose());
        let h = self.dt_s;
        let e = (&ac * h).exp();
        let mut phi = e.view((0, 0), (np, np)).into_owned();
        let g_roll = e.view((0, np), (np, 1)).column(0).into_owned();
        let g_yaw = e.view((0, np + 1), (np, 1)).column(0).into_owned();
        phi.column_mut(i_f).fill(0.0);

        let n = self.latency_steps;
        let ym = Delayed::new(&mut l, y, "measured y", n);
        let vm = Delayed::new(&mut l, v, "measured vy", n);
        let psim = Delayed::new(&mut l, ps.angle, "measured yaw", n);
        let f_est = l.add("lateral force estimate");
        let adm = self.translational.map(|t| Filter {
            params: t[1],
            value: l.add("admittance e_y"),
            rate: l.add("admittance de_y"),
        });
        let yaw = match self.yaw {
            YawLaw::Off => None,
            YawLaw::Admittance(p) => Some((
                true,
                Filter {
                    params: p,
                    value: l.add("yaw admittance e"),
                    rate: l.add("yaw admittance de"),
                },
            )),
            YawLaw::Shaping(p) => Some((
                false,
                Filter {
                    params: p,
                    value: l.add("yaw shaping e"),
                    rate: l.add("yaw shaping de"),
                },
            )),
        };
        let nz = l.names.len();
        let fbar = unit(nz, i_f) / h;
        let f_new = &fbar * self.alpha + unit(nz, f_est) * (1.0 - self.alpha);
        let (e_y, ed_y, edd_y) = match &adm {
            Some(a) => a.advance(nz, h, &f_new),
            None => (Row::zeros(nz), Row::zeros(nz), Row::zeros(nz)),
        };
        let (kp, kd, mc) = (
            self.kp_n_per_m[1],
            self.kd_ns_per_m[1],
            self.controller_mass_kg,
        );
        let lam =
            &edd_y * mc - (unit(nz, vm.read()) - &ed_y) * kd - (unit(nz, ym.read()) - &e_y) * kp;
        let u_roll = -lam / (mc * self.gravity_mps2);
        let yaw_out = yaw.as_ref().map(|(torque_driven, f)| {
            let input = if *torque_driven {
                &f_new * dx
            } else {
                unit(nz, psim.read())
            };
            f.advance(nz, h, &input)
        });
        let u_yaw = yaw_out
            .as_ref()
            .map_or_else(|| Row::zeros(nz), |(e, _, _)| e.clone());
        let mut a = DMatrix::zeros(nz, nz);
        a.view_mut((0, 0), (np, np)).copy_from(&phi);
        for i in 0..np {
            a.row_mut(i)
                .add_assign(&(&u_roll * g_roll[i] + &u_yaw * g_yaw[i]).transpose());
        }
        ym.shift(&mut a);
        vm.shift(&mut a);
        psim.shift(&mut a);
        a.row_mut(f_est).copy_from(&f_new.transpose());
        if let Some(f) = &adm {
            a.row_mut(f.value).copy_from(&e_y.transpose());
            a.row_mut(f.rate).copy_from(&ed_y.transpose());
        }
        if let (Some((_, f)), Some((e, ed, _))) = (&yaw, &yaw_out) {
            a.row_mut(f.value).copy_from(&e.transpose());
            a.row_mut(f.rate).copy_from(&ed.transpose());
        }
        let mut setpoint_input = DVector::zeros(nz);
        setpoint_input
            .rows_mut(0, np)
            .copy_from(&(&g_roll * (-1.0 / (mc * self.gravity_mps2))));
        let mut contact_force = DVector::zeros(nz);
        contact_force.rows_mut(0, np).copy_from(&force.rows(0, np));
        SampledLoop {
            a,
            states: l.names,
            setpoint_input,
            contact_force,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zoh_of_a_double_integrator_is_exact() {
        // ẋ = v, v̇ = u: Φ = [[1, h], [0, 1]], Γ = [h²/2, h].
        let mut a = DMatrix::zeros(3, 3);
        a[(0, 1)] = 1.0;
        a[(1, 2)] = 1.0;
        let (phi, gamma) = zoh(&a, 2, 0.01);
        assert!((phi[(0, 1)] - 0.01).abs() < 1e-15 && (phi[(0, 0)] - 1.0).abs() < 1e-15);
        assert!((gamma[0] - 5e-5).abs() < 1e-15 && (gamma[1] - 0.01).abs() < 1e-15);
    }
}
