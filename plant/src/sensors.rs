//! Simulated sensors: the flight controller's IMU (accelerometer, gyroscope)
//! at the inner rate, and motion capture (the paper's Vicon, 100 Hz, section
//! II) with millimetre noise and latency through a fixed-size delay line.
//!
//! The accelerometer reads specific force `Rᵀ (v̇ + g e3)` (so `+g e3` at rest
//! in hover), the quantity the paper's force estimate uses (section IV-A-2):
//! `f_e = m R a_B − Λ`. All figures below are assumptions (the paper gives
//! none); each is on its `assumed()` constructor.

use super::rigid_body::RigidBodyState;
use apm_core::rng::Rng;
use apm_core::scalar::{lit, Real};
use nalgebra::{UnitQuaternion, Vector3};

/// Accelerometer noise and bias.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AccelerometerParams<T: Real> {
    /// White noise per sample (each axis), m/s².
    pub noise_std: T,
    /// Constant bias, body frame, m/s².
    pub bias_body: Vector3<T>,
    /// Full scale per axis, m/s²: each sample clips there, as the real
    /// sensor's does (a contact impact can exceed it).
    pub full_scale_mps2: T,
}

impl<T: Real> AccelerometerParams<T> {
    /// Assumed: 0.1 m/s² per 1 kHz sample (sensor noise ≈ 0.02 m/s² plus
    /// propeller vibration), bias (0.015, −0.010, 0.020) m/s²; full scale
    /// ±16 g (156.9 m/s²), the range PX4 sets on the Pixhawk 4's ICM-20689
    /// and BMI055.
    pub fn assumed() -> Self {
        Self {
            noise_std: lit(0.1),
            bias_body: Vector3::new(lit(0.015), lit(-0.010), lit(0.020)),
            full_scale_mps2: Self::sixteen_g(),
        }
    }

    /// No noise, no bias; the same ±16 g range (a range is not noise).
    pub fn ideal() -> Self {
        Self {
            noise_std: T::zero(),
            bias_body: Vector3::zeros(),
            full_scale_mps2: Self::sixteen_g(),
        }
    }

    /// ±16 g, m/s² (16 × 9.80665).
    fn sixteen_g() -> T {
        lit(16.0 * 9.80665)
    }

    fn clip(&self, v: Vector3<T>) -> Vector3<T> {
        let fs = self.full_scale_mps2;
        v.map(|x| x.max(-fs).min(fs))
    }
}

/// Accelerometer at the IMU (inner-loop) rate. The controller receives the
/// mean of the samples since its previous step, as PX4 hands over integrated
/// (delta-velocity) IMU data.
///
/// [`Accelerometer::accumulate`] adds a true sample without drawing its
/// noise; [`Accelerometer::take_mean`] then adds the noise of the mean of `n`
/// white samples, one draw of `N(0, σ²/n)` per axis: the same distribution
/// as averaging `n` noisy samples, at a tenth of the draws.
/// [`Accelerometer::sample`] draws per sample (for a consumer of single
/// samples).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accelerometer<T: Real> {
    params: AccelerometerParams<T>,
    rng: Rng,
    sum: Vector3<T>,
    count: u32,
    /// Samples in `count` whose noise is still to be drawn.
    pending: u32,
    last: Vector3<T>,
}

impl<T: Real> Accelerometer<T> {
    /// Draws from its own random stream.
    pub fn new(params: AccelerometerParams<T>, rng: Rng) -> Self {
        Self {
            params,
            rng,
            sum: Vector3::zeros(),
            count: 0,
            pending: 0,
            last: Vector3::zeros(),
        }
    }

    /// One sample of the true specific force (body frame): adds bias and
    /// noise, accumulates it for [`Accelerometer::take_mean`], returns it.
    pub fn sample(&mut self, specific_force_body: &Vector3<T>) -> Vector3<T> {
        let s: f64 = nalgebra::try_convert(self.params.noise_std).unwrap_or(0.0);
        let n = Vector3::new(
            lit::<T>(self.rng.gaussian(s)),
            lit(self.rng.gaussian(s)),
            lit(self.rng.gaussian(s)),
        );
        let m = self
            .params
            .clip(specific_force_body + self.params.bias_body + n);
        self.sum += m;
        self.count = self.count.saturating_add(1);
        m
    }

    /// Adds a true sample (body frame) whose bias and noise enter at
    /// [`Accelerometer::take_mean`].
    pub fn accumulate(&mut self, specific_force_body: &Vector3<T>) {
        self.sum += self
            .params
            .clip(specific_force_body + self.params.bias_body);
        self.count = self.count.saturating_add(1);
        self.pending = self.pending.saturating_add(1);
    }

    /// Mean of the samples since the previous call (the last mean if there
    /// were none).
    pub fn take_mean(&mut self) -> Vector3<T> {
        if self.count == 0 {
            return self.last;
        }
        let n = f64::from(self.count);
        let mut m = self.sum / lit::<T>(n);
        if self.pending > 0 {
            // Σ of `pending` N(0, σ²) draws, divided by n.
            let s: f64 = nalgebra::try_convert(self.params.noise_std).unwrap_or(0.0);
            let sd = s * libm::sqrt(f64::from(self.pending)) / n;
            for i in 0..3 {
                m[i] += lit::<T>(self.rng.gaussian(sd));
            }
        }
        let m = self.params.clip(m);
        self.sum = Vector3::zeros();
        self.count = 0;
        self.pending = 0;
        self.last = m;
        m
    }
}

/// Gyroscope white noise, rad/s per sample; no bias (the flight controller's
/// estimator removes it). Off by default ([`Gyroscope::ASSUMED_NOISE_STD`]):
/// at the ≈0.002 rad/s of a MEMS gyro it changes nothing visible in the
/// closed loop and costs three normal draws per inner step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gyroscope<T: Real> {
    /// White noise per sample (each axis), rad/s.
    pub noise_std: T,
    rng: Rng,
}

impl<T: Real> Gyroscope<T> {
    /// The default noise figure, rad/s (0: off; a MEMS gyro has ≈0.002).
    pub const ASSUMED_NOISE_STD: f64 = 0.0;

    /// With `noise_std` rad/s from its own random stream.
    pub fn new(noise_std: T, rng: Rng) -> Self {
        Self { noise_std, rng }
    }

    /// One noisy sample of the body rate.
    pub fn sample(&mut self, rate_body: &Vector3<T>) -> Vector3<T> {
        let s: f64 = nalgebra::try_convert(self.noise_std).unwrap_or(0.0);
        rate_body
            + Vector3::new(
                lit(self.rng.gaussian(s)),
                lit(self.rng.gaussian(s)),
                lit(self.rng.gaussian(s)),
            )
    }
}

/// A fixed-size delay line: values go in with the step at which they become
/// visible and come out in order once that step is reached. When full, the
/// oldest pending value is dropped (never panics, never allocates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DelayLine<S: Copy, const N: usize> {
    slots: [Option<(u64, S)>; N],
    head: usize,
    len: usize,
}

impl<S: Copy, const N: usize> Default for DelayLine<S, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<S: Copy, const N: usize> DelayLine<S, N> {
    /// Empty.
    pub const fn new() -> Self {
        Self {
            slots: [None; N],
            head: 0,
            len: 0,
        }
    }

    /// Number of pending values.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is pending.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Queues `value`, visible from step `release_step` on.
    pub fn push(&mut self, release_step: u64, value: S) {
        if N == 0 {
            return;
        }
        if self.len == N {
            self.head = (self.head + 1) % N;
            self.len -= 1;
        }
        let tail = (self.head + self.len) % N;
        self.slots[tail] = Some((release_step, value));
        self.len += 1;
    }

    /// Removes and returns the newest value whose release step is `<= step`
    /// (older released values are discarded).
    pub fn pop_released(&mut self, step: u64) -> Option<S> {
        let mut out = None;
        while self.len > 0 {
            match self.slots[self.head] {
                Some((release, v)) if release <= step => {
                    out = Some(v);
                    self.slots[self.head] = None;
                    self.head = (self.head + 1) % N;
                    self.len -= 1;
                }
                _ => break,
            }
        }
        out
    }
}

/// Motion-capture noise, rate and latency.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MocapParams<T: Real> {
    /// Sample rate, Hz (the paper's Vicon: 100).
    pub rate_hz: T,
    /// Position white noise (each axis), m.
    pub position_noise_m: T,
    /// Attitude white noise (each axis of a small rotation), rad.
    pub attitude_noise_rad: T,
    /// Noise on the velocity the estimator reports, m/s.
    pub velocity_noise_mps: T,
    /// Latency from capture to the controller, s.
    pub latency_s: T,
}

impl<T: Real> MocapParams<T> {
    /// 100 Hz (paper section II); assumed: 1 mm position noise, 0.002 rad
    /// attitude noise, velocity (the estimator's, modelled as the delayed
    /// true velocity plus noise) 5 mm/s, latency 10 ms.
    pub fn assumed() -> Self {
        Self {
            rate_hz: lit(100.0),
            position_noise_m: lit(0.001),
            attitude_noise_rad: lit(0.002),
            velocity_noise_mps: lit(0.005),
            latency_s: lit(0.010),
        }
    }

    /// 100 Hz, no noise, no latency.
    pub fn ideal() -> Self {
        Self {
            rate_hz: lit(100.0),
            position_noise_m: T::zero(),
            attitude_noise_rad: T::zero(),
            velocity_noise_mps: T::zero(),
            latency_s: T::zero(),
        }
    }
}

/// One motion-capture sample (noisy, as the controller sees it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MocapSample<T: Real> {
    /// Position, world, m.
    pub position_world: Vector3<T>,
    /// Velocity, world, m/s.
    pub velocity_world: Vector3<T>,
    /// Attitude `W R_B`.
    pub attitude: UnitQuaternion<T>,
    /// Inner step at which it was captured.
    pub captured_step: u64,
}

/// Invalid sensor figures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SensorError {
    /// Rate not positive or not a whole number of inner steps, or noise
    /// negative/non-finite.
    Parameter(&'static str),
    /// The latency needs more pending samples than the delay line holds.
    LatencyTooLong,
}

impl core::fmt::Display for SensorError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SensorError::Parameter(p) => write!(f, "sensor parameter {p} is not valid"),
            SensorError::LatencyTooLong => write!(f, "mocap latency exceeds the delay line"),
        }
    }
}

/// Motion capture sampled every `period_steps` inner steps, released
/// `latency_steps` later; `N` bounds the samples in flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionCapture<T: Real, const N: usize = 8> {
    params: MocapParams<T>,
    period_steps: u64,
    latency_steps: u64,
    line: DelayLine<MocapSample<T>, N>,
    latest: Option<MocapSample<T>>,
    rng: Rng,
}

impl<T: Real, const N: usize> MotionCapture<T, N> {
    /// Checks the figures against the inner step `inner_dt` (the period must
    /// be a whole number of inner steps, to within 1e-6).
    pub fn new(params: MocapParams<T>, inner_dt: T, rng: Rng) -> Result<Self, SensorError> {
        let f = |v: T| nalgebra::try_convert::<T, f64>(v).unwrap_or(f64::NAN);
        let (rate, dt, lat) = (f(params.rate_hz), f(inner_dt), f(params.latency_s));
        if !(rate.is_finite() && rate > 0.0 && dt.is_finite() && dt > 0.0) {
            return Err(SensorError::Parameter("rate_hz"));
        }
        let period = 1.0 / (rate * dt);
        let period_steps = libm::round(period);
        if period_steps < 1.0 || libm::fabs(period - period_steps) > 1e-6 * period_steps {
            return Err(SensorError::Parameter("rate_hz"));
        }
        for (name, v) in [
            ("position_noise_m", params.position_noise_m),
            ("attitude_noise_rad", params.attitude_noise_rad),
            ("velocity_noise_mps", params.velocity_noise_mps),
        ] {
            let v = f(v);
            if !(v.is_finite() && v >= 0.0) {
                return Err(SensorError::Parameter(name));
            }
        }
        if !(lat.is_finite() && lat >= 0.0) {
            return Err(SensorError::Parameter("latency_s"));
        }
        let latency_steps = libm::round(lat / dt);
        if latency_steps / period_steps + 1.0 > N as f64 {
            return Err(SensorError::LatencyTooLong);
        }
        Ok(Self {
            params,
            period_steps: period_steps as u64,
            latency_steps: latency_steps as u64,
            line: DelayLine::new(),
            latest: None,
            rng,
        })
    }

    /// Sampling period in inner steps.
    pub fn period_steps(&self) -> u64 {
        self.period_steps
    }

    /// Latency in inner steps.
    pub fn latency_steps(&self) -> u64 {
        self.latency_steps
    }

    /// At inner step `step` with the true state: captures a sample when one
    /// is due, then releases whatever has waited out its latency.
    pub fn step(&mut self, step: u64, truth: &RigidBodyState<T>) {
        if let Some(sample) = self.capture(step, truth) {
            self.line
                .push(step.saturating_add(self.latency_steps), sample);
        }
        if let Some(s) = self.line.pop_released(step) {
            self.latest = Some(s);
        }
    }

    /// At inner step `step` with the link down (a dropout): a sample due is
    /// captured and lost (its noise is still drawn, so the streams after
    /// the dropout are those of a run without it), and whatever would have
    /// been released is lost too; [`Self::latest`] keeps the last fix.
    pub fn step_dropped(&mut self, step: u64, truth: &RigidBodyState<T>) {
        let _ = self.capture(step, truth);
        let _ = self.line.pop_released(step);
    }

    /// The noisy sample of `truth` when one is due at `step`.
    fn capture(&mut self, step: u64, truth: &RigidBodyState<T>) -> Option<MocapSample<T>> {
        if !step.is_multiple_of(self.period_steps) {
            return None;
        }
        let f = |v: T| nalgebra::try_convert::<T, f64>(v).unwrap_or(0.0);
        let (sp, sa, sv) = (
            f(self.params.position_noise_m),
            f(self.params.attitude_noise_rad),
            f(self.params.velocity_noise_mps),
        );
        let mut g = |s: f64| {
            Vector3::new(
                lit::<T>(self.rng.gaussian(s)),
                lit(self.rng.gaussian(s)),
                lit(self.rng.gaussian(s)),
            )
        };
        let dp = g(sp);
        let da = g(sa);
        let dv = g(sv);
        Some(MocapSample {
            position_world: truth.position_world + dp,
            velocity_world: truth.velocity_world + dv,
            attitude: truth.attitude * UnitQuaternion::from_scaled_axis(da),
            captured_step: step,
        })
    }

    /// The newest released sample, if any has been released yet.
    pub fn latest(&self) -> Option<&MocapSample<T>> {
        self.latest.as_ref()
    }

    /// Forgets everything pending and released.
    pub fn clear(&mut self) {
        self.line = DelayLine::new();
        self.latest = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_line_releases_in_order_and_drops_oldest_when_full() {
        let mut d: DelayLine<u32, 2> = DelayLine::new();
        d.push(5, 1);
        d.push(6, 2);
        assert_eq!(d.pop_released(4), None);
        assert_eq!(d.pop_released(5), Some(1));
        d.push(7, 3);
        d.push(8, 4); // full: drops 2
        assert_eq!(d.len(), 2);
        assert_eq!(d.pop_released(100), Some(4));
        assert!(d.is_empty());
    }

    #[test]
    fn accelerometer_clips_each_sample_at_its_full_scale() {
        let p = AccelerometerParams::<f64>::ideal();
        let mut a = Accelerometer::new(p, Rng::stream(1, 1));
        // An impact of 40 g for one sample in ten, otherwise 1 g: the mean
        // of clipped samples, not the clip of the mean.
        for k in 0..10 {
            let x = if k == 0 { -40.0 * 9.80665 } else { 0.0 };
            a.accumulate(&Vector3::new(x, 0.0, 9.81));
        }
        let m = a.take_mean();
        assert!((m.x + 16.0 * 9.80665 / 10.0).abs() < 1e-9, "{m:?}");
        for _ in 0..3 {
            a.accumulate(&Vector3::new(0.0, 1e6, -1e6));
        }
        let m = a.take_mean();
        assert_eq!(m.y, 16.0 * 9.80665);
        assert_eq!(m.z, -16.0 * 9.80665);
    }

    #[test]
    fn accelerometer_reads_g_at_rest_plus_bias() {
        let p = AccelerometerParams::<f64>::assumed();
        let mut a = Accelerometer::new(p, Rng::new(3));
        let truth = Vector3::new(0.0, 0.0, 9.81);
        for _ in 0..10_000 {
            a.sample(&truth);
        }
        let m = a.take_mean();
        let expect = truth + p.bias_body;
        // Mean of 10^4 samples of σ 0.1: standard error 1e-3.
        assert!((m - expect).amax() < 5e-3, "{m}");
        let mut ideal = Accelerometer::new(AccelerometerParams::ideal(), Rng::new(3));
        assert_eq!(ideal.sample(&truth), truth);
    }

    #[test]
    fn accumulated_mean_has_the_noise_of_a_mean() {
        // Means of 10 samples: standard deviation σ/√10 = 0.0316.
        let p = AccelerometerParams::<f64> {
            full_scale_mps2: 1e3,
            noise_std: 0.1,
            bias_body: Vector3::zeros(),
        };
        let mut a = Accelerometer::new(p, Rng::new(5));
        let truth = Vector3::new(0.0, 0.0, 9.81);
        let (mut s1, mut s2, n) = (0.0, 0.0, 20_000);
        for _ in 0..n {
            for _ in 0..10 {
                a.accumulate(&truth);
            }
            let x = a.take_mean().x;
            s1 += x;
            s2 += x * x;
        }
        let sd = (s2 / n as f64 - (s1 / n as f64).powi(2)).sqrt();
        assert!((sd - 0.1 / 10f64.sqrt()).abs() < 0.001, "{sd}");
        assert!((s1 / n as f64).abs() < 0.001);
    }

    #[test]
    fn mocap_is_delayed_by_its_latency() {
        let mut m: MotionCapture<f64> =
            MotionCapture::new(MocapParams::assumed(), 1e-3, Rng::new(9)).unwrap();
        assert_eq!((m.period_steps(), m.latency_steps()), (10, 10));
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        for k in 0..=25u64 {
            s.position_world.x = k as f64; // 1 m per step, to read the stamp
            m.step(k, &s);
            let latest = m.latest().map(|x| x.captured_step);
            let expect = if k < 10 {
                None
            } else {
                Some((k - 10) / 10 * 10)
            };
            assert_eq!(latest, expect, "step {k}");
        }
        let l = m.latest().unwrap();
        assert!(
            (l.position_world.x - 10.0).abs() < 0.01,
            "mm noise: {}",
            l.position_world.x
        );
    }

    #[test]
    fn mocap_rejects_bad_figures() {
        let mut p = MocapParams::<f64>::assumed();
        p.rate_hz = 300.0; // 3.33 inner steps
        assert!(MotionCapture::<f64>::new(p, 1e-3, Rng::new(1)).is_err());
        let mut p = MocapParams::<f64>::assumed();
        p.latency_s = 1.0;
        assert_eq!(
            MotionCapture::<f64, 8>::new(p, 1e-3, Rng::new(1)),
            Err(SensorError::LatencyTooLong)
        );
    }
}
